# The shipped model's recipe (pdcmap/configs/shipped.yaml: the same data, networks, stages,
# seed) with the Laplace likelihood of the log depth (loss.mode: laplace) in place of the
# paper's Gaussian NLL. A candidate for the next default, measured, not shipped (model card
# pdcmap/models/default.md, "A heavy-tailed likelihood"). The shipped model is the best
# epoch of the completion stage (its fine-tune was stopped at step 16), so the full-frame
# fine-tune is left out here; one thread makes the run reproducible to the bit.
#
# Data:   pdcmap make-dataset data/synth --train-scenes 40 --val-scenes 4 --test-scenes 6 \
#             --frames 50 --size 320x240 --seed 0 --workers 2
# Train:  pdcmap train --config pdcmap/configs/shipped_recipe_laplace.yaml     (about 10 min here)
#
# pdcmap/configs/shipped_recipe_gaussian.yaml is the same run with the Gaussian NLL.
out_dir: runs/shipped_recipe_laplace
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
