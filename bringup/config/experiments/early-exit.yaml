# Issue 16: NavHD trained so that a prefix of its dimensions decides (the advantage envelope,
# `advantage_tau`, docs/EARLY_TERMINATION.md) under the shipped recipe (robust), against that
# recipe's own plain runs trained here (the control: the same seeds, test seeds 500000 + s and
# worlds, so paired by seed; bit for bit robust-long's robust runs for seeds 0-4). tau 40, 44
# and 48 place the trade-off between instructions and driving: 40 with 5 seeds, 44 (the one
# that met both targets as point estimates on 5 seeds) and the control with 10, then 30, and 48
# (at parity in driving on 5 seeds) with 10 once tau 44 missed the field band at 10 seeds. The
# firmware figures (instructions at the statistical rule's agreement) come from
# `bench/bench_firmware.py --early-exit` on these runs' best.pt. The early-exit model shipped
# is chosen from the tau-44 runs by the rule in docs/EARLY_TERMINATION.md ("Shipping rule for
# an early-exit model"), written before seeds 5-9 were trained. Its recipe gate failed at 10
# seeds (field 0.93x); tau 44 and the control then went to 30 seeds for one final look, declared
# before seeds 10-29 trained ("Round 5" there), where it failed too (0.90x nominal, 0.95x field).
# Round 6 (declared there before it ran): tau 44 under recipe robust-rv, the same training with
# best.pt re-validated on 100 fresh worlds, against the same control; and, not gated, the control
# under robust-rv too (stage robust-rv): what re-validation alone does to the shipped recipe.
name: early-exit
title: "Prefix-trained NavHD for early exit, under the shipped recipe"
figure: "Issue 16"
stages:
  - kind: dqn
    name: robust
    recipe: robust
    models: [navhd]
    seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29]
    episodes: 3000
    eval_every: 100
    eval_episodes: 20
  - kind: dqn
    name: robust-adv40
    recipe: robust
    variant: adv40
    models: [navhd]
    seeds: [0, 1, 2, 3, 4]
    episodes: 3000
    eval_every: 100
    eval_episodes: 20
    set: {fast_navhd: false, advantage_tau: 40}
  - kind: dqn
    name: robust-adv44
    recipe: robust
    variant: adv44
    models: [navhd]
    seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29]
    episodes: 3000
    eval_every: 100
    eval_episodes: 20
    set: {fast_navhd: false, advantage_tau: 44}
  - kind: dqn
    name: robust-adv48
    recipe: robust
    variant: adv48
    models: [navhd]
    seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
    episodes: 3000
    eval_every: 100
    eval_episodes: 20
    set: {fast_navhd: false, advantage_tau: 48}
  - kind: dqn
    name: robust-rv
    recipe: robust-rv
    models: [navhd]
    seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29]
    episodes: 3000
    eval_every: 100
    eval_episodes: 20
  - kind: dqn
    name: robust-rv-adv44
    recipe: robust-rv
    variant: adv44
    models: [navhd]
    seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29]
    episodes: 3000
    eval_every: 100
    eval_episodes: 20
    set: {fast_navhd: false, advantage_tau: 44}
  - {kind: test, name: nominal, episodes: 50, profile: nominal, policy: float}
  - {kind: test, name: field, episodes: 50, profile: field, policy: float}
