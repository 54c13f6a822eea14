# The shipped model's completion network fine-tuned with the Laplace likelihood of the log
# depth (loss.mode: laplace) instead of the paper's Gaussian NLL; measured, not shipped
# (model card pdcmap/models/default.md, "A heavy-tailed likelihood").
#
# Data:   pdcmap make-dataset data/synth --train-scenes 40 --val-scenes 4 --test-scenes 6 \
#             --frames 50 --size 320x240 --seed 0 --workers 2      (as for the shipped model)
# Train:  pdcmap train --config pdcmap/configs/finetune_laplace.yaml   (3-6 minutes here)
#
# pdcmap/configs/finetune_gaussian.yaml is the same run with the Gaussian NLL: the control.
out_dir: runs/finetune_laplace
seed: 0
init_from: pdcmap/models/default.pt
data:
  root: data/synth
  size: [128, 160]
  augment: true
  max_train_frames: 1600
  max_val_frames: 60
model:
  variant: two_decoders
  width: 8
  normals_width: 8
  boundary_width: 8
  bc_width: 8
loss:
  mode: laplace
  lambda_teacher: 0.0
aux:
  epochs: 0
completion:
  epochs: 1
  lr: 0.0003
  warmup_steps: 20
  size: [128, 160]
finetune:
  epochs: 0
batch_size: 4
checkpoint_every: 50
log_every: 10
select_metric: hole_rmse
