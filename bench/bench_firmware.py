"""Firmware benchmark: Table IV measured the same way for NavHD, the DNN and ReactHD.

Every model is a bench image (firmware/bench/bench_main.c) linked like the firmware: same startup,
linker script and flags, for the nRF52833 memory map. For each one:

- flash = text + rodata + data and RAM = data + bss from arm-none-eabi-size -A, plus the worst
  stack of one inference from -fstack-usage/-fcallgraph-info (assembly frames from their push
  lists), cross-checked by painting the stack under unicorn;
- instructions of one inference, counted exactly under unicorn (IT blocks corrected), over
  seeded inputs;
- cycles from a Cortex-M4 timing model (navhd.export.thumbcount; an estimate until measured on
  the board) and energy = cycles / 64 MHz * 39 mW (the paper's board power).

It also reports the whole nrf52833 firmware image. Writes bench/results/firmware.json.
Run: .venv/bin/python bench/bench_firmware.py  (builds first with scripts/firmware.sh build).
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
BUILD = REPO / "build" / "firmware-nrf52833"
RESULTS = REPO / "bench" / "results" / "firmware.json"
SHIPPED_EARLY_EXIT = REPO / "models" / "navhd_early_exit" / "model.pt"
CPU_HZ = 64e6
BOARD_POWER_W = 0.039
PAPER_TABLE_IV = {  # memory kB, clock cycles k, energy mJ (section V-B)
    "dnn": (263.8, 2.9, 3.4),
    "reacthd": (19.5, 8.4, 9.9),
    "navhd": (10.2, 0.9, 1.1),
}
TARGETS = {"image_flash_bytes": 10200, "navhd_instructions": 6000, "dnn_ratio": 3.0,
           "reacthd_ratio": 9.0}
SEED = 0

sys.path.insert(0, str(REPO / "src"))


def sections(elf: Path) -> dict[str, int]:
    out = subprocess.run(["arm-none-eabi-size", "-A", str(elf)], check=True,
                         capture_output=True, text=True).stdout
    sizes = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            sizes[parts[0]] = int(parts[1])
    return sizes


def memory(elf: Path) -> dict[str, int]:
    s = sections(elf)
    text = s.get(".isr_vector", 0) + s.get(".text", 0) + s.get(".ARM.exidx", 0)
    rodata, data, bss = s.get(".rodata", 0), s.get(".data", 0), s.get(".bss", 0)
    return {"text": text, "rodata": rodata, "data": data, "bss": bss,
            "flash": text + rodata + data}


def call_graph(target_dir: Path) -> tuple[dict[str, int], dict[str, set[str]]]:
    """Static frame sizes and call edges from GCC's .ci files, plus the assembly's frames. The
    LTO build writes one per link (ltrans*.ci, its names prefixed with the partition's object:
    dropped, as LTO gives colliding static names suffixes of their own); its compile steps
    write none, except for the sources outside LTO."""
    frames: dict[str, int] = {}
    edges: dict[str, set[str]] = {}

    def name(title: str) -> str:
        return re.sub(r"^.*\.ltrans\d+\.o:", "", title)

    for ci in target_dir.rglob("*.ci"):
        text = ci.read_text()
        for title, size in re.findall(r'node: \{ title: "([^"]+)" label: "[^"]*\\n(\d+) bytes',
                                      text):
            frames[name(title)] = max(frames.get(name(title), 0), int(size))
        for src, dst in re.findall(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"',
                                   text):
            edges.setdefault(name(src), set()).add(name(dst))
    asm = (REPO / "firmware" / "src" / "infer_m4.S").read_text()
    # the assembly's own calls (navhd_m4_infer drives the encoder, the sums and the test)
    for name, body in re.findall(r"\n(navhd_m4_\w+):\n(.*?)\.size", asm, re.S):
        edges.setdefault(name, set()).update(re.findall(r"\bbl\s+(\w+)", body))
    for name, regs in re.findall(r"\n(navhd_m4_\w+):\n\s+push\s+\{([^}]*)\}", asm):
        count = 0
        for part in regs.split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = (int(x.strip()[1:]) for x in part.split("-"))
                count += hi - lo + 1
            else:
                count += 1
        frames[name] = 4 * count
    return frames, edges


def worst_stack(root: str, frames: dict[str, int], edges: dict[str, set[str]],
                seen: tuple[str, ...] = ()) -> int:
    if root in seen:
        raise ValueError(f"recursion through {root}")
    below = [worst_stack(c, frames, edges, seen + (root,)) for c in edges.get(root, ())]
    return frames.get(root, 0) + max(below, default=0)


def measure_model(name: str, inputs: np.ndarray) -> dict:
    from navhd.export.thumbcount import RAM, ThumbRunner

    elf = BUILD / f"bench_{name}.elf"
    mem = memory(elf)
    frames, edges = call_graph(BUILD / "CMakeFiles" / f"bench_{name}.dir")
    static_stack = worst_stack("bench_infer_once", frames, edges)
    runner = ThumbRunner(elf)
    if "bench_setup" in runner.elf.symbols:  # the baselines' data needs no set-up
        runner.call("bench_setup")
    counts, cycles = [], []
    painted_low = RAM[0] + RAM[1] - 64 - 64 * 1024
    for s in inputs:
        runner.uc.mem_write(painted_low, b"\xa5" * (64 * 1024))
        runner.write("bench_input", s.astype("<i2").tobytes())
        c = runner.call("bench_infer_once")
        status = int.from_bytes(runner.read("bench_status", 4), "little", signed=True)
        if status != 0:
            raise RuntimeError(f"{name}: inference returned status {status}")
        counts.append(c.instructions)
        cycles.append(c.cycles)
    used = bytes(runner.uc.mem_read(painted_low, 64 * 1024))
    untouched = len(used) - len(used.lstrip(b"\xa5"))
    dynamic_stack = 64 * 1024 - untouched
    mean_cycles = float(np.mean(cycles))
    return {
        **mem,
        "stack_static": static_stack,
        "stack_measured": dynamic_stack,
        "ram": mem["data"] + mem["bss"] + static_stack,
        "instructions_mean": float(np.mean(counts)),
        "instructions_min": int(min(counts)),
        "instructions_max": int(max(counts)),
        "cycles_estimate": mean_cycles,
        "time_us": mean_cycles / CPU_HZ * 1e6,
        "energy_uj": mean_cycles / CPU_HZ * BOARD_POWER_W * 1e6,
    }


ADAPT_PAIRS = ((1, 0), (3, 2), (0, 3))  # (up, down) of the updates counted per input


def measure_adapt(inputs: np.ndarray) -> dict:
    """On-board learning in the bench_adapt image: navhd_infer_keep (inference keeping h) and
    navhd_adapt_update (one update, rate 16, max_step 2) counted under unicorn, C checked
    against the Python reference (navhd.export.adapt) after every update; the learner's RAM is
    the size of navhd_adapt_t."""
    import re as _re

    from navhd.export import adapt
    from navhd.export.fixed_point import from_blob
    from navhd.export.thumbcount import ThumbRunner

    elf = BUILD / "bench_adapt.elf"
    runner = ThumbRunner(elf)
    runner.call("bench_setup")
    if int.from_bytes(runner.read("bench_status", 4), "little", signed=True) != 0:
        raise RuntimeError("bench_adapt: set-up failed")
    header = (REPO / "firmware" / "models" / "navhd_model_blob.h").read_text()
    model = from_blob(bytes(int(x, 16) for x in _re.findall(r"0x([0-9A-Fa-f]{2})",
                                                            header.split("= {", 1)[1])))
    c, k = model.c_q, model.k_q
    c_addr = int.from_bytes(runner.read("bench_c", 4), "little")  # &bench_ad.c_q
    keep, update = [], []
    for s in inputs:
        runner.write("bench_input", s.astype("<i2").tobytes())
        keep.append(runner.call("bench_infer_once").instructions)
        h = adapt.state_hv(model, s)[0]
        for up, down in ADAPT_PAIRS:
            runner.write("bench_up", bytes([up]))
            runner.write("bench_down", bytes([down]))
            update.append(runner.call("bench_adapt_once").instructions)
            if int.from_bytes(runner.read("bench_status", 4), "little", signed=True) != 0:
                raise RuntimeError("bench_adapt: an update was refused")
            c, k = adapt.update(model, c, k, h, up, down, 16, 2)
            got = np.frombuffer(bytes(runner.uc.mem_read(c_addr, 3 * model.n)), np.int8)
            want = c.reshape(3, model.n // 4, 4).transpose(1, 0, 2).reshape(-1)
            if not np.array_equal(got, want):
                raise RuntimeError("bench_adapt: the ARM update differs from the reference")
    mem = memory(elf)
    return {
        "infer_keep_instructions_mean": float(np.mean(keep)),
        "update_instructions_mean": float(np.mean(update)),
        "update_instructions_min": int(min(update)),
        "update_instructions_max": int(max(update)),
        "update_time_us_at_64mhz_upper": max(update) * 2 / CPU_HZ * 1e6,
        "learner_ram_bytes": runner.elf.symbols["bench_ad"][1],
        "bench_adapt_flash": mem["flash"],
        "updates_checked_against_reference": len(update),
    }


EE_FRAMES = 4000


def early_exit_plans(
    path: Path, frames: int = EE_FRAMES, checkpoints: tuple[int, ...] | None = None
) -> tuple[dict, np.ndarray, object]:
    """Both rules fitted as `navhd export --early-exit [--checkpoints]` fits them (calibration
    frames seed 7919; by default the cheapest checkpoint set within +3% worst case), and the
    held-out frames (seed 0) in the firmware's Q15."""
    import torch
    from navhd_sim.rollouts import simulated_ranges

    from navhd.checkpoint import load_checkpoint
    from navhd.export import early_exit as ee
    from navhd.export import fixed_point as fp
    from navhd.export.exporter import max_ranges_from_layout, navhd_parameters, plain_model

    torch.set_num_threads(1)
    ckpt = load_checkpoint(path)
    model = plain_model(ckpt.build_model().eval())
    B, b, C = navhd_parameters(model)
    max_range = max_ranges_from_layout(ckpt.layout, B.shape[1])
    probe = fp.quantize_navhd(B, b, C, max_range)
    calib = fp.observe_q15(simulated_ranges(model, ckpt.layout, frames, 7919), probe)
    held_m = simulated_ranges(model, ckpt.layout, frames, 0)
    plans = {}
    for rule in ("stat", "exact"):
        def quantize(dims, feedback=ee.FEEDBACK[rule]):
            return fp.quantize_navhd(B, b, C, max_range, calibration_q15=calib,
                                     checkpoints=dims, feedback=feedback)
        plans[rule] = ee.fit(quantize, calib, rule, checkpoints)
    return plans, fp.observe_q15(held_m, probe), (model, held_m, max_range)


