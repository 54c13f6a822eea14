# The shipped beyond-range classifier (pdcmap/models/default.range.pt), on the shipped model:
#   pdcmap make-dataset data/synth --train-scenes 40 --val-scenes 4 --test-scenes 6 --frames 50 --size 320x240 --seed 0 --workers 2
#   pdcmap train-range --config pdcmap/configs/beyond_range.yaml
checkpoint: ""
train: [data/synth/train]
out: runs/beyond_range/default.range.pt
sensor_range_m: 6.0
steps: 600
batch_size: 8
lr: 0.001
crop: [128, 160]
max_samples: 3200
range_quantiles: [0.3, 0.55, 0.8]
seed: 0
threads: 2
workers: 1
save_every: 100
