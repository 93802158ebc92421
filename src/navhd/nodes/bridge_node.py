"""bridge_node: the firmware's serial stream on ROS 2 and zenoh, and commands back to it.

Firmware -> host (every frame also put on zenoh as CDR, keys in navhd.bridge.keys):
  action (navhd_msgs/Action)            the firmware's decisions (source FIRMWARE); a STOP of
                                        its own (reason STALE) while the link is down
  telemetry (navhd_msgs/Telemetry)      the firmware's, about once a second (stop_reason: why
                                        its fail-safe last stopped the motors)
  range_array (navhd_msgs/RangeArray)   mode "mirror": the firmware's sonar frames...
  range/<frame_id> (sensor_msgs/Range)  ...and each sensor, when a layout is known
  ~/telemetry (navhd_msgs/Telemetry)    the bridge's own link counters (host side)
  ~/hello (navhd_msgs/Hello, latched)   the firmware's latest Hello
  sensor_layout (latched)               mode "mirror" with a layout_file: that layout
Host -> firmware:
  DriveMode frame at every link-up and firmware Hello: parameter `drive` ("onboard": the
                                        firmware's model drives; "host": host Actions do)
  action (navhd_msgs/Action, commands QoS)         drive "host": forwarded to the firmware (all
                                                   but source FIRMWARE, which is the firmware's
                                                   own); it obeys each for 500 ms
  model_update (navhd_msgs/ModelUpdate, latched)   FORMAT_FIXED_POINT blobs, sent as ModelChunks
                                                   when navhd.model_gate admits them
  range_array (navhd_msgs/RangeArray, sensor QoS)  mode "host_driven": forwarded to the firmware,
                                                   which infers on them (hardware in the loop)
  zenoh navhd/<robot>/cmd/model_update, navhd/<robot>/cmd/range_array: the same, from zenoh
On-board learning (navhd.bridge.OnboardLearning, requests admitted by navhd.bridge.adapt):
  AdaptCommand frame at every link-up and firmware Hello while learning is wanted: parameter
                                        `adapt` (off | imitation | reinforce |
                                        imitation+reinforce) and adapt_* at start-up, or the
                                        last trusted request
  adapt_request (navhd_msgs/AdaptRequest, commands QoS), zenoh navhd/<robot>/cmd/adapt:
                                        signed requests (on, off, rollback, read, status), sent
                                        as AdaptCommand frames when navhd.bridge.AdaptGate admits
                                        them (trusted_keys, a newer sequence)
  adapt_reply (navhd_msgs/AdaptReply), zenoh navhd/<robot>/bridge/adapt_reply: the answer to
                                        each request (refused: why; READ: the model read back)
  action (onboard drive, learning from labels): host Actions of reason COMMANDED, forwarded as
                                        labels

Every model update, from ROS or zenoh, passes `navhd.bridge.FirmwareGate` (a ModelGate for
FORMAT_FIXED_POINT whose running version is the firmware's reported model) before the uploader
sees it: signed by one of `trusted_keys` and newer, or, with the development switch
`allow_unsigned_models`, any newer one; with neither, none (hot swap disabled). Refusals are
counted per cause and logged once per cause; undecodable zenoh payloads are counted and their
log throttled, so a flood from the network cannot flood the log.

The link logic (handshake, silence, reconnect, chunking), the upload policy (which model the
firmware should run, resent after a reboot, the newest one sent last) and on-board learning
(which AdaptCommands go out, their answers paired in order, the read-back, labels) are
navhd.bridge (`BridgeLink`, `ModelUploader`, `OnboardLearning`); this is the adapter.
docs/BRIDGE.md describes the key space, the link protocol and the zenoh configuration.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Range

from navhd import wire
from navhd.bridge import (
    BridgeLink,
    CheckedBlob,
    FirmwareGate,
    KeySpace,
    LinkConfig,
    LinkDown,
    LinkEvents,
    LinkState,
    ModelUploader,
    OnboardLearning,
    OnboardReply,
    Outcome,
    Submitted,
    UploadResult,
    robot_from_namespace,
)
from navhd.bridge import convert as cv
from navhd.bridge.adapt import START_MODES, AdaptGate, Request, command
from navhd.bridge.zenoh_mirror import ZenohMirror, config_from_file, describe, zenoh_config
from navhd.export import adapt as adapt_rule
from navhd.layout import load_layout
from navhd.model_gate import Update, UpdateRefused
from navhd.ros import interface as ri
from navhd.ros.params import Param, ParameterError, declare
from navhd.security.signing import TrustStore
from navhd_msgs.msg import (
    Action,
    AdaptCommand,
    AdaptReply,
    AdaptRequest,
    DriveMode,
    Hello,
    ModelUpdate,
    RangeArray,
    SensorLayout,
    Telemetry,
)

MODES = ("mirror", "host_driven")
DRIVES = {"onboard": DriveMode.ONBOARD, "host": DriveMode.HOST}
STOP_PERIOD = 0.5  # s between fail-safe STOPs while the link is down
BAD_INPUT_LOG_PERIOD = 5.0  # s between log lines about bad input from the network
REFUSALS_LOG_PERIOD = 10.0  # s between summaries of what was counted and not logged meanwhile


@dataclass(frozen=True)
class OffIsFalse(Param):
    """A string choice in which a bare YAML `off` (YAML 1.1 reads it as false) means "off"."""

    def check(self, value: Any, node_name: str = "node") -> Any:
        return super().check("off" if value is False else value, node_name)


PARAMS = (
    Param("port", "/dev/ttyACM0", "serial port: a device, a pty, or socket://HOST:PORT"),
    Param("baud", 115200, "serial baud rate (ignored by pty and socket ports)", low=1),
    Param(
        "mode",
        "mirror",
        "'mirror': the firmware senses; 'host_driven': forward range_array to the firmware "
        "(hardware in the loop)",
        choices=MODES,
    ),
    Param(
        "drive",
        "onboard",
        "who drives the motors: 'onboard' (the firmware's model) or 'host' (Actions on the "
        "action topic: policy_node, teleop_node; each obeyed for 500 ms). Start-up only: "
        "nothing on the network can change it",
        choices=tuple(DRIVES),
    ),
    Param("robot", "", "robot name in the zenoh keys navhd/<robot>/...; '' = the namespace"),
    Param("base_frame", "base_link", "frame_id of the frames the bridge publishes"),
    Param("layout_file", "", "YAML sensor layout (mirror mode: published, names range/*)"),
    Param("num_sensors", 0, "sensors the firmware's model must take; 0 = the layout's / any",
          low=0),
    Param("silence_timeout", 2.5, "s without a firmware frame before the link counts as lost",
          low=0.0, low_exclusive=True),
    Param("handshake_timeout", 2.0, "s to wait for the firmware's Hello after opening",
          low=0.0, low_exclusive=True),
    Param("reconnect_max", 5.0, "s, longest wait between reconnect attempts",
          low=0.0, low_exclusive=True),
    Param("update_attempts", 3, "transfers of one model update before giving up", low=1),
    Param("telemetry_period", 1.0, "s between the bridge's own Telemetry reports",
          low=0.0, low_exclusive=True),
    OffIsFalse("zenoh_mode", "peer", "peer | client | router | off",
               choices=("peer", "client", "router", "off")),
    Param("zenoh_connect", (), "zenoh endpoints to connect to, e.g. tcp/10.0.0.2:7447"),
    Param("zenoh_listen", (), "zenoh endpoints to listen on; none: loopback only "
          "(tcp/127.0.0.1:0 for a peer), where zenoh's own default is every interface"),
    Param("zenoh_multicast_scouting", False, "find zenoh peers by multicast, and be found by "
          "anyone on the LAN"),
    Param("zenoh_config", "", "zenoh JSON5 config file given to zenoh as is (e.g. bridge.json5 "
          "from `navhd keys zenoh`: TLS client of the robot link's router); when set, it "
          "replaces zenoh_mode (except off), zenoh_connect, zenoh_listen and "
          "zenoh_multicast_scouting"),
    Param("trusted_keys", (), "Ed25519 public keys (.pub files or folders of them) whose signed "
          "model updates are sent to the firmware; none: no hot swap unless "
          "allow_unsigned_models"),
    Param("allow_unsigned_models", False, "development switch: send unsigned updates to the "
          "firmware (anyone on the DDS graph or the zenoh network can then replace its model)"),
    OffIsFalse("adapt", "off", "on-board learning from the start: off, imitation (host Actions "
               "of reason COMMANDED are labels), reinforce (the on-board reward) or "
               "imitation+reinforce; re-sent at every link-up and firmware Hello. Later changed "
               "only by an AdaptRequest signed by one of trusted_keys",
               choices=tuple(START_MODES)),
    Param("adapt_rate", adapt_rule.DEFAULT_RATE, "on-board learning: step gain", low=0, high=255),
    Param("adapt_max_step", adapt_rule.DEFAULT_MAX_STEP, "on-board learning: largest change of "
          "C per dimension per update (int8 units)", low=1, high=adapt_rule.MAX_STEP),
    Param("adapt_close_mm", adapt_rule.DEFAULT_CLOSE_MM, "on-board learning: a valid range "
          "under this is too close (reward -100)", low=0, high=65535),
    Param("adapt_rollback_below", adapt_rule.DEFAULT_ROLLBACK_BELOW_Q8, "on-board learning: a "
          "running reward (Q8, 256 = +1) under this rolls C back", low=-32768, high=32767),
)


class BridgeNode(Node):
    def __init__(self) -> None:
        super().__init__("bridge_node")
        p = declare(self, PARAMS)
        self.mode = p["mode"]
        self.drive = p["drive"]
        self.firmware_drive: int | None = None  # the mode the firmware last said it runs
        self.frame_id = p["base_frame"]
        self.layout = load_layout(p["layout_file"]) if p["layout_file"] else None
        expected = p["num_sensors"] or (len(self.layout) if self.layout else None)
        self.keys = KeySpace(p["robot"] or robot_from_namespace(self.get_namespace()))
        self.started = time.monotonic()
        self.down_since: float | None = None
        self.last_stop = -float("inf")
        self.stop_reason = Telemetry.STOP_REASON_NONE  # the bridge's own: STALE after a STOP
        self.action_times: list[float] = []
        self.reported_drops = 0
        self._times_lock = threading.Lock()
        self.bad_payloads = 0  # zenoh payloads that were not the CDR message of their key
        self.callback_errors = 0
        self._summarized: tuple = ((), (), 0, 0)
        self._last_summary = -float("inf")
        trust = self._trust(p["trusted_keys"])
        # a TrustStore of its own: its floor is the request sequence, not a model version
        self.adapt_gate = AdaptGate(self.keys.robot, self._trust(p["trusted_keys"]))
        adapt_start = self._adapt_start(p)

        self._make_topics()
        self.link = BridgeLink(
            LinkConfig(
                port=p["port"],
                baud=p["baud"],
                expected_sensors=expected,
                silence_timeout=p["silence_timeout"],
                handshake_timeout=p["handshake_timeout"],
                reconnect_max=p["reconnect_max"],
            ),
            LinkEvents(
                on_up=self._while_up(self.on_link_up),
                on_down=self._while_up(self.on_link_down),
                on_hello=self._while_up(self.on_hello),
                on_range_array=self._while_up(self.on_fw_range_array),
                on_action=self._while_up(self.on_fw_action),
                on_telemetry=self._while_up(self.on_fw_telemetry),
                on_drive_mode=self._while_up(self.on_fw_drive_mode),
                on_adapt_command=self._while_up(lambda a: self.onboard.on_fw_adapt(a)),
                on_model_chunk=self._while_up(lambda c: self.onboard.on_fw_model_chunk(c)),
            ),
            clock=lambda: cv.from_time(self.get_clock().now().to_msg()),
        )
        self.uploader = ModelUploader(
            self.link, attempts=p["update_attempts"], on_result=self.on_upload_result
        )
        self.updates = FirmwareGate(
            self.uploader, trust, p["allow_unsigned_models"], on_outcome=self.on_update_outcome
        )
        self.onboard = OnboardLearning(self.link, self.adapt_gate, adapt_start,
                                       on_reply=self.on_adapt_reply, log=self.get_logger(),
                                       log_period=BAD_INPUT_LOG_PERIOD)
        self._warn_about_updates(trust)
        if self.drive == "host":
            self.get_logger().warning(
                f"drive: host: the motors follow the Actions any process on the DDS graph "
                f"publishes on {self.resolve_topic_name(ri.ACTION)} (policy_node, teleop_node); "
                f"the firmware stops them {DriveMode.HOST_TIMEOUT_MS} ms after the last one. "
                f"Not over zenoh. Secure the graph (SROS2, docs/SECURITY.md) on a shared network")
        # its callbacks may come at once: link, uploader, gate and on-board learning exist
        self.zenoh, zenoh_text = self._make_zenoh(p)
        self.uploader.start()
        self.link.start()
        self.create_timer(p["telemetry_period"], self.on_report)
        self.create_timer(STOP_PERIOD / 2, self.on_failsafe)
        self.get_logger().info(
            f"bridging {p['port']} ({self.mode}, drive {self.drive}) as robot "
            f"'{self.keys.robot}', zenoh "
            f"{zenoh_text}, expecting {expected or 'any number of'} sensors, model updates: "
            f"{self.updates.mode}; on-board learning {p['adapt']}, adapt requests: "
            f"{self.adapt_gate.mode}"
        )

    def _adapt_start(self, p: dict) -> wire.AdaptCommand | None:
        """The ON command of the parameters `adapt` and adapt_*, or None for off."""
        if p["adapt"] == "off":
            return None
        try:
            return command(p["adapt"], p["adapt_rate"], p["adapt_max_step"], p["adapt_close_mm"],
                           p["adapt_rollback_below"])
        except UpdateRefused as exc:
            raise ParameterError(f"{self.get_name()}: parameters 'adapt_*': {exc}") from None

    def _trust(self, paths: list[str]) -> TrustStore | None:
        if not paths:
            return None
        try:
            return TrustStore.from_files(paths)
        except ValueError as exc:
            raise ParameterError(f"{self.get_name()}: parameter 'trusted_keys': {exc}") from None

    def _warn_about_updates(self, trust: TrustStore | None) -> None:
        if self.updates.allow_unsigned:
            self.get_logger().warning(
                "allow_unsigned_models is ON: any process on the DDS graph or the zenoh network "
                "can replace the model the firmware runs (and so what the robot does). "
                "Development only; configure trusted_keys instead.")
        elif trust is None:
            self.get_logger().warning(
                "no trusted_keys: model updates for the firmware are refused (hot swap "
                "disabled); the firmware keeps the model it has")

    def _make_topics(self) -> None:
        self.action_pub = self.create_publisher(Action, ri.ACTION, ri.COMMAND_QOS)
        self.telemetry_pub = self.create_publisher(Telemetry, ri.TELEMETRY, ri.STATUS_QOS)
        self.bridge_telemetry_pub = self.create_publisher(Telemetry, "~/telemetry", ri.STATUS_QOS)
        self.hello_pub = self.create_publisher(Hello, "~/hello", ri.LATCHED_QOS)
        self.range_array_pub = self.range_pubs = None
        if self.mode == "mirror":
            self.range_array_pub = self.create_publisher(RangeArray, ri.RANGE_ARRAY, ri.SENSOR_QOS)
            if self.layout is not None:
                pub = self.create_publisher(SensorLayout, ri.SENSOR_LAYOUT, ri.LATCHED_QOS)
                pub.publish(
                    ri.layout_to_msg(self.layout, self.get_clock().now().to_msg(), self.frame_id)
                )
                self._make_range_pubs()
            else:
                self.create_subscription(
                    SensorLayout, ri.SENSOR_LAYOUT, self.on_layout, ri.LATCHED_QOS
                )
        else:
            self.create_subscription(RangeArray, ri.RANGE_ARRAY, self.on_host_frame, ri.SENSOR_QOS)
        self.create_subscription(
            ModelUpdate, ri.MODEL_UPDATE, self.on_model_update, ri.LATCHED_QOS
        )
        if self.drive == "host":
            self.create_subscription(Action, ri.ACTION, self.on_host_action, ri.COMMAND_QOS)
        else:
            self.create_subscription(Action, ri.ACTION, self.on_label, ri.COMMAND_QOS)
        self.create_subscription(AdaptRequest, ri.ADAPT_REQUEST, self.on_adapt_request,
                                 ri.REQUEST_QOS)
        self.adapt_reply_pub = self.create_publisher(AdaptReply, ri.ADAPT_REPLY, ri.REPLY_QOS)

    def _make_zenoh(self, p: dict) -> tuple[ZenohMirror | None, str]:
        """The zenoh session (None when off) and how it was configured, in words."""
        where = f"{self.get_name()}: parameter"
        if p["zenoh_mode"] == "off":
            if p["zenoh_config"]:
                self.get_logger().warning(
                    f"zenoh_mode is off: zenoh_config {p['zenoh_config']} is not used")
            return None, "off"
        if p["zenoh_config"]:
            try:
                config = config_from_file(p["zenoh_config"])
            except ValueError as exc:
                raise ParameterError(f"{where} 'zenoh_config': {exc}") from None
            given = [k for k in ("zenoh_connect", "zenoh_listen") if p[k]]
            if given:
                self.get_logger().warning(
                    f"{' and '.join(given)} ignored: zenoh_config {p['zenoh_config']} decides")
            what = f"from {p['zenoh_config']} ({describe(config)})"
        else:
            try:
                config = zenoh_config(p["zenoh_mode"], p["zenoh_connect"], p["zenoh_listen"],
                                      p["zenoh_multicast_scouting"])
            except ValueError as exc:
                raise ParameterError(f"{where}s 'zenoh_*': {exc}") from None
            what = describe(config)
        try:
            zenoh = ZenohMirror(config)
        except ConnectionError as exc:
            raise ParameterError(f"{self.get_name()}: zenoh {what}: {exc}") from None
        zenoh.subscribe(self.keys.cmd_model_update, self.on_zenoh_model_update)
        zenoh.subscribe(self.keys.cmd_range_array, self.on_zenoh_range_array)
        zenoh.subscribe(self.keys.cmd_adapt, self.on_zenoh_adapt)
        return zenoh, what

    def on_layout(self, msg: SensorLayout) -> None:
        try:
            layout = ri.layout_from_msg(msg)
        except ValueError as exc:
            self.get_logger().error(f"ignoring an invalid sensor_layout: {exc}")
            return
        if self.layout is None or layout.frame_ids != self.layout.frame_ids:
            self.layout = layout
            self._make_range_pubs()
        self.layout = layout

    def _make_range_pubs(self) -> None:
        self.range_pubs = [
            self.create_publisher(Range, ri.range_topic(s.frame_id), ri.SENSOR_QOS)
            for s in self.layout.sensors
        ]

    def _mirror(self, key: str, msg) -> None:
        if self.zenoh is not None:
            self.zenoh.put(key, serialize_message(msg))

    # --- firmware -> host (link thread) -----------------------------------------------------
    def on_link_up(self, hello: wire.Hello) -> None:
        outage = (
            ""
            if self.down_since is None
            else f" after {time.monotonic() - self.down_since:.1f} s down"
        )
        self.down_since = None
        self.get_logger().info(
            f"link up{outage}: firmware {hello.firmware_version >> 16}."
            f"{hello.firmware_version >> 8 & 0xFF}.{hello.firmware_version & 0xFF}, model "
            f"v{hello.model_version}, {hello.num_sensors} sensors, {hello.num_actions} actions"
        )
        if hello.num_sensors == 0:
            self.get_logger().warning(
                "the firmware runs no model: send a model_update "
                "(FORMAT_FIXED_POINT, from navhd export)"
            )
        want = self.uploader.on_link_up(hello)
        if want is not None:
            self.get_logger().warning(
                f"the firmware came back with model v{hello.model_version}: re-sending "
                f"v{want.version}"
            )
        # after the uploader: an update that waited for this is decided against it
        self.updates.firmware_reports(hello.model_version)
        self.firmware_drive = None
        self._send_drive_mode()
        self.onboard.rearm()

    def on_link_down(self, down: LinkDown) -> None:
        if self.down_since is None:
            self.down_since = time.monotonic()
        verb = "refusing the firmware" if down.kind == "refused" else "link down"
        self.get_logger().error(f"{verb} ({down}); fail-safe STOP, reconnecting with backoff")
        self.on_failsafe()

    def on_hello(self, hello: wire.Hello) -> None:
        self.uploader.note_firmware_model(hello.model_version)
        if self.link.state is LinkState.UP:  # the handshake's Hello is reported by on_link_up
            self.updates.firmware_reports(hello.model_version)
            self._send_drive_mode()  # a Hello may be a reboot, which is back on board
            self.onboard.rearm()  # ... and learns no more; a new model starts learning off
        msg = cv.hello_to_ros(hello)
        self.hello_pub.publish(msg)
        self._mirror(self.keys.hello, msg)

    def on_fw_range_array(self, frame: wire.RangeArray) -> None:
        if self.range_array_pub is None:
            return  # host-driven: range_array is our input; never echo onto it
        if (
            frame.layout_version == 0
            and self.layout is not None
            and len(frame.ranges) == len(self.layout)
        ):
            # The firmware does not know the host's layout numbering (it sends 0).
            frame.layout_version = self.layout.version
        msg = cv.range_array_to_ros(frame, self.frame_id)
        self.range_array_pub.publish(msg)
        self._mirror(self.keys.range_array, msg)
        if self.range_pubs and len(frame.ranges) == len(self.range_pubs):
            for pub, r in zip(
                self.range_pubs, cv.per_sensor_ranges(msg, self.layout.sensors), strict=True
            ):
                pub.publish(r)

    def on_fw_action(self, action: wire.Action) -> None:
        with self._times_lock:
            self.action_times.append(time.monotonic())
        if self.drive == "host" and action.model_version == 0:
            # The firmware's own fail-safe STOP (no model chose it); a STALE one is stamped with
            # the firmware's uptime: give it the host's time of arrival.
            if action.reason == Action.REASON_STALE:
                action.header = cv.from_time(self.get_clock().now().to_msg())
        else:
            self.uploader.note_firmware_model(action.model_version)
        msg = cv.action_to_ros(action, self.frame_id)
        self.action_pub.publish(msg)
        self._mirror(self.keys.action, msg)

    def on_fw_telemetry(self, telemetry: wire.Telemetry) -> None:
        msg = cv.telemetry_to_ros(telemetry, self.frame_id)
        self.telemetry_pub.publish(msg)
        self._mirror(self.keys.telemetry, msg)

    def on_fw_drive_mode(self, answer: wire.DriveMode) -> None:
        wanted = DRIVES[self.drive]
        if answer.mode != wanted:
            self.get_logger().error(
                f"the firmware runs drive mode {answer.mode}, the bridge asked for {wanted} "
                f"({self.drive})", throttle_duration_sec=BAD_INPUT_LOG_PERIOD)
        elif self.firmware_drive != answer.mode:
            self.get_logger().info(f"the firmware runs drive mode {self.drive}")
        self.firmware_drive = answer.mode

    # --- host -> firmware -------------------------------------------------------------------
    def _send_drive_mode(self) -> None:
        self.link.send(wire.DriveMode(mode=DRIVES[self.drive]))

    def on_host_action(self, msg: Action) -> None:
        if msg.source == Action.SOURCE_FIRMWARE:
            return  # the firmware's own (what this bridge publishes), or a fail-safe STOP
        try:
            self.link.send(cv.action_from_ros(msg))
        except wire.WireError as exc:
            self.get_logger().error(
                f"cannot forward an action: {exc}", throttle_duration_sec=BAD_INPUT_LOG_PERIOD
            )

    def on_host_frame(self, msg: RangeArray) -> None:
        try:
            self.link.send(cv.range_array_from_ros(msg))
        except wire.WireError as exc:
            self.get_logger().error(
                f"cannot forward a range_array: {exc}", throttle_duration_sec=5.0
            )

    def _guarded(self, what: str, fn, *args) -> None:
        """Run a callback on input from the network: a failure is logged and counted."""
        try:
            fn(*args)
        except Exception as exc:  # noqa: BLE001 - any input must leave the bridge running
            self.callback_errors += 1
            self.get_logger().error(
                f"{what}: {type(exc).__name__}: {exc} (ignored; {self.callback_errors} so far)",
                throttle_duration_sec=BAD_INPUT_LOG_PERIOD)

    def on_zenoh_range_array(self, key: str, payload: bytes) -> None:
        self._guarded(key, self._on_zenoh_range_array, key, payload)

    def _on_zenoh_range_array(self, key: str, payload: bytes) -> None:
        if self.mode != "host_driven":
            self.get_logger().warning(
                f"ignoring {key}: forwarding frames needs mode host_driven (it switches the "
                f"firmware off its own sensors)",
                throttle_duration_sec=10.0,
            )
            return
        msg = self._decode(key, payload, RangeArray)
        if msg is not None:
            self.on_host_frame(msg)

    def on_model_update(self, msg: ModelUpdate) -> None:
        self._guarded(ri.MODEL_UPDATE, self.submit_update, msg, ri.MODEL_UPDATE)

    def on_zenoh_model_update(self, key: str, payload: bytes) -> None:
        self._guarded(key, self._on_zenoh_model_update, key, payload)

    def _on_zenoh_model_update(self, key: str, payload: bytes) -> None:
        msg = self._decode(key, payload, ModelUpdate)
        if msg is not None:
            self.submit_update(msg, key)

    def _decode(self, key: str, payload: bytes, msg_type):
        try:
            return deserialize_message(payload, msg_type)
        except Exception as exc:  # noqa: BLE001 (rclpy raises its own RMWError / others)
            self.bad_payloads += 1
            self.get_logger().error(
                f"ignoring {len(payload)} bytes on {key}: not a CDR {msg_type.__name__} ({exc}); "
                f"{self.bad_payloads} bad payloads so far",
                throttle_duration_sec=BAD_INPUT_LOG_PERIOD,
            )
            return None

    def submit_update(self, msg: ModelUpdate, origin: str) -> None:
        """Gate a model update (navhd.bridge.FirmwareGate); on_update_outcome logs the result."""
        if msg.format != ModelUpdate.FORMAT_FIXED_POINT:
            self.get_logger().info(
                f"model update v{msg.model_version} from {origin} is format {msg.format}, "
                f"not FORMAT_FIXED_POINT: not for the firmware",
                throttle_duration_sec=BAD_INPUT_LOG_PERIOD,
            )
            return
        self.updates.submit(Update.from_msg(msg, origin))

    def on_update_outcome(self, outcome: Outcome) -> None:
        """From the thread that decided it (the executor, zenoh's, or the link's)."""
        u, log = outcome.update, self.get_logger()
        where = f"model update v{u.version} from {u.origin}"
        if outcome.refused is not None:
            if outcome.first_of_cause:
                log.error(f"refusing {where} ({outcome.refused.cause}): {outcome.refused}; "
                          f"further refusals for this cause are counted, not logged")
        elif outcome.waiting:
            log.info(f"{where}: waiting for the firmware's model version before it is compared",
                     throttle_duration_sec=BAD_INPUT_LOG_PERIOD)
        elif outcome.submitted is Submitted.RUNNING:
            log.info(f"{where}: the firmware runs it")
        elif outcome.checked is not None:
            c = outcome.checked
            log.info(f"{where}: {len(c.blob)} bytes ({c.model.n}x{c.model.d}), sending")

    def on_upload_result(self, checked: CheckedBlob, result: UploadResult) -> None:
        """From the upload thread, after each transfer."""
        v = checked.version
        if result.ok:
            self.get_logger().info(
                f"model v{v} sent in {result.seconds:.2f} s "
                f"({result.attempts} attempt(s)): {result.detail}"
            )
        elif result.refused:
            self.get_logger().error(
                f"model v{v} refused by the firmware after {result.attempts} "
                f"attempt(s): {result.detail}"
            )
        else:
            self.get_logger().warning(
                f"model v{v} not sent ({result.detail}): sending it when the link is back"
            )

    # --- on-board learning (navhd.bridge.OnboardLearning) ----------------------------------
    def on_adapt_request(self, msg: AdaptRequest) -> None:
        self._guarded(ri.ADAPT_REQUEST, self.onboard.submit,
                      Request.from_msg(msg, ri.ADAPT_REQUEST))

    def on_zenoh_adapt(self, key: str, payload: bytes) -> None:
        self._guarded(key, self._on_zenoh_adapt, key, payload)

    def _on_zenoh_adapt(self, key: str, payload: bytes) -> None:
        if self.onboard.too_large(key, len(payload)):  # before anything is decoded
            return
        msg = self._decode(key, payload, AdaptRequest)
        if msg is not None:
            self.onboard.submit(Request.from_msg(msg, key))

    def on_adapt_reply(self, r: OnboardReply) -> None:
        """From the thread that decided it (the executor, zenoh's, the link's, the read-back's)."""
        reply = AdaptReply(sequence=r.sequence, refused=r.refused)
        if r.state is not None:
            reply.state = self._adapt_to_ros(r.state)
        if r.model is not None:
            reply.model = ModelUpdate(model_version=r.model.version,
                                      format=ModelUpdate.FORMAT_FIXED_POINT,
                                      data=r.model.blob, crc32=r.model.crc32)
        reply.header.stamp, reply.header.frame_id = self.get_clock().now().to_msg(), self.frame_id
        self.adapt_reply_pub.publish(reply)
        self._mirror(self.keys.adapt_reply, reply)

    @staticmethod
    def _adapt_to_ros(c: wire.AdaptCommand) -> AdaptCommand:
        return AdaptCommand(command=c.command, rate=c.rate, max_step=c.max_step,
                            close_mm=c.close_mm, rollback_below=c.rollback_below,
                            updates=c.updates, refused=c.refused, frames=c.frames,
                            reward_avg=c.reward_avg, rolled_back=c.rolled_back)

    def on_label(self, msg: Action) -> None:
        """Onboard drive: a host Action is a label while the firmware learns from them
        (OnboardLearning.label decides)."""
        self.onboard.label(cv.action_from_ros(msg))

    # --- timers -----------------------------------------------------------------------------
    def on_failsafe(self) -> None:
        if self.down_since is None or self.link.state is LinkState.UP:
            return
        now = time.monotonic()
        if now - self.last_stop < STOP_PERIOD:
            return
        self.last_stop = now
        self.stop_reason = Action.REASON_STALE
        msg = cv.stop_action(
            self.get_clock().now().to_msg(), self.uploader.firmware_model, self.frame_id
        )
        self.action_pub.publish(msg)
        self._mirror(self.keys.action, msg)

    def on_report(self) -> None:
        s = self.link.stats
        with self._times_lock:
            times, self.action_times = self.action_times, []
        period = (times[-1] - times[0]) / (len(times) - 1) if len(times) > 1 else 0.0
        fw = self.link.firmware
        msg = Telemetry(
            uptime_ms=cv.clamp_u32((time.monotonic() - self.started) * 1000),
            loop_period=period,
            frames_received=cv.clamp_u32(s.frames_ok),
            frames_dropped=cv.clamp_u32(s.dropped),
            crc_errors=cv.clamp_u32(s.errors[wire.Status.BAD_CRC]),
            watchdog_trips=cv.clamp_u32(s.link_losses),
            model_version=fw.model_version if fw else 0,
            stop_reason=self.stop_reason,
        )
        msg.header.stamp, msg.header.frame_id = self.get_clock().now().to_msg(), self.frame_id
        self.bridge_telemetry_pub.publish(msg)
        self._mirror(self.keys.bridge_telemetry, msg)
        if s.dropped != self.reported_drops:
            self.reported_drops = s.dropped
            self.get_logger().warning(f"link: {s.summary()}")
        self._summarize_refusals()

    def _summarize_refusals(self) -> None:
        """What was counted and not logged (refusals after the first of a cause, bad payloads):
        one line when it changed, at most every REFUSALS_LOG_PERIOD s."""
        refused = self.updates.refused()
        adapt = self.adapt_gate.refused()
        counts = (tuple(sorted(refused.items())), tuple(sorted(adapt.items())),
                  self.bad_payloads, self.callback_errors)
        now = time.monotonic()
        if counts == self._summarized or now - self._last_summary < REFUSALS_LOG_PERIOD:
            return
        self._summarized, self._last_summary = counts, now
        causes = ", ".join(f"{c} {n}" for c, n in sorted(refused.items())) or "none"
        adapt_causes = ", ".join(f"{c} {n}" for c, n in sorted(adapt.items())) or "none"
        self.get_logger().warning(
            f"so far: model updates refused: {causes}; adapt requests refused: {adapt_causes}; "
            f"bad zenoh payloads "
            f"{self.bad_payloads}; failed callbacks {self.callback_errors}")

    def _while_up(self, handler: Callable[[Any], None]) -> Callable[[Any], None]:
        """A link-thread callback that, once Ctrl-C or SIGTERM has shut the context down, drops
        what it would publish: the link thread can deliver one more frame between the shutdown
        and destroy_node stopping it, and publishing then raises (context invalid). While the
        context is up an error propagates as ever."""
        def call(item: Any) -> None:
            try:
                handler(item)
            except Exception:
                if self.context.ok():
                    raise
        return call

    def destroy_node(self) -> None:
        self.link.close()
        self.uploader.close()
        self.onboard.close()
        if self.zenoh is not None:
            self.zenoh.close()
        super().destroy_node()


def main(args=None) -> None:
    ri.spin_node(BridgeNode, args)


if __name__ == "__main__":
    main()
