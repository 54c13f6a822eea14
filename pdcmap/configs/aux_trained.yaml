# The auxiliary networks (normals + occlusion boundaries) trained properly: all 2,000
# frames of the training split, 4 epochs (2,000 steps of 4 crops of 128x160), no
# completion stage. The shipped recipe gives them one epoch of 200 steps, after which the
# normal network predicts one direction everywhere and the boundary network nothing
# (model card pdcmap/models/default.md, "The auxiliary networks trained properly").
# About 10 min here, on one thread.
#
# Data:   pdcmap make-dataset data/synth --train-scenes 40 --val-scenes 4 --test-scenes 6 \
#             --frames 50 --size 320x240 --seed 0 --workers 2
# Train:  pdcmap train --config pdcmap/configs/aux_trained.yaml
# Then:   pdcmap train --config pdcmap/configs/laplace_trained_aux.yaml  (the completion network on them)
out_dir: runs/aux_trained
seed: 0
data:
  root: data/synth
  size: [240, 320]
  max_train_frames: 0
  max_val_frames: 60
model:
  variant: two_decoders
  width: 8
  normals_width: 8
  boundary_width: 8
  bc_width: 8
loss:
  mode: laplace
aux:
  epochs: 4
  lr: 0.002
  warmup_steps: 30
  size: [128, 160]
completion:
  epochs: 0
finetune:
  epochs: 0
batch_size: 4
threads: 1
checkpoint_every: 100
log_every: 20
select_metric: hole_rmse
