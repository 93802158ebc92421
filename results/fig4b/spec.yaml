# Fig. 4b: zero-shot transfer of fig4a's final policies (its last checkpoints, no fine-tuning):
# distance before a collision over 10 trials per model and seed. The paper's real robot is
# stood in for by the `field` profile (sonar noise, latency, motor asymmetry) with the float
# model, and by the quantized model in the firmware under QEMU (hardware in the loop), where
# only NavHD can run: the app firmware runs NavHD; DNN and ReactHD exist only as bench images
# (Table IV). The nominal test episodes (50 per run) give the in-distribution reference.
# Test seeds are schema.TEST_SEED_BASE + the training seed: disjoint from training and
# validation, the same for every model (paired episodes).
name: fig4b
title: "Zero-shot transfer: field profile and the firmware in the loop"
figure: "Fig. 4b"
stages:
  - kind: test
    name: field-float
    source: fig4a
    episodes: 10
    profile: field
    policy: float
  - kind: test
    name: field-firmware
    source: fig4a
    models: [navhd]
    episodes: 10
    profile: field
    policy: firmware
  - kind: test
    name: nominal-float
    source: fig4a
    episodes: 50
    profile: nominal
    policy: float
