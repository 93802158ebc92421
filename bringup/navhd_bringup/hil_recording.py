"""What a recorded hardware-in-the-loop run says about the firmware (ROS-free).

`navhd demo-hil` records sim_node's frames (`range_array`, `sensor_layout`) and the Actions
bridge_node publishes for the firmware (`action`, source FIRMWARE). The firmware copies each
frame's stamp into the Action that answers it, so the stamp pairs every answer with its frame.
On those pairs this measures:

- agreement: the float policy (the checkpoint the firmware's blob was exported from) on the same
  frames, normalized as policy_node normalizes them (`navhd.layout.normalize`);
- reference mismatches: the Python integer reference of the firmware's blob
  (`navhd.export.fixed_point.decide`) must give the same action, reason and scores, bit for bit;
- the loop latency: from the frame's stamp (sim_node's clock when it published the frame) to the
  recorder's receive time of the Action answering it, i.e. sim_node -> DDS -> bridge_node ->
  serial -> firmware -> serial -> bridge_node -> DDS -> a subscriber. The recorder hears the same
  publication sim_node hears, in its own process on the same host and clock, so its receive time
  stands for sim_node's. An answer slower than one sim tick (dt / time_scale) misses the next
  step: the sim then steps once more with the command before (`late_share`). Answers to frames
  stamped before the recorder held every topic (its latest first message) are not timed: right
  after subscribing to ~20 topics its callbacks lag by up to a second, which would be the
  recorder's delay, not the loop's.
- the fail-safe, from the firmware's last Telemetry (`read_failsafe`): why it last stopped the
  motors by itself (stop_reason) and how often, since its boot;
- on time, as the sim saw it: each Transition names the action the step was taken with; where
  the answers to the frame before the step and to the one before that differ, the step shows
  which one had arrived (`on_time_share`: the sim's own record, no clock involved).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader

from navhd.actions import stop_reason_text
from navhd.ros_types import typestore

SOURCE_FIRMWARE = 1  # navhd_msgs/Action.SOURCE_FIRMWARE
REASON_GREEDY = 0  # navhd_msgs/Action.REASON_GREEDY
REASON_STALE = 2  # navhd_msgs/Action.REASON_STALE: the bridge's fail-safe STOP, link down


@dataclass
class Answers:
    """The firmware's answers to sim frames, one row each, in the order they were received."""

    stamps_ns: np.ndarray  # [N] int64: the frame's stamp (= the Action's)
    ranges: np.ndarray  # [N, d] float32, metres (REP 117)
    actions: np.ndarray  # [N] int64
    reasons: np.ndarray  # [N] int64
    scores: np.ndarray  # [N, 4] float32
    model_versions: np.ndarray  # [N] int64
    received_ns: np.ndarray  # [N] int64: the recorder's receive time of the Action
    max_range: np.ndarray  # [d] the sim's layout (sensor_layout), for normalizing
    settled_ns: int  # when the recorder held every topic it records (its latest first message)
    frame_stamps_ns: np.ndarray  # [F] every recorded frame's stamp, sorted
    steps: np.ndarray  # [T, 2] int64: each Transition's stamp and the action the sim applied

    def __len__(self) -> int:
        return len(self.stamps_ns)


@dataclass
class Counts:
    frames: int  # range_array frames recorded (best effort: the recorder may miss a few)
    firmware_actions: int  # Actions with source FIRMWARE, fail-safe STOPs of the bridge aside
    answered: int  # of those, answers to a recorded frame
    stale_stops: int  # the bridge's fail-safe STOPs (the link was down)
    other_actions: int  # Actions from any other source (nothing else should drive)


@dataclass
class FailSafe:
    """The firmware's fail-safe as its last recorded Telemetry reports it (counts since boot)."""

    reports: int  # firmware Telemetry messages recorded
    watchdog_trips: int
    host_action_timeouts: int
    malformed_actions: int
    stop_reason: int  # Telemetry.stop_reason: an Action.REASON_*, 0 = none
    stop_reason_text: str  # the same in words (navhd.actions.stop_reason_text)


def _ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def read_answers(bag: str | Path, namespace: str = "/microbot") -> tuple[Answers, Counts]:
    """The recorded frames and the firmware's answers to them, paired by stamp."""
    topics: dict[str, list] = {f"{namespace}/{t}": [] for t in
                               ("range_array", "action", "sensor_layout", "transition")}
    first: dict[str, int] = {}
    with AnyReader([Path(bag)], default_typestore=typestore("jazzy")) as reader:
        for conn, received, raw in reader.messages():
            first.setdefault(conn.topic, received)
            if conn.topic in topics:
                topics[conn.topic].append((received, reader.deserialize(raw, conn.msgtype)))
    frames_in, actions_in, layouts, transitions = topics.values()
    if not layouts:
        raise ValueError(f"{bag}: no {namespace}/sensor_layout: cannot normalize the frames")
    max_range = np.array([s.max_range for s in layouts[-1][1].sensors], dtype=np.float32)
    frames = {_ns(f.header): np.asarray(f.ranges, dtype=np.float32) for _, f in frames_in}
    firmware = [(t, a) for t, a in actions_in
                if a.source == SOURCE_FIRMWARE and a.reason != REASON_STALE]
    paired = [(t, a) for t, a in firmware if _ns(a.header) in frames]
    counts = Counts(
        frames=len(frames), firmware_actions=len(firmware), answered=len(paired),
        stale_stops=sum(a.source == SOURCE_FIRMWARE and a.reason == REASON_STALE
                        for _, a in actions_in),
        other_actions=sum(a.source != SOURCE_FIRMWARE for _, a in actions_in))
    d = len(max_range)
    answers = Answers(
        stamps_ns=np.array([_ns(a.header) for _, a in paired], dtype=np.int64),
        ranges=np.array([frames[_ns(a.header)] for _, a in paired],
                        dtype=np.float32).reshape(-1, d),
        actions=np.array([a.action for _, a in paired], dtype=np.int64),
        reasons=np.array([a.reason for _, a in paired], dtype=np.int64),
        scores=np.array([a.scores for _, a in paired], dtype=np.float32).reshape(-1, 4),
        model_versions=np.array([a.model_version for _, a in paired], dtype=np.int64),
        received_ns=np.array([t for t, _ in paired], dtype=np.int64),
        max_range=max_range,
        settled_ns=max(first.values()),
        frame_stamps_ns=np.array(sorted(frames), dtype=np.int64),
        steps=np.array([(_ns(t.header), t.action) for _, t in transitions],
                       dtype=np.int64).reshape(-1, 2),
    )
    return answers, counts


