# Table IV: resource use on the target hardware for NavHD, the DNN and ReactHD, measured by
# bench/bench_firmware.py (bench images for the nRF52833 memory map: flash, RAM, stack,
# instructions counted exactly under unicorn; cycles from a Cortex-M4 timing model and energy
# at the paper's 39 mW are estimates until measured on the board).
name: table4
title: "Resource usage on the target hardware"
figure: "Table IV"
stages:
  - kind: firmware_bench
    models: [navhd, dnn, reacthd]
