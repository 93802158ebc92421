# Fig. 5b: Double DQN NavHD with the robot's 8 sonars against a ring of 108, fig4a's settings
# and protocol otherwise. (The 8-sensor runs are trained here again rather than taken from
# fig4a, so the figure stands on its own; same seeds and settings as fig4a's NavHD.)
name: fig5b
title: "DQN reward with 8 against 108 sensors"
figure: "Fig. 5b"
stages:
  - kind: dqn
    models: [navhd]
    seeds: [0, 1, 2, 3, 4]
    sensors: [8, 108]
    episodes: 10000
    eval_every: 100
    eval_episodes: 10
    profile: nominal
