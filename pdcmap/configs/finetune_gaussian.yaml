# The control of pdcmap/configs/finetune_laplace.yaml: the same fine-tune of the shipped
# model's completion network with the paper's Gaussian NLL (model card pdcmap/models/default.md,
# "A heavy-tailed likelihood"). Train: pdcmap train --config pdcmap/configs/finetune_gaussian.yaml
out_dir: runs/finetune_gaussian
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
  mode: nll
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
