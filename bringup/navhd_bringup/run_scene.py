"""Each episode of a recorded demo as the simulator saw it: for the trajectory picture.

Reads what sim_node publishes (transition, odom, markers/world, markers/chasers) from a rosbag2
recording (MCAP or SQLite3) and cuts it at the episode ends, as `run_summary` does: each episode
gets the robot's path, every chaser's path, its pillars, and how it ended.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader

from navhd.ros_types import typestore
from navhd.scene import planar_yaw


@dataclass
class RecordedEpisode:
    poses: np.ndarray  # [T, 3]
    chasers: np.ndarray | None  # [T', C, 2]
    obstacles: np.ndarray  # [K, 3]
    ended: str  # "collision" (terminated), "time limit" (truncated) or "running"


def _ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def read_episodes(bag: str | Path, namespace: str = "/microbot") -> list[RecordedEpisode]:
    topics = {f"{namespace}/{t}": [] for t in
              ("transition", "odom", "markers/world", "markers/chasers")}
    with AnyReader([Path(bag)], default_typestore=typestore("jazzy")) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, _t, raw in reader.messages(connections=conns):
            topics[conn.topic].append(reader.deserialize(raw, conn.msgtype))
    transitions, odom, world, chasers = topics.values()
    ends = [(_ns(t.header), "collision" if t.terminated else "time limit")
            for t in transitions if t.terminated or t.truncated]
    end_stamps = [e[0] for e in ends]

    def episode_of(stamp_ns: int) -> int:  # a message at an end's stamp is the next episode's
        return bisect.bisect_right(end_stamps, stamp_ns)

    n = len(ends) + 1
    poses: list[list] = [[] for _ in range(n)]
    for m in sorted(odom, key=lambda m: _ns(m.header)):
        q, pos = m.pose.pose.orientation, m.pose.pose.position
        poses[episode_of(_ns(m.header))].append((pos.x, pos.y, planar_yaw(q.z, q.w)))
    paths: list[list] = [[] for _ in range(n)]
    for m in sorted(chasers, key=lambda m: _ns(m.markers[0].header) if m.markers else 0):
        if m.markers:
            paths[episode_of(_ns(m.markers[0].header))].append(
                [(c.pose.position.x, c.pose.position.y) for c in m.markers])
    pillars = [np.zeros((0, 3)) for _ in range(n)]
    for m in world:  # published right after each reset: the episode that begins
        stamp = max((_ns(k.header) for k in m.markers), default=0)
        pillars[min(episode_of(stamp), n - 1)] = np.array(
            [(k.pose.position.x, k.pose.position.y, k.scale.x / 2) for k in m.markers
             if k.ns == "obstacles"]).reshape(-1, 3)
    return [RecordedEpisode(np.array(poses[i]), np.array(paths[i]) if paths[i] else None,
                            pillars[i], ends[i][1] if i < len(ends) else "running")
            for i in range(n) if poses[i]]
