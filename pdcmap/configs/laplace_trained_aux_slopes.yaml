# pdcmap/configs/laplace_trained_aux.yaml on the auxiliary networks of
# pdcmap/configs/aux_trained_slopes.yaml (the normal network sees the depth's surface
# slopes). Measured in the model card (pdcmap/models/default.md, "The auxiliary networks
# trained properly"). About 5 min here.
#
# Train:  pdcmap train --config pdcmap/configs/aux_trained_slopes.yaml
#         pdcmap train --config pdcmap/configs/laplace_trained_aux_slopes.yaml [--seed N]
out_dir: runs/laplace_trained_aux_slopes
aux_from: runs/aux_trained_slopes/model.pt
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
  normals_depth_slopes: true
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
