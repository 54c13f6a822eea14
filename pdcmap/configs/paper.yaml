# The paper's model: two decoders (depth + uncertainty) on a shared encoder, c = 64,
# Adam with weight decay 1e-3 at 320x240 (DESIGN.md §2). The paper fine-tunes at a
# learning rate of 1e-5; from scratch on synthetic data a higher rate is used here.
# Sized for a GPU:  torchrun --nproc_per_node N -m pdcmap train --config pdcmap/configs/paper.yaml
out_dir: runs/paper
seed: 0
data:
  root: data/synth
  size: [240, 320]
  max_val_frames: 200
  workers: 4
model:
  variant: two_decoders
  width: 64
  normals_width: 32
  boundary_width: 32
  bc_width: 16
aux:
  epochs: 10
  lr: 0.001
completion:
  epochs: 40
  lr: 0.0002
batch_size: 8
checkpoint_every: 500
select_metric: hole_rmse