def float_actions(answers: Answers, checkpoint: Path) -> np.ndarray:
    """[N] the float policy's greedy action on each answered frame."""
    from navhd.layout import normalize
    from navhd.policy import Policy

    policy = Policy.from_checkpoint(checkpoint)
    if policy.history != 1:
        raise ValueError(f"{checkpoint}: a history-{policy.history} model; the firmware runs "
                         "single-frame NavHD models")
    obs = normalize(answers.ranges, answers.max_range)
    # the firmware reads a NaN (invalid) reading as 0, too close, when few enough to decide
    # at all (fixed_point.decide): the float side gets the same input
    return np.asarray(policy.act(np.nan_to_num(obs, nan=0.0))[0], dtype=np.int64)


def agreement(answers: Answers, float_choice: np.ndarray) -> float:
    """Share of the firmware's model decisions (reason GREEDY: fail-safe STOPs aside) that are
    the float policy's action on the same frame."""
    greedy = answers.reasons == REASON_GREEDY
    if not greedy.any():
        raise ValueError("the firmware made no model decision on the recorded frames")
    return float(np.mean(answers.actions[greedy] == float_choice[greedy]))


def reference_mismatches(answers: Answers, blob: bytes) -> int:
    """Answers whose (action, reason, scores) differ from the integer reference's on the frame."""
    from navhd.export.fixed_point import decide, from_blob

    model = from_blob(blob)
    wrong = 0
    for i in range(len(answers)):
        action, reason, scores = decide(model, answers.ranges[i].tolist())
        same_scores = np.array_equal(scores, answers.scores[i], equal_nan=True)
        wrong += not (action == answers.actions[i] and reason == answers.reasons[i]
                      and same_scores)
    return wrong


@dataclass
class Latency:
    """Frame stamp -> Action received, over the answered frames (ms)."""

    samples: int
    not_timed: int  # answers to frames stamped before the recorder held every topic
    p50_ms: float
    p99_ms: float
    max_ms: float
    tick_ms: float  # one sim step in wall time: dt / time_scale
    late_share: float  # answers that took longer than a tick (the sim stepped without them)

    def to_dict(self) -> dict[str, float]:
        return {k: (round(v, 3) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def loop_latency(answers: Answers, tick_s: float) -> Latency:
    if len(answers) == 0:
        raise ValueError("no firmware Action answering a recorded frame: nothing to time")
    ms = (answers.received_ns - answers.stamps_ns).astype(np.float64) / 1e6
    if (ms < 0).any():
        raise ValueError(f"{int((ms < 0).sum())} Actions received before their frame's stamp: "
                         "the sim and the recorder do not share a clock")
    timed = answers.stamps_ns >= answers.settled_ns
    if not timed.any():
        raise ValueError("no answer to a frame stamped after the recorder held every topic")
    ms = ms[timed]
    return Latency(samples=len(ms), not_timed=int((~timed).sum()),
                   p50_ms=float(np.percentile(ms, 50)), p99_ms=float(np.percentile(ms, 99)),
                   max_ms=float(ms.max()),
                   tick_ms=tick_s * 1e3, late_share=float(np.mean(ms > tick_s * 1e3)))


def on_time_share(answers: Answers) -> tuple[float, int]:
    """(share of telling steps taken with the answer to the frame just before them, how many
    steps told). A step tells when the answers to its frame and to the frame before differ."""
    said = dict(zip(answers.stamps_ns.tolist(), answers.actions.tolist(), strict=True))
    frames = answers.frame_stamps_ns
    on_time = told = 0
    for stamp, applied in answers.steps.tolist():
        i = int(np.searchsorted(frames, stamp)) - 1  # the frame published a tick before
        if i < 1:
            continue
        mine, before = said.get(int(frames[i])), said.get(int(frames[i - 1]))
        if mine is None or before is None or mine == before:
            continue
        told += 1
        on_time += applied == mine
    return (on_time / told if told else float("nan")), told


def read_failsafe(bag: str | Path, namespace: str = "/microbot") -> FailSafe | None:
    """The firmware's last recorded Telemetry (bridge_node's `telemetry`), None without one."""
    topic = f"{namespace}/telemetry"
    last, reports = None, 0
    with AnyReader([Path(bag)], default_typestore=typestore("jazzy")) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        if not connections:  # messages() with no connections would read every topic
            return None
        for conn, _, raw in reader.messages(connections=connections):
            last, reports = reader.deserialize(raw, conn.msgtype), reports + 1
    if last is None:
        return None
    return FailSafe(reports, int(last.watchdog_trips), int(last.host_action_timeouts),
                    int(last.malformed_actions), int(last.stop_reason),
                    stop_reason_text(last.stop_reason))
