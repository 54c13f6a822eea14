# Ablation variant (iv): as two_decoders c = 48, with the encoder and depth decoder loaded
# from the depth-only model and frozen; only the uncertainty decoder is trained.
#   pdcmap train --config pdcmap/configs/ablation_depth_only_c48.yaml
#   pdcmap train --config pdcmap/configs/ablation_frozen_c48.yaml
out_dir: runs/ablation_frozen_c48
seed: 0
init_from: runs/ablation_depth_only_c48/model.pt
aux_from: runs/default/model.pt
data:
  root: data/synth
  size: [240, 320]
  max_train_frames: 400   # CPU scale: a fixed 400-frame subset (0 = all frames)
  max_val_frames: 60
model:
  variant: frozen
  width: 48
  normals_width: 8
  boundary_width: 8
  bc_width: 8
completion:
  epochs: 3               # CPU scale; the paper trains to convergence
  lr: 0.0005
  warmup_steps: 50
  size: [96, 128]
batch_size: 4
checkpoint_every: 200
select_metric: hole_rmse
