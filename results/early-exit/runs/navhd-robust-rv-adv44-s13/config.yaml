algo: dqn
model: navhd
episodes: 3000
seed: 13
sensors: null
profile: randomized
env: navhd_sim
eval_every: 100
eval_episodes: 20
data: []
trainer:
  gamma: 0.99
  lr: 0.001
  batch_size: 64
  target_update_interval: 50
  eps_start: 1.0
  eps_decay: 0.999
  eps_min: 0.1
  buffer_size: 100000
  learning_starts: 1000
  train_freq: 1
  gradient_steps: 1
  max_grad_norm: 10.0
  huber_delta: 1.0
  num_envs: 8
  fast_navhd: false
  n_step: 1
  per_alpha: 0.0
  per_beta0: 0.4
  per_beta_episodes: 3000
  per_eps: 0.001
  progress_reward: 0.0
model_hyper:
  advantage_tau: 44
resumes: 0
recipe: robust-rv
recipe_settings:
  name: robust-rv
  profile: randomized
  eval_profile: randomized
  trainer: {}
  select_best: true
  doc: robust's training and validation; best.pt = of the 5 best evaluations, the
    best on 100 fresh randomized validation worlds
  revalidate_top: 5
  revalidate_episodes: 100
  selection_rule: 'best.pt = of the 5 evaluations with the highest eval_distance_mean
    on the validation worlds (ties: the earlier one, episode 0 included), the one
    with the highest mean distance on 100 re-validation worlds (seed + 20000; ties:
    the earlier one)'
eval_profile: randomized
model_hyper_full:
  n: 256
  d: 8
  k: 4
  sigma: 1.0
  advantage_tau: 44
