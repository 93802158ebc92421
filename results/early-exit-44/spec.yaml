# Issue 16: the early-exit spec's training at tau 44, between tau 40 (under 2,630 instructions)
# and tau 48 (the driving at parity, ~2,840 instructions) under the shipped recipe
# (docs/RESULTS.md), to place the trade-off; same seeds, episodes and tests, paired by seed
# with robust-long's robust runs.
name: early-exit-44
title: "Prefix-trained NavHD for early exit at tau 44, under the shipped recipe"
figure: "Issue 16"
stages:
  - kind: dqn
    name: robust-adv44
    recipe: robust
    models: [navhd]
    seeds: [0, 1, 2, 3, 4]
    episodes: 3000
    eval_every: 100
    eval_episodes: 20
    set: {fast_navhd: false, advantage_tau: 44}
  - {kind: test, name: nominal, episodes: 50, profile: nominal, policy: float}
  - {kind: test, name: field, episodes: 50, profile: field, policy: float}
