algo: imitation
model: navhd
episodes: 1000
seed: 2
sensors: 128
profile: nominal
env: navhd_sim
eval_every: 100
eval_episodes: 10
data:
- results/fig5a/data/imitation/userplay-d128-s0.npz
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
  n: 256
  d: 128
  k: 4
  sigma: 1.0
pairs: 1800
