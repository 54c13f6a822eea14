# The configuration that trained the shipped pdcmap/models/default.pt (see its model card).
#
# Data:   pdcmap make-dataset data/synth --train-scenes 40 --val-scenes 4 --test-scenes 6 \
#             --frames 50 --size 320x240 --seed 0 --workers 2
# Train:  pdcmap train --config pdcmap/configs/shipped.yaml       (add --resume after a kill)
#
# A short schedule sized to fit one working session on a shared 2-core CPU: 800 of the
# 2000 training frames (spread over all 40 scenes), small crops, then one epoch of
# fine-tuning on full frames. pdcmap/configs/default.yaml is the longer schedule.
out_dir: runs/shipped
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
  epochs: 1
  lr: 0.0003
  warmup_steps: 10
  size: [240, 320]
batch_size: 4
checkpoint_every: 100
log_every: 20
select_metric: hole_rmse
