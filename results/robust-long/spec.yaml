# Issue 15, longer training: NavHD alone (the model the firmware runs), the robust recipe against
# the paper's at 3,000 episodes (3x the robust experiment's pass, the shipped model's length),
# 5 training seeds, with the quantized firmware in the loop (QEMU) beside the float policy in
# nominal and field. Test seeds 500000 + seed, the same worlds and episodes as the robust
# experiment, so its oracle's figures are this experiment's ceiling too.
# The shipped model is chosen from this grid by a rule fixed before it ran (docs/ROBUST.md,
# "Shipping rule"): the robust-recipe run whose best.pt has the highest validation distance;
# no test episode is consulted.
name: robust-long
title: "Longer training: the robust recipe vs the paper's for NavHD, firmware in the loop"
figure: "Issue 15"
stages:
  - kind: dqn
    name: paper
    models: [navhd]
    seeds: [0, 1, 2, 3, 4]
    episodes: 3000
    eval_every: 100
    eval_episodes: 10
    profile: nominal
  - kind: dqn
    name: robust
    recipe: robust
    models: [navhd]
    seeds: [0, 1, 2, 3, 4]
    episodes: 3000
    eval_every: 100
    eval_episodes: 20
  # variants of the robust recipe (docs/ROBUST.md, "Variants of the robust recipe"), added
  # after the first pass showed robust's validation flat after ~1,000 episodes
  - kind: dqn
    name: robust-select
    recipe: robust-select
    models: [navhd]
    seeds: [0, 1, 2, 3, 4]
    episodes: 3000
    eval_every: 100
    eval_episodes: 20
  - kind: dqn
    name: robust-mix
    recipe: robust-mix
    models: [navhd]
    seeds: [0, 1, 2, 3, 4]
    episodes: 3000
    eval_every: 100
    eval_episodes: 20
  # validation at 100 episodes (docs/ROBUST.md, "Validation at 100 episodes"), added after the
  # variants tied at 20: the same recipes and seeds, 5x the validation episodes
  - kind: dqn
    name: robust-val100
    recipe: robust
    variant: val100
    models: [navhd]
    seeds: [0, 1, 2, 3, 4]
    episodes: 3000
    eval_every: 100
    eval_episodes: 100
  - kind: dqn
    name: robust-select-val100
    recipe: robust-select
    variant: val100
    models: [navhd]
    seeds: [0, 1, 2, 3, 4]
    episodes: 3000
    eval_every: 100
    eval_episodes: 100
  - {kind: test, name: nominal, episodes: 50, profile: nominal, policy: float}
  - {kind: test, name: field, episodes: 50, profile: field, policy: float}
  - {kind: test, name: heldout-wide, episodes: 50, profile: heldout-wide, policy: float}
  - {kind: test, name: heldout-tight, episodes: 50, profile: heldout-tight, policy: float}
  - {kind: test, name: heldout-fast, episodes: 50, profile: heldout-fast, policy: float}
  - {kind: test, name: heldout-crowd, episodes: 50, profile: heldout-crowd, policy: float}
  - {kind: test, name: nominal-firmware, episodes: 50, profile: nominal, policy: firmware, models: [navhd],
     recipes: [robust]}
  - {kind: test, name: field-firmware, episodes: 50, profile: field, policy: firmware, models: [navhd],
     recipes: [robust]}
