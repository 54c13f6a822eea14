# The shipped residual model (pdcmap/models/residual.pt):
#   pdcmap make-dataset data/synth --train-scenes 40 --val-scenes 4 --test-scenes 6 --frames 50 --size 320x240 --seed 0 --workers 2
#   pdcmap train-residual --config pdcmap/configs/residual.yaml
train: [data/synth/train]
val: [data/synth/val]
out_dir: runs/residual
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
