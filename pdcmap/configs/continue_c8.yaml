# Continued training of the shipped completion network (c = 8) from pdcmap/models/default.pt:
# 3 more epochs (3000 steps) on twice the scenes, with larger crops (more context around
# far-wall holes). An experiment, not the shipped model.
#
# Data:   pdcmap make-dataset data/synth --train-scenes 80 --val-scenes 4 --test-scenes 6 \
#             --frames 50 --size 320x240 --seed 0 --workers 2
#         (val / test scenes are shipped.yaml's: split seeds do not depend on the counts)
# Train:  pdcmap train --config pdcmap/configs/continue_c8.yaml     (add --resume after a kill)
#
# Measured (2026-12-17, 51 min at about 1 step/s on the 2-core CPU): validation hole RMSE
# 1.977 -> 1.856 m, but validation NLL -4.48 -> -2.18. Its RC vs R, bench_e2e at 3 cm:
# office 3000008 1.247x (shipped 1.241x), apartment 3000002 1.35x (1.31x), apartment
# 3000017 1.296x (1.32x), hall 3000001 1.58x (1.54x). Mixed, so it did not replace the
# shipped model: the 1.3x bar on a third family needs a wider network (issue 5).
out_dir: runs/continue_c8
seed: 1
init_from: pdcmap/models/default.pt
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
aux:
  epochs: 0
completion:
  epochs: 3
  lr: 0.0005
  warmup_steps: 30
  size: [192, 256]
finetune:
  epochs: 0
batch_size: 4
checkpoint_every: 100
log_every: 20
select_metric: hole_rmse
