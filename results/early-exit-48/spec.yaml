# Issue 16: the early-exit spec's training at tau 48 (round 2's tau 48 kept the driving under the
# paper recipe but decided late: ~3,150 instructions), to place the trade-off under the shipped
# recipe; same seeds, episodes and tests, paired by seed with robust-long's robust runs.
name: early-exit-48
title: "Prefix-trained NavHD for early exit at tau 48, under the shipped recipe"
figure: "Issue 16"
stages:
  - kind: dqn
    name: robust-adv48
    recipe: robust
    models: [navhd]
    seeds: [0, 1, 2, 3, 4]
    episodes: 3000
    eval_every: 100
    eval_episodes: 20
    set: {fast_navhd: false, advantage_tau: 48}
  - {kind: test, name: nominal, episodes: 50, profile: nominal, policy: float}
  - {kind: test, name: field, episodes: 50, profile: field, policy: float}
