# Ablation (paper Table I): variant 'shared_decoder', c = 48. All ablation configs share the
# data, schedule and auxiliary networks (aux_from: the default model's run; train that first).
#   pdcmap train --config pdcmap/configs/ablation_shared_decoder_c48.yaml
out_dir: runs/ablation_shared_decoder_c48
seed: 0
aux_from: runs/default/model.pt
data:
  root: data/synth
  size: [240, 320]
  max_train_frames: 400   # CPU scale: a fixed 400-frame subset (0 = all frames)
  max_val_frames: 60
model:
  variant: shared_decoder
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
