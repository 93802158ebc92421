# Issue 15: the robust recipe (navhd train --recipe robust: domain randomization, validation on
# randomized worlds of validation seeds, best.pt by the pre-declared rule; navhd_bringup.recipes,
# docs/ROBUST.md) against the paper's (Table III in nominal, the last checkpoint), 5 training
# seeds, NavHD and the hardware-sized DNN. Tested in nominal, zero-shot in field and in the four
# held-out worlds (fixed before tuning), 50 episodes each on test seeds 500000 + seed; the oracle
# (full state, search with the simulator) plays the same episodes as the ceiling, once per seed.
name: robust
title: "Robust recipe vs the paper's: seeds, worlds, and the oracle's ceiling"
figure: "Issue 15"
stages:
  - kind: dqn
    name: paper
    models: [navhd, dnn]
    seeds: [0, 1, 2, 3, 4]
    episodes: 10000
    eval_every: 100
    eval_episodes: 10
    profile: nominal
  - kind: dqn
    name: robust
    recipe: robust
    models: [navhd, dnn]
    seeds: [0, 1, 2, 3, 4]
    episodes: 10000
    eval_every: 100
    eval_episodes: 20
  - {kind: test, name: nominal, episodes: 50, profile: nominal, policy: float}
  - {kind: test, name: field, episodes: 50, profile: field, policy: float}
  - {kind: test, name: heldout-wide, episodes: 50, profile: heldout-wide, policy: float}
  - {kind: test, name: heldout-tight, episodes: 50, profile: heldout-tight, policy: float}
  - {kind: test, name: heldout-fast, episodes: 50, profile: heldout-fast, policy: float}
  - {kind: test, name: heldout-crowd, episodes: 50, profile: heldout-crowd, policy: float}
  - {kind: test, name: oracle-nominal, episodes: 50, profile: nominal, policy: oracle,
     models: [navhd], recipes: [paper]}
  - {kind: test, name: oracle-field, episodes: 50, profile: field, policy: oracle,
     models: [navhd], recipes: [paper]}
  - {kind: test, name: oracle-heldout-wide, episodes: 50, profile: heldout-wide, policy: oracle,
     models: [navhd], recipes: [paper]}
  - {kind: test, name: oracle-heldout-tight, episodes: 50, profile: heldout-tight,
     policy: oracle, models: [navhd], recipes: [paper]}
  - {kind: test, name: oracle-heldout-fast, episodes: 50, profile: heldout-fast, policy: oracle,
     models: [navhd], recipes: [paper]}
  - {kind: test, name: oracle-heldout-crowd, episodes: 50, profile: heldout-crowd,
     policy: oracle, models: [navhd], recipes: [paper]}
