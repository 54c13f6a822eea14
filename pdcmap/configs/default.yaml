# The shipped default CPU model (pdcmap/models/default.pt).
#
# Data:   pdcmap make-dataset data/synth --train-scenes 42 --val-scenes 6 --test-scenes 6 \
#             --frames 50 --size 320x240 --seed 0 --workers 2
#         (6 validation scenes = one per scene family: the families differ a lot in how
#         much of a frame lies beyond the sensor's 6 m range)
# Train:  pdcmap train --config pdcmap/configs/default.yaml        (add --resume after a kill)
#
# Base width c = 8 (the paper's is 64) so that the whole pipeline runs in about 0.2 s per
# 320x240 frame and trains in 1-2 hours on 2 CPU cores: small crops first, then a short
# fine-tune on full 320x240 frames. The auxiliary U-Nets run at half resolution. The
# loss is the paper's plain NLL (loss.nll_beta 0): beta-NLL (0.5) was tried and made the
# depth overshoot in holes beyond the sensor's range.
out_dir: runs/default
seed: 0
data:
  root: data/synth
  size: [240, 320]
  max_val_frames: 120
  workers: 1              # one loader process overlaps PNG decoding with training
model:
  variant: two_decoders
  width: 8
  normals_width: 8
  boundary_width: 8
  bc_width: 8
  aux_downsample: 2       # normal and boundary U-Nets at 160x120: 4x cheaper
aux:
  epochs: 3
  lr: 0.002
  warmup_steps: 50
  size: [128, 160]
completion:
  epochs: 8
  lr: 0.0005
  warmup_steps: 100
  size: [128, 160]
finetune:
  epochs: 2
  lr: 0.0003
  warmup_steps: 20
  size: [240, 320]
batch_size: 4
checkpoint_every: 200
log_every: 20
select_metric: hole_rmse
