# Fig. 4a: Double DQN learning curves of NavHD against the hardware-sized DNN and ReactHD.
# Paper settings (Table III = navhd.learn.dqn.DQNConfig's defaults: gamma 0.99, lr 1e-3,
# eps 1.0 -> 0.1 decaying 0.999 per episode, batch 64, target update every 50 updates, n = 256;
# reward r = alpha - 100 beta, 4 primitives, the robot's 8 sonars), evaluated every 100 episodes
# with 10 greedy trials on validation seeds, up to 10,000 episodes; 5 training seeds per model.
# On 2 cores the full grid is long: `navhd experiment fig4a --episodes N` runs a shorter pass
# and a later pass without the cap extends the same runs.
name: fig4a
title: "DQN learning curves: NavHD vs DNN vs ReactHD"
figure: "Fig. 4a"
stages:
  - kind: dqn
    models: [navhd, dnn, reacthd]
    seeds: [0, 1, 2, 3, 4]
    sensors: [8]
    episodes: 10000
    eval_every: 100
    eval_episodes: 10
    profile: nominal
