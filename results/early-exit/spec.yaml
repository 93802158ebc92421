# Issue 16: NavHD trained so that a prefix of its dimensions decides (the advantage envelope,
# `advantage_tau`, docs/EARLY_TERMINATION.md) under the shipped recipe (robust), 5 training
# seeds x 3,000 episodes, against the shipped recipe's own runs in `robust-long` (same seeds,
# same test seeds 500000 + s and worlds: paired by seed). tau 40 lies in the gap the round-2
# sweep left between tau 32 (cheap, loses the driving) and tau 48 (drives, decides late). The
# firmware figures (instructions at the statistical rule's agreement) come from
# `bench/bench_firmware.py --early-exit` on these runs' best.pt.
name: early-exit
title: "Prefix-trained NavHD for early exit, under the shipped recipe"
figure: "Issue 16"
stages:
  - kind: dqn
    name: robust-adv40
    recipe: robust
    models: [navhd]
    seeds: [0, 1, 2, 3, 4]
    episodes: 3000
    eval_every: 100
    eval_episodes: 20
    set: {fast_navhd: false, advantage_tau: 40}
  - {kind: test, name: nominal, episodes: 50, profile: nominal, policy: float}
  - {kind: test, name: field, episodes: 50, profile: field, policy: float}
