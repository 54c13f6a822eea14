# The control of pdcmap/configs/shipped_recipe_laplace.yaml: the shipped model's recipe
# without its full-frame fine-tune, on one thread, with the paper's Gaussian NLL (model card
# pdcmap/models/default.md, "A heavy-tailed likelihood").
# Train: pdcmap train --config pdcmap/configs/shipped_recipe_gaussian.yaml
out_dir: runs/shipped_recipe_gaussian
seed: 0
data:
  root: data/synth
  size: [240, 320]
  max_train_frames: 800
  max_val_frames: 60
model:
  variant: two_decoders
  width: 8
  normals_width: 8
  boundary_width: 8
  bc_width: 8
loss:
  mode: nll
aux:
  epochs: 1
  lr: 0.002
  warmup_steps: 30
  size: [128, 160]
completion:
  epochs: 4
  lr: 0.001
  warmup_steps: 50
  size: [128, 160]
finetune:
  epochs: 0
batch_size: 4
threads: 1
checkpoint_every: 100
log_every: 20
select_metric: hole_rmse
