#!/usr/bin/env bash
# Put the NavHD firmware on a BBC micro:bit v2 (nRF52833), called by `make flash`.
#   scripts/flash.sh [--build-only]
#   MODEL=runs/x/model.pt scripts/flash.sh    link that checkpoint (exported with `navhd export`)
# Builds build/firmware-flash/navhd_fw.hex (arm-none-eabi-objcopy -O ihex), then, in this order:
#   1. a mounted MICROBIT drive (the board's DAPLink USB disk): copy the .hex onto it;
#   2. else a debug probe that `pyocd list` sees: `pyocd flash -t nrf52833`;
#   3. else say what to do, and exit 3.
# MICROBIT_MOUNTS (space-separated folders) replaces the usual places a MICROBIT drive is looked
# for; PYOCD replaces the pyocd command. --build-only stops after the .hex.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
OUT=build/firmware-flash
HEX=$OUT/navhd_fw.hex
PYOCD=${PYOCD:-pyocd}
BUILD_ONLY=0
[[ ${1:-} == --build-only ]] && BUILD_ONLY=1

say() { echo "flash: $*"; }
die() { echo "flash: error: $*" >&2; exit 2; }

for tool in arm-none-eabi-gcc arm-none-eabi-objcopy cmake; do
    command -v "$tool" >/dev/null || die "$tool is not installed (apt: gcc-arm-none-eabi cmake)"
done

# --- the model: the shipped one, or MODEL exported into the build folder ----------------------
model_dir=$PWD/firmware/models
if [[ -n ${MODEL:-} ]]; then
    [[ -f $MODEL ]] || die "MODEL=$MODEL: no such checkpoint"
    model_dir=$PWD/$OUT/model
    say "exporting $MODEL for the firmware (navhd export)"
    "$PY" -m navhd_bringup export --model "$MODEL" --out "$model_dir" >/dev/null \
        || die "navhd export --model $MODEL failed (run it by hand to see why)"
fi
[[ -f $model_dir/navhd_model_blob.h ]] || die "no navhd_model_blob.h in $model_dir"

# --- build the nrf52833 image and its Intel HEX ------------------------------------------------
"$PY" -m navhd.wire.msggen >/dev/null
gen=()
command -v ninja >/dev/null && gen=(-G Ninja)
cmake -S firmware -B "$OUT" "${gen[@]}" -DCMAKE_TOOLCHAIN_FILE="$PWD/firmware/cmake/arm-none-eabi.cmake" \
    -DNAVHD_BOARD=nrf52833 -DNAVHD_MODEL_DIR="$model_dir" >/dev/null
cmake --build "$OUT" --target navhd_fw >/dev/null
arm-none-eabi-objcopy -O ihex "$OUT/navhd_fw.elf" "$HEX"
flash=$(arm-none-eabi-size -B "$OUT/navhd_fw.elf" | awk 'NR == 2 { print $1 + $2 }')
say "built $HEX: $flash B of flash, model from $model_dir"
[[ $BUILD_ONLY == 1 ]] && exit 0

# --- 1. a MICROBIT drive -----------------------------------------------------------------------
user=${USER:-$(id -un)}
mounts=${MICROBIT_MOUNTS:-"/media/$user/MICROBIT /run/media/$user/MICROBIT /media/MICROBIT /mnt/MICROBIT /Volumes/MICROBIT"}
for dir in $mounts; do
    # DAPLink's drive holds DETAILS.TXT; a folder merely named MICROBIT is not the board.
    if [[ -d $dir && -f $dir/DETAILS.TXT ]]; then
        say "copying to the MICROBIT drive at $dir"
        cp "$HEX" "$dir/navhd_fw.hex"
        sync
        say "flashed by copy: DAPLink programs the nRF52833 and resets it (the drive remounts;"
        say "a FAIL.TXT on it afterwards says why it refused)"
        exit 0
    fi
done

# --- 2. pyocd and a probe ----------------------------------------------------------------------
if command -v "$PYOCD" >/dev/null; then
    probes=$("$PYOCD" list 2>/dev/null || true)
    # pyocd list prints one numbered row per probe; "No available debug probes" otherwise.
    if grep -Eq '^[[:space:]]*[0-9]+[[:space:]]' <<<"$probes"; then
        say "flashing with pyocd (probe: $(grep -Em1 '^[[:space:]]*[0-9]+[[:space:]]' <<<"$probes" | xargs))"
        "$PYOCD" flash -t nrf52833 "$HEX"
        say "flashed with pyocd"
        exit 0
    fi
    pyocd_state="pyocd sees no probe"
else
    pyocd_state="pyocd is not installed (pip install pyocd)"
fi

# --- 3. neither --------------------------------------------------------------------------------
cat >&2 <<EOF
flash: the .hex is built but not flashed: no MICROBIT drive (looked in: $mounts)
flash: and $pyocd_state. To flash, either
flash:   - plug the micro:bit in by USB: it shows up as a drive named MICROBIT (mount it if your
flash:     desktop does not), then run make flash again, or copy $HEX onto it;
flash:   - or install pyocd (pip install pyocd), check that \`pyocd list\` shows the board, and run
flash:     make flash again (it runs: pyocd flash -t nrf52833 $HEX).
EOF
exit 3
