# Ablation (paper Table I): variant 'two_decoders', c = 48. All ablation configs share the
# data, schedule and auxiliary networks (aux_from: the shipped model's normal and boundary nets).
# All five plus the side-by-side table: `pdcmap ablation --out out/ablation` (README,
# "Ablation"); one alone:
#   pdcmap train --config pdcmap/configs/ablation_two_decoders_c48.yaml
out_dir: runs/ablation_two_decoders_c48
seed: 0
aux_from: pdcmap/models/default.pt   # the shipped model's normal and boundary nets, frozen
data:
  root: data/synth
  size: [240, 320]
  max_train_frames: 800   # a fixed 800-frame subset spread over all 40 scenes
  max_val_frames: 16
model:
  variant: two_decoders
  width: 48
  normals_width: 8
  boundary_width: 8
  bc_width: 8
completion:
  epochs: 1               # 200 steps of batch 4 (CPU scale; the paper trains to convergence)
  lr: 0.0005
  warmup_steps: 50
  size: [96, 128]
batch_size: 4
checkpoint_every: 200
select_metric: loss     # hole_rmse cannot rank epochs of (iv), whose depth is frozen
