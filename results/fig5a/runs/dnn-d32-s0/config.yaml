algo: imitation
model: dnn
episodes: 1000
seed: 0
sensors: 32
profile: nominal
env: navhd_sim
eval_every: 100
eval_episodes: 10
data:
- results/fig5a/data/imitation/userplay-d32-s0.npz
trainer:
  lr: 0.001
  batch_size: 64
  test_frac: 0.2
  val_frac: 0.1
  split_blocks: 10
  patience: 10
  max_epochs: 200
model_hyper: {}
resumes: 0
model_hyper_full:
  d: 32
  k: 4
  hidden:
  - 256
  - 128
  - 64
  dropout: 0.1
  negative_slope: 0.01
pairs: 1800
