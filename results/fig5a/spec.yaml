# Fig. 5a: imitation test accuracy against the sensor count, on the user-play dataset recorded
# the paper's way (navhd_bringup.experiments.userplay: 3 minutes of the chaser's random walk,
# then 3 minutes of chasing with pauses; the same trajectory read by every sensor count), the
# paper's 8:2 split (navhd.learn.imitation.ImitationConfig), trained until early stopping.
# 8 sensors are the robot's own layout, the others rings. The paper goes beyond 108; we stop at
# 128, navhd.layout.MAX_SENSORS (the SensorLayout message's limit), so 216 is not run.
name: fig5a
title: "Imitation accuracy against the number of sensors"
figure: "Fig. 5a"
stages:
  - kind: imitation
    models: [navhd, dnn, reacthd]
    seeds: [0, 1, 2, 3, 4]
    sensors: [8, 16, 32, 64, 108, 128]
    minutes: 6.0
    dataset_seed: 0
    eval_episodes: 10
    # The 8:2 split by whole stretches of time (10 blocks of ~36 s, 2 held out; validation the
    # same way inside the rest): at 5 Hz neighbouring frames are near copies, and a random-frame
    # split tests on the twins of trained frames (0.80 vs 0.73 test accuracy at 8 sensors).
    set: {split_blocks: 10}
