"""Range-to-Action latency across processes, and the policy node's highest sustained frame rate.

Three processes on Fast DDS (shared memory) on this host: this one publishes RangeArray frames
stamped at send time; the node under test answers each with an Action carrying the frame's stamp;
a receiver process timestamps each answer. Publisher and receiver are separate processes so that
neither waits for the other's GIL (a thread waiting for the GIL can wait the 5 ms switch interval,
which would be measured as DDS latency); all three read the same system clock.

The node under test is policy_node (as `ros2 run navhd policy_node` starts it, with a NavHD
checkpoint) and, measured in the same run as the peer, a trivial rclpy relay that answers each
frame with an empty Action: the floor that rclpy + Fast DDS set for any Python node here. Before
them, how late a 20 ms sleep wakes up: the floor the machine's scheduler sets. Both nodes go
through the same schedule:
1. 50 Hz for 20 s (the issue's load; the robot itself runs at 5 Hz): p50, p99, max latency;
2. a ladder of rising rates for 3 s each: the highest rate at which at least 99% of the frames
   were answered is the sustained rate.
Writes bench/results/ros.json.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "helpers"))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))

NAMESPACE = "/navhd_bench"
TARGET_P99_MS = 2.0
TARGET_RATE_HZ = 1000
SCHEDULE = [("warm-up", 50, 2.0), ("50 Hz", 50, 20.0)] + [
    (f"{r} Hz", r, 3.0) for r in (250, 500, 1000, 1500, 2000, 3000)
]


def wakeup_latency(period_s: float = 0.02, samples: int = 500) -> dict:
    """How late this machine wakes a sleeping process (the 50 Hz case): the floor under any
    latency measured here, whatever the middleware."""
    late = []
    for _ in range(samples):
        t = time.perf_counter()
        time.sleep(period_s)
        late.append((time.perf_counter() - t - period_s) * 1e3)
    return {name: round(float(np.percentile(late, q)), 3)
            for name, q in (("p50_ms", 50), ("p99_ms", 99), ("max_ms", 100))}


def make_checkpoint(folder: Path) -> Path:
    import torch

    from navhd.checkpoint import save_checkpoint
    from navhd.layout import default_layout
    from navhd.models import build

    torch.manual_seed(0)
    model = build("navhd", d=8)
    path = folder / "bench.pt"
    save_checkpoint(
        path, model_name="navhd", hyper=model.hyper, layout=default_layout(), model=model
    )
    return path


def relay() -> None:
    """The peer: answers each RangeArray with an Action stamped like it, doing nothing else."""
    import rclpy
    from rclpy.node import Node

    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action, RangeArray

    rclpy.init()
    node = Node("navhd_bench_relay", namespace=NAMESPACE, start_parameter_services=False)
    pub = node.create_publisher(Action, ri.ACTION, ri.COMMAND_QOS)

    def answer(frame) -> None:
        action = Action()
        action.header.stamp = frame.header.stamp
        pub.publish(action)

    node.create_subscription(RangeArray, ri.RANGE_ARRAY, answer, ri.SENSOR_QOS)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()


def receiver(out_path: str) -> None:
    """Timestamps every answering Action; writes (sent, latency) ns rows when told to stop."""
    import rclpy
    from rclpy.node import Node

    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action

    rclpy.init()
    node = Node("navhd_bench_receiver", namespace=NAMESPACE)
    rows: list[tuple[int, int]] = []

    def on_action(msg) -> None:
        now = time.time_ns()
        sent = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if msg.reason != Action.REASON_STALE and sent:
            rows.append((sent, now - sent))
            if len(rows) == 1:
                Path(out_path + ".ready").touch()

    node.create_subscription(Action, ri.ACTION, on_action, ri.COMMAND_QOS)
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    while not Path(out_path + ".stop").exists():
        executor.spin_once(timeout_sec=0.05)
    np.save(out_path, np.array(rows, dtype=np.int64).reshape(-1, 2))
    node.destroy_node()
    rclpy.shutdown()


class Probe:
    """Publishes frames stamped at send time; a receiver process times the answers."""

    def __init__(self, workdir: Path, name: str) -> None:
        self.out = str(workdir / f"{name}.npy")
        self.receiver = subprocess.Popen([sys.executable, __file__, "--receiver", self.out])

    def attach(self, node) -> None:
        from navhd.ros import interface as ri
        from navhd_msgs.msg import RangeArray

        self.pub = node.create_publisher(RangeArray, ri.RANGE_ARRAY, ri.SENSOR_QOS)
        self.frame = RangeArray(layout_version=1, ranges=[1.0, 2.0, 3.0, 4.0, 1.5, 2.5, 3.5, 0.8])

    def send(self) -> int:
        now = time.time_ns()
        self.frame.header.stamp.sec, self.frame.header.stamp.nanosec = divmod(now, 1_000_000_000)
        self.pub.publish(self.frame)
        return now

    def wait_ready(self, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not Path(self.out + ".ready").exists():
            if time.monotonic() > deadline:
                return False
            self.send()
            time.sleep(0.05)
        return True

    def offer(self, rate_hz: float, seconds: float) -> tuple[list[int], float]:
        """Send frames at `rate_hz` for `seconds`: their send stamps and the achieved rate."""
        period = 1e9 / rate_hz
        start = time.perf_counter_ns()
        sent = []
        for i in range(int(rate_hz * seconds)):
            while (wait := start + i * period - time.perf_counter_ns()) > 0:
                time.sleep(wait / 1e9 if wait > 200_000 else 0)
            sent.append(self.send())
        achieved = len(sent) / ((time.perf_counter_ns() - start) / 1e9)
        time.sleep(0.3)  # let the last answers arrive
        return sent, achieved

    def finish(self) -> dict[int, int]:
        Path(self.out + ".stop").touch()
        self.receiver.wait(timeout=60)
        return dict(map(tuple, np.load(self.out)))

    def kill(self) -> None:
        if self.receiver.poll() is None:
            self.receiver.kill()


def summarize(sent: list[int], latencies: dict[int, int], rate: float, achieved: float) -> dict:
    lat = np.array([latencies[s] for s in sent if s in latencies], dtype=np.float64) / 1e6
    row = {"offered_hz": rate, "achieved_send_hz": round(achieved, 1), "sent": len(sent),
           "answered": len(lat), "answered_frac": round(len(lat) / len(sent), 4)}
    for name, q in (("p50_ms", 50), ("p99_ms", 99), ("max_ms", 100)):
        row[name] = round(float(np.percentile(lat, q)), 3) if len(lat) else None
    return row


def measure(node, workdir: Path, name: str, command: list[str]) -> dict:
    """Run the schedule against one node under test (started from `command`)."""
    from rosgraph import NodeProcess

    probe = Probe(workdir, name)
    probe.attach(node)
    under_test = subprocess.Popen(command) if name == "relay" else NodeProcess(*command)
    try:
        if not probe.wait_ready(60):
            raise SystemExit(f"{name} never answered")
        offered = [(label, rate, *probe.offer(rate, secs)) for label, rate, secs in SCHEDULE]
        latencies = probe.finish()
    finally:
        probe.kill()
        if name == "relay":
            under_test.kill()
            under_test.wait()
        else:
            under_test.stop()
    rows = {label: summarize(sent, latencies, rate, achieved)
            for label, rate, sent, achieved in offered}
    ladder = [row for label, row in rows.items() if label not in ("warm-up", "50 Hz")]
    sustained = [r["achieved_send_hz"] for r in ladder if r["answered_frac"] >= 0.99]
    for label, row in rows.items():
        print(f"{name:>11} {label:>8}: sent {row['achieved_send_hz']}/s, answered "
              f"{row['answered_frac']:.2%}, p50 {row['p50_ms']} ms, p99 {row['p99_ms']} ms")
    return {"latency_50hz": rows["50 Hz"], "rate_ladder": ladder,
            "sustained_hz": max(sustained, default=0.0)}


def main() -> int:
    import rclpy
    from rclpy.node import Node

    wakeup = wakeup_latency()
    print(f"sleep(20 ms) wakes late by p50 {wakeup['p50_ms']} ms, p99 {wakeup['p99_ms']} ms")
    rclpy.init()
    node = Node("navhd_bench_probe", namespace=NAMESPACE)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = make_checkpoint(Path(tmp))
        policy_cmd = ["navhd", "policy_node", {"model": str(ckpt), "timeout": 5.0}, NAMESPACE]
        for name, command in (("policy_node", policy_cmd),
                              ("relay", [sys.executable, __file__, "--relay"])):
            results[name] = measure(node, Path(tmp), name, command)
    node.destroy_node()
    rclpy.shutdown()
    ours, peer = results["policy_node"], results["relay"]
    ours_50, peer_50 = ours["latency_50hz"], peer["latency_50hz"]
    result = {
        **results,
        "wakeup_latency_20ms_sleep": wakeup,
        "targets": {"p99_ms_at_50hz": TARGET_P99_MS, "sustained_hz": TARGET_RATE_HZ},
        "p99_over_target": round(ours["latency_50hz"]["p99_ms"] / TARGET_P99_MS, 3),
        "sustained_over_target": round(ours["sustained_hz"] / TARGET_RATE_HZ, 3),
        **{f"{q}_over_relay": round(ours_50[f"{q}_ms"] / peer_50[f"{q}_ms"], 3)
           for q in ("p50", "p99")},
    }
    out = ROOT / "bench" / "results" / "ros.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"policy_node: p50 {ours['latency_50hz']['p50_ms']} ms, p99 "
          f"{ours['latency_50hz']['p99_ms']} ms at 50 Hz, sustained {ours['sustained_hz']} Hz; "
          f"relay: p50 {peer['latency_50hz']['p50_ms']} ms, p99 {peer['latency_50hz']['p99_ms']} "
          f"ms, sustained {peer['sustained_hz']} Hz; wrote {out}")
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["--receiver"]:
        receiver(sys.argv[2])
    elif sys.argv[1:2] == ["--relay"]:
        relay()
    else:
        sys.exit(main())
