"""policy_node: sensor frames in, motion primitives out, failing safe.

Subscribes:
  range_array (navhd_msgs/RangeArray, sensor QoS)      when `input` is "range_array" (default)
  range/<frame_id> (sensor_msgs/Range, sensor QoS)     when `input` is "ranges": one per sensor
  sensor_layout (navhd_msgs/SensorLayout, latched)     replaces the checkpoint's layout if it fits
  model_update (navhd_msgs/ModelUpdate, latched)       hot-swapped after its CRC and checksum check
Publishes:
  action (navhd_msgs/Action), cmd_vel (geometry_msgs/Twist)

The model is the checkpoint given by the `model` parameter. Every frame goes through
`navhd.failsafe.FrameGuard`; stale input (no frame for `timeout` s), malformed or unusable frames
command STOP with the reason in Action.reason, logged once per episode of trouble.
"""

from __future__ import annotations

import time
import zlib

import numpy as np
import torch
from geometry_msgs.msg import Twist
from rclpy.node import Node
from sensor_msgs.msg import Range

from navhd import robot
from navhd.checkpoint import CheckpointError, load_checkpoint
from navhd.failsafe import FrameGuard, Reason, StaleWatch, TroubleLog
from navhd.layout import SensorLayout as Layout
from navhd.policy import Policy
from navhd.range_sync import RangeSync
from navhd.ros import interface as ri
from navhd.ros.params import Param, declare
from navhd_msgs.msg import Action, ModelUpdate, RangeArray, SensorLayout

NAN_SCORES = [float("nan")] * Action.NUM_ACTIONS

PARAMS = (
    Param("model", "", "path of the navhd checkpoint (model.pt) to run", required=True),
    Param("timeout", 0.5, "s without a sensor frame before the fail-safe STOP", low=0.0,
          low_exclusive=True),
    Param("max_unknown", 2, "NaN / invalid sensors a frame may hold and still be used", low=0),
    Param("epsilon", 0.0, "probability of a uniformly random action (online exploration)",
          low=0.0, high=1.0),
    Param("seed", 0, "seed of the exploration random generator", low=0),
    Param("input", "range_array", "'range_array', or 'ranges' (one sensor_msgs/Range per sensor)",
          choices=("range_array", "ranges")),
    Param("sync_window", 0.25, "s; how far apart per-sensor readings of one frame may be",
          low=0.0, low_exclusive=True),
)


