"""What the bridge costs on the serial link to the real firmware image under QEMU (mps2-an386).

Every figure is measured against a fresh QEMU boot of build/firmware-mps2/navhd_fw.elf, its UART0
on a TCP socket (nodelay), from this process:

1. RangeArray -> Action round trip, N frames one at a time:
   raw     navhd.wire.link.FrameLink on a plain socket (the firmware tests' client): the floor;
   link    navhd.bridge.BridgeLink (pyserial socket://, reader thread, callbacks);
   ros     bridge_node in its own process, mode host_driven: this process publishes RangeArray
           on DDS and times the Action that answers (the sim_node -> firmware -> sim_node hop).
   p50/p99 each, and the ratios link/raw and ros/raw.
2. Model upload of a `navhd export` blob (BridgeLink.upload_model): seconds paced at 115200 baud
   against the blob's time on a 115200 wire (ratio), and unpaced (QEMU's own speed).
Writes bench/results/bridge.json.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# The tests' harness, not product code: the same QEMU launcher (qemu_board), DDS node runner and
# listener (rosgraph) and waits (waiting) the QEMU tests use, so bench and tests boot alike.
sys.path.insert(0, str(ROOT / "tests" / "helpers"))
from qemu_board import Qemu, build_image  # noqa: E402

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))

N = 300
SEED = 0


def log(msg: str) -> None:
    print(f"[bench_bridge {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def frames(n: int) -> list[list[float]]:
    rng = np.random.default_rng(SEED)
    return rng.uniform(0.2, 4.0, size=(n, 8)).astype(np.float32).tolist()


def stats_ms(lat_s: list[float]) -> dict:
    a = np.asarray(lat_s) * 1e3
    return {
        "n": int(a.size),
        "p50_ms": float(np.percentile(a, 50)),
        "p99_ms": float(np.percentile(a, 99)),
        "max_ms": float(a.max()),
    }


def bench_raw(image: Path) -> dict:
    from navhd.wire import Action, RangeArray, Stamp

    with Qemu(image) as q:
        link = q.link()
        lat = []
        for i, r in enumerate(frames(N)):
            t0 = time.perf_counter()
            link.send(RangeArray(Stamp(1, i), 1, r))
            link.expect(Action.TYPE_ID, timeout=2.0)
            lat.append(time.perf_counter() - t0)
        link.close()
    return stats_ms(lat)


def bench_link(image: Path) -> dict:
    import threading

    from navhd.bridge import BridgeLink, LinkConfig, LinkEvents
    from navhd.wire import RangeArray, Stamp

    got = threading.Event()
    with Qemu(image) as q:
        link = BridgeLink(
            LinkConfig(q.url, expected_sensors=8),
            LinkEvents(on_action=lambda a: got.set()),
        )
        link.start()
        if not link.wait_up(15):
            raise RuntimeError(f"the link did not come up: {link.last_down}")
        lat = []
        for i, r in enumerate(frames(N)):
            got.clear()
            t0 = time.perf_counter()
            link.send(RangeArray(Stamp(1, i), 1, r))
            if not got.wait(2.0):
                raise RuntimeError(f"no Action for frame {i}")
            lat.append(time.perf_counter() - t0)
        link.close()
    return stats_ms(lat)


def bench_ros(image: Path) -> dict:
    import threading

    from rosgraph import NodeProcess, listener
    from waiting import resend_until

    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action, RangeArray

    with Qemu(image) as q:
        node = NodeProcess(
            "navhd",
            "bridge_node",
            {
                "port": q.url,
                "mode": "host_driven",
                "num_sensors": 8,
                "zenoh_mode": "off",
            },
        )
        try:
            with listener() as lst:
                answers: dict[tuple[int, int], float] = {}
                cond = threading.Condition()

                def on_action(a: Action) -> None:
                    with cond:
                        answers[(a.header.stamp.sec, a.header.stamp.nanosec)] = time.perf_counter()
                        cond.notify_all()

                lst.node.create_subscription(Action, ri.ACTION, on_action, ri.COMMAND_QOS)
                pub = lst.publisher(RangeArray, ri.RANGE_ARRAY, ri.SENSOR_QOS)
                # until discovery is done and the link is up
                resend_until(lambda: pub.publish(RangeArray(layout_version=1, ranges=[1.0] * 8)),
                             lambda: answers, 30, "bridge_node's first answer", [node])
                lat, lost = [], 0
                for i, r in enumerate(frames(N)):
                    msg = RangeArray(layout_version=1, ranges=r)
                    msg.header.stamp.sec, msg.header.stamp.nanosec = 2, i
                    t0 = time.perf_counter()
                    pub.publish(msg)
                    with cond:
                        ok = cond.wait_for(lambda: (2, i) in answers, 1.0)  # noqa: B023
                    if ok:
                        lat.append(answers[(2, i)] - t0)
                    else:
                        lost += 1
        finally:
            node.stop()
    out = stats_ms(lat)
    out["lost"] = lost
    return out


def bench_upload(image: Path) -> dict:
    import torch
    from navhd_sim.rollouts import simulated_ranges

    from navhd.bridge import BridgeLink, LinkConfig
    from navhd.bridge.chunking import chunk_blob
    from navhd.bridge.link import BITS_PER_BYTE
    from navhd.checkpoint import save_checkpoint
    from navhd.export.exporter import export_checkpoint
    from navhd.layout import default_layout
    from navhd.models import build
    from navhd.wire import ModelChunk, encode_frame

    torch.manual_seed(SEED)
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        model = build("navhd", d=8)
        ckpt = Path(tmp) / "m.pt"
        save_checkpoint(
            ckpt, model_name="navhd", hyper=model.hyper, layout=default_layout(), model=model
        )
        blob = Path(
            export_checkpoint(ckpt, Path(tmp), version=2, frames=simulated_ranges,
                              observations=200).blob
        ).read_bytes()
    wire_bytes = sum(len(encode_frame(ModelChunk.TYPE_ID, 0, c)) for c in chunk_blob(2, blob))
    out = {
        "blob_bytes": len(blob),
        "wire_bytes": wire_bytes,
        "wire_s_at_115200": wire_bytes * BITS_PER_BYTE / 115200,
    }
    for name, gap in (("paced_115200", None), ("unpaced", 0.0)):
        with Qemu(image) as q:
            link = BridgeLink(
                LinkConfig(q.url, expected_sensors=8, chunk_gap=gap)
            )
            link.start()
            link.wait_up(15)
            result = link.upload_model(2, blob, attempts=1)
            link.close()
        if not result.ok:
            raise RuntimeError(f"upload {name} failed: {result.detail}")
        out[f"{name}_s"] = result.seconds
    out["paced_over_wire_time"] = out["paced_115200_s"] / out["wire_s_at_115200"]
    return out


def main() -> int:
    image = build_image("mps2-an386", "navhd_fw")
    results: dict = {
        "frames": N,
        "seed": SEED,
        "image": str(image.relative_to(ROOT)),
        "host": {"cpus": os.cpu_count()},
    }
    for name, fn in (("raw", bench_raw), ("link", bench_link), ("ros", bench_ros)):
        log(f"round trip through {name}: {N} frames")
        results[name] = fn(image)
        log(f"  {results[name]}")
    results["link_over_raw_p50"] = results["link"]["p50_ms"] / results["raw"]["p50_ms"]
    results["ros_over_raw_p50"] = results["ros"]["p50_ms"] / results["raw"]["p50_ms"]
    results["ros_over_raw_p99"] = results["ros"]["p99_ms"] / results["raw"]["p99_ms"]
    log("model upload")
    results["upload"] = bench_upload(image)
    log(f"  {results['upload']}")
    out = ROOT / "bench" / "results" / "bridge.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    log(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
