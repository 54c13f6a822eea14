# pdcmap/configs/aux_trained.yaml with model.normals_depth_slopes: the normal network also
# sees the surface slopes of the filled depth (pdcmap.completion.networks.depth_slopes),
# nearly linear in the normal, so that on measured pixels it learns the normal from the
# depth (model card pdcmap/models/default.md, "The auxiliary networks trained properly").
# About 10 min here, on one thread.
#
# Data:   pdcmap make-dataset data/synth --train-scenes 40 --val-scenes 4 --test-scenes 6 \
#             --frames 50 --size 320x240 --seed 0 --workers 2
# Train:  pdcmap train --config pdcmap/configs/aux_trained_slopes.yaml
# Then:   pdcmap train --config pdcmap/configs/laplace_trained_aux_slopes.yaml
out_dir: runs/aux_trained_slopes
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
  normals_depth_slopes: true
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