class PolicyNode(Node):
    def __init__(self) -> None:
        super().__init__("policy_node", start_parameter_services=False)
        # One frame is a [1, d] forward pass: thread fan-out only adds wake-up latency.
        torch.set_num_threads(1)
        p = declare(self, PARAMS)
        self.policy = self._load(p["model"])
        self.layout = self._checkpoint_layout(self.policy)
        self.guard = FrameGuard(self.layout, max_unknown=p["max_unknown"])
        self.stale = StaleWatch(p["timeout"])
        self.trouble = TroubleLog()
        self.epsilon = p["epsilon"]
        self.rng = np.random.default_rng(p["seed"])
        self.twists = [self._twist(vl, vr) for vl, vr in robot.ACTION_WHEELS]

        self.action_pub = self.create_publisher(Action, ri.ACTION, ri.COMMAND_QOS)
        self.cmd_pub = self.create_publisher(Twist, ri.CMD_VEL, ri.COMMAND_QOS)
        if p["input"] == "range_array":
            self.create_subscription(
                RangeArray, ri.RANGE_ARRAY, self.on_range_array, ri.SENSOR_QOS
            )
        else:  # "ranges"
            self.sync = RangeSync(self.layout.frame_ids, p["sync_window"])
            for fid in self.layout.frame_ids:
                self.create_subscription(
                    Range, ri.range_topic(fid), lambda m, f=fid: self.on_range(f, m), ri.SENSOR_QOS
                )
        self.create_subscription(SensorLayout, ri.SENSOR_LAYOUT, self.on_layout, ri.LATCHED_QOS)
        self.create_subscription(
            ModelUpdate, ri.MODEL_UPDATE, self.on_model_update, ri.LATCHED_QOS
        )
        self.create_timer(min(0.1, p["timeout"] / 4), self.on_watchdog)
        self.get_logger().info(
            f"model {self.policy.model_name} v{self.policy.version} ({len(self.layout)} sensors), "
            f"input {p['input']}, timeout {p['timeout']} s, epsilon {self.epsilon}"
        )

    @staticmethod
    def _load(source: str | bytes, version: int | None = None) -> Policy:
        """A policy from a checkpoint; its version is the learner's, stored in the checkpoint."""
        ckpt = load_checkpoint(source)
        if version is None:
            version = int(ckpt.extra.get("model_version", 0))
        return Policy.from_checkpoint(ckpt, version=version)

    @staticmethod
    def _checkpoint_layout(policy: Policy) -> Layout:
        if policy.layout is None:
            raise ValueError("the checkpoint carries no sensor layout")
        return Layout.from_dict(policy.layout)

    @staticmethod
    def _twist(v_left: float, v_right: float) -> Twist:
        """cmd_vel of a primitive: the micro:bot's wheel speeds (navhd.robot)."""
        t = Twist()
        t.linear.x, t.angular.z = robot.wheels_to_twist(v_left, v_right)
        return t

    # --- inputs -----------------------------------------------------------------------------
    def on_range_array(self, msg: RangeArray) -> None:
        self.act(msg.header.stamp, msg.ranges, msg.layout_version)

    def on_range(self, frame_id: str, msg: Range) -> None:
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        frame = self.sync.add(frame_id, stamp, msg.range)
        if frame is not None:
            self.act(msg.header.stamp, frame[1], None)

    def on_layout(self, msg: SensorLayout) -> None:
        try:
            layout = ri.layout_from_msg(msg)
        except ValueError as exc:
            self.get_logger().error(f"ignoring an invalid sensor_layout: {exc}")
            return
        if len(layout) != self.policy.num_sensors:
            self.get_logger().error(
                f"ignoring sensor_layout with {len(layout)} sensors: the model takes "
                f"{self.policy.num_sensors}"
            )
            return
        self.layout = layout
        self.guard = FrameGuard(layout, max_unknown=self.guard.max_unknown)

    def on_model_update(self, msg: ModelUpdate) -> None:
        data = msg.data.tobytes() if hasattr(msg.data, "tobytes") else bytes(msg.data)
        problem = None
        if msg.format != ModelUpdate.FORMAT_CHECKPOINT:
            problem = f"format {msg.format} is not FORMAT_CHECKPOINT"
        elif zlib.crc32(data) != msg.crc32:
            problem = (
                f"CRC mismatch (message says {msg.crc32:#010x}, data has {zlib.crc32(data):#010x})"
            )
        elif msg.model_version <= self.policy.version:
            problem = f"version {msg.model_version} is not newer than {self.policy.version}"
        if problem is None:
            try:
                candidate = self._load(data, version=msg.model_version)
                if candidate.num_sensors != self.policy.num_sensors:
                    problem = (
                        f"{candidate.num_sensors} sensors, the running model has "
                        f"{self.policy.num_sensors}"
                    )
            except (CheckpointError, ValueError, KeyError, RuntimeError) as exc:
                problem = f"checkpoint refused: {exc}"
        if problem is not None:
            self.get_logger().error(f"refusing model update v{msg.model_version}: {problem}")
            return
        self.policy = candidate
        self.get_logger().info(
            f"hot-swapped to model v{msg.model_version} ({candidate.model_name})"
        )

    # --- decisions --------------------------------------------------------------------------
    def act(self, stamp, ranges, layout_version: int | None) -> None:
        self.stale.frame(time.monotonic())
        verdict = self.guard.check(ranges, layout_version)
        if verdict.obs is None:
            self.publish(stamp, Action.STOP, NAN_SCORES, verdict.reason, verdict.detail)
            return
        action, scores = self.policy.act(verdict.obs)
        reason = Reason.GREEDY
        if self.epsilon > 0.0 and self.rng.random() < self.epsilon:
            action, reason = int(self.rng.integers(Action.NUM_ACTIONS)), Reason.EXPLORE
        self.publish(stamp, action, [float(s) for s in scores], reason)

    def on_watchdog(self) -> None:
        now = time.monotonic()
        if self.stale.stale(now):
            detail = (
                f"no sensor frame for {self.stale.age(now):.2f} s (timeout {self.stale.timeout} s)"
            )
            self.publish(
                self.get_clock().now().to_msg(), Action.STOP, NAN_SCORES, Reason.STALE, detail
            )

    def publish(self, stamp, action: int, scores, reason: Reason, detail: str = "") -> None:
        line = self.trouble.report(reason, detail)
        if line and reason.is_failsafe:
            self.get_logger().warning(line)
        elif line:  # rclpy binds one severity to each logging call site
            self.get_logger().info(line)
        msg = Action(
            action=action,
            scores=scores,
            model_version=self.policy.version,
            source=Action.SOURCE_POLICY,
            reason=getattr(Action, f"REASON_{reason.name}"),
        )
        msg.header.stamp = stamp
        self.action_pub.publish(msg)
        self.cmd_pub.publish(self.twists[action])


def main(args=None) -> None:
    ri.spin_node(PolicyNode, args)


if __name__ == "__main__":
    main()
