# The Laplace recipe (pdcmap/configs/shipped_recipe_laplace.yaml: the shipped model's data,
# completion network, stage and seed, with the Laplace likelihood of the log depth) on the
# properly trained auxiliary networks of pdcmap/configs/aux_trained.yaml, frozen. Measured
# against the same recipe on the shipped model's one-epoch auxiliary networks
# (aux_from: pdcmap/models/default.pt), seeds 0-2, in the model card
# (pdcmap/models/default.md, "The auxiliary networks trained properly"). About 5 min here.
#
# Train:  pdcmap train --config pdcmap/configs/aux_trained.yaml
#         pdcmap train --config pdcmap/configs/laplace_trained_aux.yaml [--seed N]
out_dir: runs/laplace_trained_aux
aux_from: runs/aux_trained/model.pt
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
  mode: laplace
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
