# Ablation step 1 of variant (iv): a depth-only model (squared-error data term, no
# uncertainty) with two decoders, c = 48; its encoder and depth decoder are then frozen
# by ablation_frozen_c48.yaml.
#   pdcmap train --config pdcmap/configs/ablation_depth_only_c48.yaml
out_dir: runs/ablation_depth_only_c48
seed: 0
aux_from: runs/default/model.pt
data:
  root: data/synth
  size: [240, 320]
  max_train_frames: 400   # CPU scale: a fixed 400-frame subset (0 = all frames)
  max_val_frames: 60
model:
  variant: two_decoders
  width: 48
  normals_width: 8
  boundary_width: 8
  bc_width: 8
loss:
  mode: depth_only
completion:
  epochs: 3               # CPU scale; the paper trains to convergence
  lr: 0.0005
  warmup_steps: 50
  size: [96, 128]
batch_size: 4
checkpoint_every: 200
select_metric: hole_rmse
