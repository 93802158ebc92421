# Fig. 4d: NavHD's ablations under fig4a's DQN and protocol (fig4a's NavHD is the reference):
# no trigonometric encoder (navhd-notrig) and a permutation history of frames (navhd-perm).
name: fig4d
title: "Ablations: NavHD without trig, NavHD with a permutation history"
figure: "Fig. 4d"
stages:
  - kind: dqn
    models: [navhd-notrig, navhd-perm]
    seeds: [0, 1, 2, 3, 4]
    sensors: [8]
    episodes: 10000
    eval_every: 100
    eval_episodes: 10
    profile: nominal
