# Issue 12's ablation: the residual network trained on the geometry *without* its plane
# priors (prior_weight 0: no room-plane depth in the solve), everything else as
# residual.yaml (the shipped pdcmap/models/residual.pt). The geometry settings are stored
# with the model, so `--method residual --checkpoint runs/residual_no_plane_priors/model.pt`
# runs the same geometry.
#   pdcmap make-dataset data/synth --train-scenes 40 --val-scenes 4 --test-scenes 6 --frames 50 --size 320x240 --seed 0 --workers 2
#   pdcmap train-residual --config pdcmap/configs/residual_no_plane_priors.yaml
train: [data/synth/train]
val: [data/synth/val]
out_dir: runs/residual_no_plane_priors
frames_per_sequence: 24
variants: [own, range, transplant]
steps: 2000
batch_size: 8
crop: [128, 160]
lr: 0.001
seed: 0
workers: 2
threads: 2
save_every: 100
model:
  width: 8
  levels: 4
  r_max: 2.0
  likelihood: laplace
  image_width: 320
geometry:
  prior_weight: 0.0
