#!/usr/bin/env bash
# Firmware builds and tests (called by the top-level Makefile; run from the repo root).
#   scripts/firmware.sh host-test        host build (ASan + UBSan) in build/firmware-host, ctest
#   scripts/firmware.sh build            both board images + bench images, size report
#   scripts/firmware.sh fuzz [SECONDS]   libFuzzer on the frame decoder (default 60 s)
# Each step regenerates the message code, the sine table and the golden vectors first.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
GEN=()
if command -v ninja >/dev/null 2>&1; then GEN=(-G Ninja); fi

regenerate() {
    "$PY" -m navhd.wire.msggen
    "$PY" -m navhd.export.tables
}

configure_host() {
    local cc=gcc fuzz=OFF
    if command -v clang >/dev/null 2>&1; then cc=clang; fuzz=ON; fi
    CC=$cc cmake -S firmware -B build/firmware-host "${GEN[@]}" -DNAVHD_SANITIZE=ON \
        -DNAVHD_FUZZ=$fuzz >/dev/null
}

size_line() {  # board image: flash = text + data (rodata is in text), RAM = data + bss
    arm-none-eabi-size -B "$2" | awk -v name="$1" 'NR == 2 {
        printf "%-26s flash %6d B (text %d + data %d)   RAM %6d B (data %d + bss %d, stack not included)\n",
               name, $1 + $2, $1, $2, $2 + $3, $2, $3 }'
}

case "${1:-}" in
host-test)
    regenerate
    configure_host
    cmake --build build/firmware-host
    ctest --test-dir build/firmware-host --output-on-failure
    ;;
build)
    regenerate
    "$PY" -m navhd.export.bench_models build/firmware-bench-models
    for board in nrf52833 mps2-an386; do
        dir=build/firmware-${board%%-*}
        mkdir -p build
        # the lock navhd_bringup.qemu.build_image takes: one build of a board folder at a time
        (
            flock 9
            cmake -S firmware -B "$dir" "${GEN[@]}" \
                -DCMAKE_TOOLCHAIN_FILE="$PWD/firmware/cmake/arm-none-eabi.cmake" \
                -DNAVHD_BOARD="$board" -DNAVHD_BENCH_MODEL_DIR="$PWD/build/firmware-bench-models" \
                >/dev/null
            cmake --build "$dir"
        ) 9>>"build/.firmware-$board.lock"
    done
    echo "== size report (arm-none-eabi-size) =="
    size_line "nrf52833 navhd_fw.elf" build/firmware-nrf52833/navhd_fw.elf
    size_line "mps2-an386 navhd_fw.elf" build/firmware-mps2/navhd_fw.elf
    for m in navhd dnn reacthd; do
        size_line "bench_$m.elf" "build/firmware-nrf52833/bench_$m.elf"
    done
    flash=$(arm-none-eabi-size -B build/firmware-nrf52833/navhd_fw.elf | awk 'NR == 2 { print $1 + $2 }')
    echo "nrf52833 image: $flash B of flash; target <= 10200 B (the paper's 10.2 kB for the model)"
    ;;
fuzz)
    seconds=${2:-60}
    regenerate
    configure_host
    cmake --build build/firmware-host --target fuzz_frame
    mkdir -p build/firmware-host/fuzz_corpus
    build/firmware-host/fuzz_frame -max_total_time="$seconds" -max_len=1200 -print_final_stats=1 \
        build/firmware-host/fuzz_corpus build/firmware-host/fuzz_seeds
    ;;
*)
    echo "usage: $0 host-test | build | fuzz [SECONDS]" >&2
    exit 2
    ;;
esac
