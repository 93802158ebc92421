"""policy_node: sensor frames in, motion primitives out, failing safe.

Subscribes:
  range_array (navhd_msgs/RangeArray, sensor QoS)      when `input` is "range_array" (default)
  range/<frame_id> (sensor_msgs/Range, sensor QoS)     when `input` is "ranges": one per sensor
  sensor_layout (navhd_msgs/SensorLayout, latched)     compared with the model's layout, not obeyed
  model_update (navhd_msgs/ModelUpdate, latched)       hot-swapped when navhd.model_gate admits it
Publishes:
  action (navhd_msgs/Action), cmd_vel (geometry_msgs/Twist)

The model is the checkpoint given by the `model` parameter. Every frame goes through
`navhd.failsafe.FrameGuard` for the running model's own layout; stale input (no frame for
`timeout` s, or a frame stamped more than `stamp_tolerance` s away from this node's clock),
malformed or unusable frames command STOP with the reason in Action.reason, logged once per
episode of trouble.

Nothing from the network can silence the fail-safe: the watchdog that publishes STOP runs in its
own thread, and a model update is checked (signature first: `trusted_keys`) and loaded in another,
so neither a slow load nor a flood on the executor delays the STOP. A callback that fails on
hostile input is logged and counted; the node keeps running with the model it has.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import numpy as np
import torch
from geometry_msgs.msg import Twist
from rclpy.node import Node
from sensor_msgs.msg import Range

from navhd import robot
from navhd.checkpoint import CheckpointError, load_checkpoint
from navhd.failsafe import FrameGuard, Reason, StaleWatch, TroubleLog
from navhd.layout import SensorLayout as Layout
from navhd.model_gate import INVALID_MODEL, ModelGate, Update, UpdateRefused
from navhd.policy import Policy
from navhd.range_sync import RangeSync
from navhd.ros import interface as ri
from navhd.ros.params import Param, declare
from navhd.security.signing import SignatureError, TrustStore, read_signature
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
    Param("stamp_tolerance", 1.0, "s; a frame stamped further than this from the node's clock "
          "is STALE", low=0.0, low_exclusive=True),
    Param("trusted_keys", (), "Ed25519 public keys (.pub files or folders of them) whose signed "
          "model updates are accepted; none: no hot swap unless allow_unsigned_models"),
    Param("allow_unsigned_models", False, "development switch: hot-swap unsigned updates "
          "(anyone on the DDS graph can then replace the model)"),
)

# Test hook (tests/test_policy_security.py): each model load takes at least this long, standing
# in for a large model on a slow host, so the fail-safe's independence from loading is measured.
LOAD_DELAY_ENV = "NAVHD_POLICY_LOAD_DELAY_S"


class PolicyNode(Node):
    def __init__(self) -> None:
        super().__init__("policy_node", start_parameter_services=False)
        # One frame is a [1, d] forward pass: thread fan-out only adds wake-up latency.
        torch.set_num_threads(1)
        p = declare(self, PARAMS)
        trust = TrustStore.from_files(p["trusted_keys"]) if p["trusted_keys"] else None
        self.policy = self._load_startup_model(p["model"], trust)
        self.layout = self._checkpoint_layout(self.policy)
        self.guard = FrameGuard(self.layout, max_unknown=p["max_unknown"])
        # Layout versions whose frames are judged by this layout: the model's, and any broadcast
        # layout that describes the same sensors (a broadcast that disagrees is reported only).
        self.layout_versions = {self.layout.version}
        self.layout_disagreements = 0
        self.stale = StaleWatch(p["timeout"])
        self.stamp_tolerance = p["stamp_tolerance"]
        self.bad_stamps = 0
        self.callback_errors = 0
        self.trouble = TroubleLog()
        self.epsilon = p["epsilon"]
        self.rng = np.random.default_rng(p["seed"])
        self.twists = [self._twist(vl, vr) for vl, vr in robot.ACTION_WHEELS]
        self.gate = ModelGate(ModelUpdate.FORMAT_CHECKPOINT, trust, p["allow_unsigned_models"],
                              self.policy.version)
        self._publish_lock = threading.Lock()  # the watchdog thread publishes too
        self._stop = threading.Event()
        self._mailbox: list[Update] = []  # the newest update waiting for the loader
        self._mail = threading.Condition()
        self._load_delay = float(os.environ.get(LOAD_DELAY_ENV, "0") or 0)

        self.action_pub = self.create_publisher(Action, ri.ACTION, ri.COMMAND_QOS)
        self.cmd_pub = self.create_publisher(Twist, ri.CMD_VEL, ri.COMMAND_QOS)
        if p["input"] == "range_array":
            self.create_subscription(
                RangeArray, ri.RANGE_ARRAY, self.on_range_array, ri.SENSOR_QOS
            )
        else:  # "ranges"
            self.sync = RangeSync(self.layout.frame_ids, p["sync_window"], self.stamp_tolerance)
            for fid in self.layout.frame_ids:
                self.create_subscription(
                    Range, ri.range_topic(fid), lambda m, f=fid: self.on_range(f, m), ri.SENSOR_QOS
                )
        self.create_subscription(SensorLayout, ri.SENSOR_LAYOUT, self.on_layout, ri.LATCHED_QOS)
        self.create_subscription(
            ModelUpdate, ri.MODEL_UPDATE, self.on_model_update, ri.LATCHED_QOS
        )
        self._threads = [
            threading.Thread(target=self._watchdog_loop, args=(min(0.1, p["timeout"] / 4),),
                             name="policy-watchdog", daemon=True),
            threading.Thread(target=self._loader_loop, name="policy-loader", daemon=True),
        ]
        for t in self._threads:
            t.start()
        if self.gate.allow_unsigned:
            self.get_logger().warning(
                "allow_unsigned_models is ON: any process on the DDS graph can replace the model "
                "that drives the robot. Development only; configure trusted_keys instead.")
        elif trust is None:
            self.get_logger().warning(
                "no trusted_keys: model updates are refused (hot swap disabled) and the model "
                "file is not verified")
        self.get_logger().info(
            f"model {self.policy.model_name} v{self.policy.version} ({len(self.layout)} sensors), "
            f"input {p['input']}, timeout {p['timeout']} s, epsilon {self.epsilon}, "
            f"updates: {self.gate.mode}"
        )

    def destroy_node(self) -> None:
        self._stop.set()
        with self._mail:
            self._mail.notify_all()
        for t in self._threads:
            t.join(2.0)
        super().destroy_node()

    @staticmethod
    def _load(source: str | bytes, version: int | None = None,
              expect_d: int | None = None) -> Policy:
        """A policy from a checkpoint; its version is the learner's, stored in the checkpoint."""
        ckpt = load_checkpoint(source, expect_d=expect_d)
        if version is None:
            version = int(ckpt.extra.get("model_version", 0))
        return Policy.from_checkpoint(ckpt, version=version)

    @classmethod
    def _load_startup_model(cls, path: str, trust: TrustStore | None) -> Policy:
        """The `model` file; with trusted keys it must carry a valid signature (`<file>.sig`),
        whose version becomes the running version."""
        if trust is None or not Path(path).is_file():
            return cls._load(path)  # a missing file is its CheckpointError, not a signature's
        found = read_signature(path)
        if found is None:
            raise ValueError(f"{path} has no signature ({path}.sig) and trusted_keys are "
                             f"configured: sign it with `navhd keys sign {path}`")
        sig, version, fmt = found
        data = Path(path).read_bytes()
        try:
            trust.check(version, fmt, data, sig.key_id, sig.signature)
        except SignatureError as exc:
            raise ValueError(f"{path}: {exc}") from None
        return cls._load(data, version=version)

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
    def _guarded(self, what: str, fn, *args) -> None:
        """Run a callback on hostile input; a failure is logged and counted, never fatal."""
        try:
            fn(*args)
        except Exception as exc:  # noqa: BLE001 - any input must leave the node running
            self.callback_errors += 1
            self.get_logger().error(f"{what}: {type(exc).__name__}: {exc} (ignored)",
                                    throttle_duration_sec=5.0)

    def on_range_array(self, msg: RangeArray) -> None:
        self._guarded("range_array", self._on_range_array, msg)

    def _on_range_array(self, msg: RangeArray) -> None:
        if self._stamp_ok(msg.header.stamp):
            self.act(msg.header.stamp, msg.ranges, msg.layout_version)

    def on_range(self, frame_id: str, msg: Range) -> None:
        self._guarded(f"range/{frame_id}", self._on_range, frame_id, msg)

    def _on_range(self, frame_id: str, msg: Range) -> None:
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        before = self.sync.bad_stamps
        frame = self.sync.add(frame_id, stamp, msg.range, now=self._clock_s())
        if self.sync.bad_stamps != before:
            self.bad_stamps += 1
            self._report_bad_stamp(stamp)
        elif frame is not None:
            self.act(msg.header.stamp, frame[1], None)

    def _clock_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _stamp_ok(self, stamp) -> bool:
        """A frame stamped far from this node's clock is STALE: not acted on, counted."""
        t = stamp.sec + stamp.nanosec * 1e-9
        if abs(t - self._clock_s()) <= self.stamp_tolerance:
            return True
        self.bad_stamps += 1
        self._report_bad_stamp(t)
        return False

    def _report_bad_stamp(self, t: float) -> None:
        detail = (f"frame stamped {t - self._clock_s():+.3f} s from this node's clock "
                  f"(tolerance {self.stamp_tolerance} s; {self.bad_stamps} such frames)")
        if not self.publish(self.get_clock().now().to_msg(), Action.STOP, NAN_SCORES,
                            Reason.STALE, detail):
            # Already stopped (e.g. no frame yet): the fail-safe line is not repeated, but a
            # far-stamped frame is news of its own (a clock fault, or someone poisoning the
            # sync); said at most every 5 s.
            self.get_logger().warning(f"stale input: {detail}", throttle_duration_sec=5.0)

    def on_layout(self, msg: SensorLayout) -> None:
        self._guarded("sensor_layout", self._on_layout, msg)

    def _on_layout(self, msg: SensorLayout) -> None:
        """The model was trained on its own layout; a broadcast one is compared, never obeyed."""
        try:
            layout = ri.layout_from_msg(msg)
        except ValueError as exc:
            self.layout_disagreements += 1
            self.get_logger().error(f"ignoring an invalid sensor_layout: {exc}")
            return
        if same_sensors(layout, self.layout):
            if layout.version not in self.layout_versions:
                self.layout_versions.add(layout.version)
                self.get_logger().info(f"sensor_layout v{layout.version} describes the model's "
                                       f"sensors: its frames are accepted")
            return
        self.layout_disagreements += 1
        self.get_logger().error(
            f"sensor_layout v{layout.version} ({len(layout)} sensors) disagrees with the model's "
            f"layout v{self.layout.version} ({len(self.layout)} sensors): reported, not obeyed "
            f"({self.layout_disagreements} so far)", throttle_duration_sec=10.0)

    def on_model_update(self, msg: ModelUpdate) -> None:
        """Queue the update for the loader thread (the newest one wins); never block here."""
        self._guarded("model_update", self._queue_update, msg)

    def _queue_update(self, msg: ModelUpdate) -> None:
        update = Update.from_msg(msg)
        with self._mail:
            self._mailbox[:] = [update]
            self._mail.notify()

    def _loader_loop(self) -> None:
        while not self._stop.is_set():
            with self._mail:
                while not self._mailbox and not self._stop.is_set():
                    self._mail.wait()
                if self._stop.is_set():
                    return
                update = self._mailbox.pop()
            try:
                self._load_update(update)
            except Exception as exc:  # noqa: BLE001 - the loader must outlive any update
                self.get_logger().error(f"model update v{update.version}: {exc}")

    def _load_update(self, update: Update) -> None:
        try:
            self.gate.admit(update)  # format, CRC, signature, version: nothing parsed yet
            if self._load_delay:
                time.sleep(self._load_delay)
            try:
                candidate = self._load(update.data, version=update.version,
                                       expect_d=self.policy.num_sensors)
            except (CheckpointError, ValueError, KeyError, RuntimeError, TypeError) as exc:
                self.gate.refuse(INVALID_MODEL)
                raise UpdateRefused(INVALID_MODEL, f"checkpoint refused: {exc}") from None
        except UpdateRefused as exc:
            if self.gate.first_of_cause(exc.cause):
                self.get_logger().error(
                    f"refusing model update v{update.version} ({exc.cause}): {exc}; further "
                    f"refusals for this cause are counted, not logged")
            return
        self.policy = candidate  # one reference swap: act() sees the old or the new model
        self.gate.accept(update.version)
        self.get_logger().info(f"hot-swapped to model v{update.version} ({candidate.model_name})")

    # --- decisions --------------------------------------------------------------------------
    def act(self, stamp, ranges, layout_version: int | None) -> None:
        self.stale.frame(time.monotonic())
        if layout_version in self.layout_versions:
            layout_version = None  # a version that describes the model's sensors
        verdict = self.guard.check(ranges, layout_version)
        if verdict.obs is None:
            self.publish(stamp, Action.STOP, NAN_SCORES, verdict.reason, verdict.detail)
            return
        policy = self.policy
        action, scores = policy.act(verdict.obs)
        reason = Reason.GREEDY
        if self.epsilon > 0.0 and self.rng.random() < self.epsilon:
            action, reason = int(self.rng.integers(Action.NUM_ACTIONS)), Reason.EXPLORE
        self.publish(stamp, action, [float(s) for s in scores], reason, version=policy.version)

    def _watchdog_loop(self, period: float) -> None:
        """The fail-safe, in its own thread: STOP at `period` while no fresh frame arrives."""
        while not self._stop.wait(period):
            if not self.context.ok():  # shutting down: nothing left to publish into
                return
            try:
                self.on_watchdog()
            except Exception as exc:  # noqa: BLE001 - the fail-safe must not die
                self.get_logger().error(f"watchdog: {exc}", throttle_duration_sec=5.0)

    def on_watchdog(self) -> None:
        now = time.monotonic()
        if self.stale.stale(now):
            age = self.stale.age(now)
            since = "no sensor frame yet" if age == float("inf") else (
                f"no sensor frame for {age:.2f} s")
            self.publish(self.get_clock().now().to_msg(), Action.STOP, NAN_SCORES, Reason.STALE,
                         f"{since} (timeout {self.stale.timeout} s)")

    def publish(self, stamp, action: int, scores, reason: Reason, detail: str = "",
                version: int | None = None) -> bool:
        """Publish one decision; True when it changed the fail-safe state (and was logged)."""
        with self._publish_lock:
            line = self.trouble.report(reason, detail)
            if line and reason.is_failsafe:
                self.get_logger().warning(line)
            elif line:  # rclpy binds one severity to each logging call site
                self.get_logger().info(line)
            msg = Action(
                action=action,
                scores=scores,
                model_version=self.policy.version if version is None else version,
                source=Action.SOURCE_POLICY,
                reason=getattr(Action, f"REASON_{reason.name}"),
            )
            msg.header.stamp = stamp
            self.action_pub.publish(msg)
            self.cmd_pub.publish(self.twists[action])
            return line is not None


def same_sensors(a: Layout, b: Layout, tol: float = 1e-4) -> bool:
    """Two layouts describe the same sensors (names, order, poses, beams), whatever version."""
    if a.frame_ids != b.frame_ids:
        return False
    fa, fb = a.as_arrays(), b.as_arrays()
    return all(np.allclose(fa[key], fb[key], atol=tol) for key in fa if key in fb)


def main(args=None) -> None:
    ri.spin_node(PolicyNode, args)


if __name__ == "__main__":
    main()
