# The shipped lower-bound head (pdcmap/models/default.bound.pt), on the shipped model:
#   pdcmap make-dataset data/synth --train-scenes 40 --val-scenes 4 --test-scenes 6 --frames 50 --size 320x240 --seed 0 --workers 2
#   pdcmap train-bound --config pdcmap/configs/bound.yaml
checkpoint: ""
train: [data/synth/train]
out: runs/bound/default.bound.pt
levels: [0.05, 0.1, 0.2]
steps: 800
batch_size: 8
lr: 0.001
crop: [128, 160]
max_samples: 3200
range_quantiles: [0.3, 0.55, 0.8]
seed: 0
threads: 2
workers: 1
save_every: 100
