"""What happened in a recorded run: episodes, collisions, distance, trajectories (ROS-free).

Reads a rosbag2 recording of sim_node's `transition` and `odom` topics (MCAP or SQLite3). An
episode ends at a Transition with `terminated` (a collision or leaving the arena) or `truncated`
(time limit); odometry between two episode ends is one trajectory, and its length is the distance
travelled in that episode.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader

from navhd.actions import ACTION_NAMES
from navhd.ros_types import typestore


@dataclass
class RunSummary:
    episodes: int = 0  # episodes that ended during the recording
    collisions: int = 0  # of which terminated (collision or out of bounds)
    steps: int = 0
    reward: float = 0.0
    distance_m: float = 0.0  # total distance travelled
    sim_seconds: float = 0.0
    episode_distances_m: list[float] = field(default_factory=list)
    actions: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def read_run(
    bag: str | Path,
    namespace: str = "/microbot",
    dt: float = 0.2,
) -> tuple[RunSummary, list[np.ndarray]]:
    """Summarize a recorded run; also returns each episode's [T, 3] (x, y, theta) trajectory."""
    transitions, odom = [], []
    with AnyReader([Path(bag)], default_typestore=typestore("jazzy")) as reader:
        wanted = {f"{namespace}/transition": transitions, f"{namespace}/odom": odom}
        conns = [c for c in reader.connections if c.topic in wanted]
        if not conns:
            raise ValueError(f"{bag}: no {namespace}/transition or {namespace}/odom topic")
        for conn, _t, raw in reader.messages(connections=conns):
            wanted[conn.topic].append(reader.deserialize(raw, conn.msgtype))
    names = ACTION_NAMES
    summary = RunSummary(actions={n: 0 for n in names})
    ends = []
    for t in transitions:
        summary.steps += 1
        summary.reward += float(t.reward)
        summary.actions[names[t.action]] += 1
        if t.terminated or t.truncated:
            summary.episodes += 1
            summary.collisions += int(t.terminated)
            ends.append(_stamp(t))
    summary.sim_seconds = summary.steps * dt
    trajectories = _split(odom, ends)
    summary.episode_distances_m = [round(_length(tr), 3) for tr in trajectories]
    summary.distance_m = round(float(sum(summary.episode_distances_m)), 3)
    summary.reward = round(summary.reward, 3)
    return summary, trajectories


def _split(odom: list, ends: list[float]) -> list[np.ndarray]:
    """Odometry poses cut at the episode ends (the pose after an end is the next episode's)."""
    odom = sorted(odom, key=_stamp)
    out, current, i = [], [], 0
    for msg in odom:
        while i < len(ends) and _stamp(msg) >= ends[i]:
            if current:
                out.append(np.array(current))
            current, i = [], i + 1
        q = msg.pose.pose.orientation
        current.append(
            (msg.pose.pose.position.x, msg.pose.pose.position.y, 2.0 * math.atan2(q.z, q.w))
        )
    if current:
        out.append(np.array(current))
    return out


def _length(trajectory: np.ndarray) -> float:
    if len(trajectory) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(trajectory[:, :2], axis=0), axis=1).sum())