def count_early_exit(blob: bytes, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """navhd_infer's instructions and estimated cycles per input for this blob, in the bench
    image under unicorn, each answer checked against fixed_point.infer_early bit for bit."""
    from navhd.export import fixed_point as fp
    from navhd.export.thumbcount import ThumbRunner

    model = fp.from_blob(blob)
    runner = ThumbRunner(BUILD / "bench_navhd.elf")
    m_addr, s_addr, i_addr, a_addr, b_addr = (0x20010000, 0x20010100, 0x20010200, 0x20010300,
                                              0x20012000)
    runner.uc.mem_write(b_addr, blob)
    if runner.call_args("navhd_model_parse", (m_addr, b_addr, len(blob))) != 0:
        raise RuntimeError("bench_navhd refused the early-exit blob")
    want_s, want_a, _ = fp.infer_early(model, inputs)
    counts, cycles = [], []
    for s, ws, wa in zip(inputs, want_s, want_a, strict=True):
        runner.uc.mem_write(i_addr, s.astype("<i2").tobytes())
        c = runner.call("navhd_infer", (m_addr, i_addr, 8, s_addr), stack_args=(4, a_addr))
        got = np.frombuffer(bytes(runner.uc.mem_read(s_addr, 16)), dtype="<i4")
        if c.result != 0 or not np.array_equal(got, ws) or runner.uc.mem_read(a_addr, 1)[0] != wa:
            raise RuntimeError("the ARM early-exit answer differs from the reference")
        counts.append(c.instructions)
        cycles.append(c.cycles)
    return np.array(counts), np.array(cycles, dtype=float)


def measure_early_exit(path: Path, checkpoints: tuple[int, ...] | None = None) -> dict:
    """Exact unicorn counts over the held-out frames for both rules, with agreement against the
    full fixed-point argmax of the same blob."""
    from navhd.export import fixed_point as fp
    from navhd.export.exporter import agreement

    plans, held, (model, held_m, max_range) = early_exit_plans(path, checkpoints=checkpoints)
    out = {"checkpoint": str(path), "frames": len(held)}
    for rule, plan in plans.items():
        blob = fp.to_blob(plan.model)
        counts, cycles = count_early_exit(blob, held)
        _, actions, dims = fp.infer_early(plan.model, held)
        full = fp.infer(plan.model, held)[1]
        out[rule] = {
            "checkpoints": list(plan.dims), "z": plan.z, "blob_bytes": len(blob),
            "instructions_mean": float(counts.mean()), "instructions_max": int(counts.max()),
            "instructions_min": int(counts.min()),
            # the same cycle model and board power as Table IV's full path (measure_model)
            "cycles_estimate": float(cycles.mean()),
            "time_us": float(cycles.mean()) / CPU_HZ * 1e6,
            "energy_uj": float(cycles.mean()) / CPU_HZ * BOARD_POWER_W * 1e6,
            "agreement_with_full_fixed": float(np.mean(actions == full)),
            "dims_mean": float(dims.mean()),
            "stops": {str(m): float(np.mean(dims == m)) for m in sorted(set(dims.tolist()))},
            "full_fixed_vs_float": agreement(model, plan.model, held_m, max_range)[0],
            "calibration": plan.calibration,
        }
        print(f"  {rule}: checkpoints {plan.dims} mean {counts.mean():.0f} max {counts.max()} "
              f"cycles {cycles.mean():.0f} energy {out[rule]['energy_uj']:.3f} uJ "
              f"agreement {out[rule]['agreement_with_full_fixed']:.4f} dims "
              f"{dims.mean():.1f}", flush=True)
    return out


def main() -> int:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    # the default is the one committed early-exit model (models/README.md); the other shaped
    # checkpoints are not committed (docs/EARLY_TERMINATION.md has the commands that train
    # them), and a default read from /tmp would make the bench's work depend on what a machine
    # happens to hold
    parser.add_argument("--early-exit", nargs="*", default=None, metavar="MODEL",
                        help="checkpoints to measure early exit on (default: the shipped "
                             f"early-exit model, {SHIPPED_EARLY_EXIT.relative_to(REPO)}; "
                             "--early-exit alone: none)")
    parser.add_argument("--checkpoints", default=None, metavar="M,M",
                        help="early exit at these checkpoints instead of the exporter's choice")
    args = parser.parse_args()
    forced = tuple(int(x) for x in args.checkpoints.split(",")) if args.checkpoints else None
    subprocess.run([str(REPO / "scripts" / "firmware.sh"), "build"], check=True,
                   stdout=subprocess.DEVNULL)
    rng = np.random.default_rng(SEED)
    inputs = rng.integers(0, 32768, size=(16, 8)).astype(np.int16)
    inputs[0], inputs[1] = 0, 32767
    models = {}
    for name in ("navhd", "dnn", "reacthd"):
        print(f"bench_firmware: counting {name} ...", flush=True)
        models[name] = measure_model(name, inputs)
    print("bench_firmware: counting on-board learning ...", flush=True)
    learning = measure_adapt(inputs)
    image = memory(BUILD / "navhd_fw.elf")
    frames, edges = call_graph(BUILD / "CMakeFiles" / "navhd_fw.dir")
    # from the reset vector: in the LTO build main is inlined into Reset_Handler
    image["stack_static"] = worst_stack("Reset_Handler", frames, edges)
    image["ram"] = image["data"] + image["bss"] + image["stack_static"]
    # the same application built without on-board learning (NAVHD_WITH_ADAPT=0)
    image["without_learning"] = memory(BUILD / "navhd_fw_lite.elf")
    nav = models["navhd"]
    ratios = {
        name: {
            "instructions": m["instructions_mean"] / nav["instructions_mean"],
            "cycles": m["cycles_estimate"] / nav["cycles_estimate"],
            "flash": m["flash"] / nav["flash"],
            "energy": m["energy_uj"] / nav["energy_uj"],
        }
        for name, m in models.items()
    }
    checks = {
        "image_flash_ok": image["flash"] <= TARGETS["image_flash_bytes"],
        "navhd_instructions_ok": nav["instructions_max"] <= TARGETS["navhd_instructions"],
        "dnn_ratio_ok": ratios["dnn"]["instructions"] >= TARGETS["dnn_ratio"],
        "reacthd_ratio_ok": ratios["reacthd"]["instructions"] >= TARGETS["reacthd_ratio"],
    }
    print()
    print("Table IV, measured here (bench images for the nRF52833 map; cycles and energy are "
          "estimates from a timing model, not board measurements)")
    hdr = (f"{'model':8} {'flash B':>8} {'RAM B':>7} {'stack B':>7} {'instr':>8} {'cycles':>8} "
           f"{'us@64M':>7} {'uJ@39mW':>8} | paper: {'kB':>6} {'kcyc':>5} {'mJ':>5}")
    print(hdr)
    for name, m in models.items():
        p = PAPER_TABLE_IV[name]
        print(f"{name:8} {m['flash']:8d} {m['ram']:7d} {m['stack_static']:7d} "
              f"{m['instructions_mean']:8.0f} {m['cycles_estimate']:8.0f} {m['time_us']:7.1f} "
              f"{m['energy_uj']:8.3f} | {p[0]:>13} {p[1]:5} {p[2]:5}")
    print()
    print("ratios to NavHD (ours | paper):")
    for name in ("dnn", "reacthd"):
        r = ratios[name]
        p, q = PAPER_TABLE_IV[name], PAPER_TABLE_IV["navhd"]
        print(f"  {name:8} instructions {r['instructions']:5.1f}x  cycles {r['cycles']:5.1f}x  "
              f"flash {r['flash']:5.1f}x  energy {r['energy']:5.1f}x | paper: cycles "
              f"{p[1] / q[1]:.1f}x  memory {p[0] / q[0]:.1f}x  energy {p[2] / q[2]:.1f}x")
    print()
    print(f"nrf52833 firmware image: flash {image['flash']} B (target <= "
          f"{TARGETS['image_flash_bytes']}), RAM {image['ram']} B (data {image['data']} + bss "
          f"{image['bss']} + stack {image['stack_static']}); without on-board learning "
          f"(navhd_fw_lite) flash {image['without_learning']['flash']} B")
    print(f"on-board learning: one update of C {learning['update_instructions_mean']:.0f} "
          f"instructions (min {learning['update_instructions_min']}, max "
          f"{learning['update_instructions_max']}; <= "
          f"{learning['update_time_us_at_64mhz_upper']:.0f} us at 2 cycles each), inference "
          f"keeping h {learning['infer_keep_instructions_mean']:.0f}, learner RAM "
          f"{learning['learner_ram_bytes']} B (navhd_adapt_t, static); "
          f"{learning['updates_checked_against_reference']} updates equal the reference")
    print("checks:", ", ".join(f"{k}={v}" for k, v in checks.items()))
    # early-exit entries of earlier runs are kept (one per model and checkpoint choice) unless
    # measured again
    early = json.loads(RESULTS.read_text()).get("early_exit", {}) if RESULTS.exists() else {}
    paths = args.early_exit
    if paths is None:
        paths = [SHIPPED_EARLY_EXIT.relative_to(REPO)] if SHIPPED_EARLY_EXIT.is_file() else []
    if paths:
        from multiprocessing import Pool

        print(f"bench_firmware: early exit on {', '.join(map(str, paths))} ...", flush=True)
        from functools import partial

        with Pool(min(2, len(paths))) as pool:  # the machine's two cores
            runs = pool.map(partial(measure_early_exit, checkpoints=forced), map(Path, paths))
            for path, result in zip(paths, runs, strict=True):
                result["date"] = time.strftime("%Y-%m-%d %H:%M")
                early[str(path) + (f"@{args.checkpoints}" if forced else "")] = result
                for rule in ("stat", "exact"):
                    r = result[rule]
                    print(f"  {path} {rule}: {r['instructions_mean']:.0f} instructions, "
                          f"{r['cycles_estimate']:.0f} cycles, {r['energy_uj']:.3f} uJ = "
                          f"{r['instructions_mean'] / nav['instructions_mean']:.0%} / "
                          f"{r['cycles_estimate'] / nav['cycles_estimate']:.0%} / "
                          f"{r['energy_uj'] / nav['energy_uj']:.0%} of the full path's "
                          f"{nav['instructions_mean']:.0f} / {nav['cycles_estimate']:.0f} / "
                          f"{nav['energy_uj']:.3f} uJ", flush=True)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        "models": models, "ratios_to_navhd": ratios, "image_nrf52833": image,
        "on_board_learning": learning, "early_exit": early,
        "targets": TARGETS, "checks": checks, "paper_table_iv": PAPER_TABLE_IV,
        "cpu_hz": CPU_HZ, "board_power_w": BOARD_POWER_W, "inputs_seed": SEED,
    }, indent=2) + "\n")
    print(f"wrote {RESULTS.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
