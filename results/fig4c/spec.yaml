# Fig. 4c: the CPU-only baselines in NavHD's Q-learning framework, same DQN and protocol as
# fig4a (its NavHD runs are the reference): DNN-qual (an extra 512-wide hidden layer),
# ReactHD-qual (hypervectors of 10,000) and LDC, both the float relaxation (ldc) and LDC as
# designed, binarized (ldc-bin): the paper does not say which it ran.
name: fig4c
title: "CPU-only baselines: DNN-qual, ReactHD-qual, LDC"
figure: "Fig. 4c"
stages:
  - kind: dqn
    models: [dnn-qual, reacthd-qual, ldc, ldc-bin]
    seeds: [0, 1, 2, 3, 4]
    sensors: [8]
    episodes: 10000
    eval_every: 100
    eval_episodes: 10
    profile: nominal
