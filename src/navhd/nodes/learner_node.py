"""learner_node: Double DQN on the sim's (or robot's) Transitions, publishing ModelUpdates.

Subscribes:
  transition (navhd_msgs/Transition, reliable, deep)   live experience (actor-learner style)
Publishes:
  model_update (navhd_msgs/ModelUpdate, latched)       FORMAT_CHECKPOINT, every `publish_every`
                                                        updates; the policy node hot-swaps it
Before listening it replays the Transitions of the rosbag2 files in `bags` (MCAP or SQLite3);
with `algo: imitation` it instead fits the (range, action) pairs of those bags, publishes the one
model and keeps it latched. Checkpoints go to `out/model.pt` atomically; a restarted learner
resumes from there (same weights, replay, optimizer and version counter).
"""

from __future__ import annotations

import zlib
from pathlib import Path

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from navhd.layout import default_layout, ring_layout
from navhd.learn.dqn import DQNConfig
from navhd.learn.online import OnlineConfig, OnlineLearner, transitions_from_messages
from navhd.ros import interface as ri
from navhd_msgs.msg import ModelUpdate, Transition


class LearnerNode(Node):
    def __init__(self) -> None:
        super().__init__("learner_node")
        p = self._declare_parameters()
        self.update_pub = self.create_publisher(ModelUpdate, ri.MODEL_UPDATE, ri.LATCHED_QOS)
        self.max_updates_per_tick = p["max_updates_per_tick"]
        if p["algo"] == "imitation":
            self._imitate(p)
            return
        if p["algo"] != "dqn":
            raise ValueError(f"parameter algo must be 'dqn' or 'imitation', got {p['algo']!r}")
        layout = default_layout() if p["sensors"] == 8 else ring_layout(p["sensors"])
        self.learner = OnlineLearner(
            p["out"],
            initial=p["model"] or None,
            model_name=p["model_name"],
            hyper={"d": len(layout)},
            layout=layout,
            dqn=DQNConfig(learning_starts=p["learning_starts"]),
            online=OnlineConfig(
                p["publish_every"], p["learning_starts"], p["updates_per_transition"]
            ),
            seed=p["seed"],
        )
        what = (
            f"resumed {self.learner.path} at v{self.learner.version}"
            if self.learner.resumed
            else f"started {self.learner.model_name} v{self.learner.version}"
        )
        self.get_logger().info(f"{what}, {len(self.learner.trainer.replay)} transitions in replay")
        if p["bags"]:
            from navhd.bags import read_transitions

            batch = read_transitions(p["bags"])
            self.get_logger().info(
                f"replaying {self.learner.add(batch)} transitions from {p['bags']}"
            )
        self.pending: list[Transition] = []
        self.create_subscription(Transition, ri.TRANSITION, self.pending.append, ri.TRANSITION_QOS)
        self.create_timer(p["tick"], self.on_tick)

    def _declare_parameters(self) -> dict:
        specs = {
            "algo": (
                "dqn",
                "'dqn' (live topic and/or bags) or 'imitation' (bags of range+action)",
            ),
            "model": ("", "checkpoint to start from; '' = a fresh model"),
            "model_name": ("navhd", "registry model for a fresh start"),
            "sensors": (8, "sensors of a fresh model (8 = the default layout)"),
            "out": ("runs/online", "folder of the checkpoint; resumes from out/model.pt"),
            "publish_every": (200, "gradient updates between ModelUpdates"),
            "learning_starts": (256, "transitions in the replay before the first update"),
            "updates_per_transition": (1.0, "replay ratio"),
            "max_updates_per_tick": (50, "bounds the time one timer callback blocks"),
            "tick": (0.05, "s between learning steps"),
            "bags": (["none"], "rosbag2 files to learn from first"),
            "seed": (0, "seeds replay sampling and a fresh model"),
        }
        values = {}
        for name, (default, doc) in specs.items():
            self.declare_parameter(name, default, ParameterDescriptor(description=doc))
            values[name] = self.get_parameter(name).value
        # ROS cannot declare an empty string array by default value; "none" stands for no bags.
        values["bags"] = [b for b in values["bags"] if b and b != "none"]
        return values

    def _imitate(self, p: dict) -> None:
        """Fit the bags' (range, action) pairs exactly as `navhd train --algo imitation` does."""
        from navhd_bringup.cli import main as navhd_main

        if not p["bags"]:
            raise ValueError("algo imitation needs bags of range + action topics")
        argv = [
            "train",
            "--algo",
            "imitation",
            "--model",
            p["model_name"],
            "--data",
            *p["bags"],
            "--out",
            p["out"],
            "--seed",
            str(p["seed"]),
            "--no-progress",
        ]
        if navhd_main(argv) != 0:
            raise RuntimeError(f"navhd {' '.join(argv)} failed")
        self.publish_model(1, (Path(p["out"]) / "model.pt").read_bytes())

    def on_tick(self) -> None:
        if self.pending:
            msgs, self.pending[:] = list(self.pending), []
            batch, wrong_width = transitions_from_messages(msgs, self.learner.num_sensors)
            if wrong_width:
                self.get_logger().warning(
                    f"dropped {wrong_width} transition(s) whose state is not "
                    f"{self.learner.num_sensors} wide",
                    throttle_duration_sec=10.0,
                )
            self.learner.add(batch)
        if self.learner.step(self.max_updates_per_tick):
            version, data = self.learner.new_version()
            self.publish_model(version, data)

    def publish_model(self, version: int, data: bytes) -> None:
        msg = ModelUpdate(
            model_version=version,
            format=ModelUpdate.FORMAT_CHECKPOINT,
            data=data,
            crc32=zlib.crc32(data),
        )
        msg.header.stamp = self.get_clock().now().to_msg()
        self.update_pub.publish(msg)
        self.get_logger().info(f"published model v{version} ({len(data)} bytes)")


def main(args=None) -> None:
    ri.spin_node(LearnerNode, args)


if __name__ == "__main__":
    main()
