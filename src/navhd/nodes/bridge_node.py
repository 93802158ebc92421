"""bridge_node: the firmware's serial stream on ROS 2 and zenoh, and commands back to it.

Firmware -> host (every frame also put on zenoh as CDR, keys in navhd.bridge.keys):
  action (navhd_msgs/Action)            the firmware's decisions (source FIRMWARE); a STOP of
                                        its own (reason STALE) while the link is down
  telemetry (navhd_msgs/Telemetry)      the firmware's, about once a second
  range_array (navhd_msgs/RangeArray)   mode "mirror": the firmware's sonar frames...
  range/<frame_id> (sensor_msgs/Range)  ...and each sensor, when a layout is known
  ~/telemetry (navhd_msgs/Telemetry)    the bridge's own link counters (host side)
  ~/hello (navhd_msgs/Hello, latched)   the firmware's latest Hello
  sensor_layout (latched)               mode "mirror" with a layout_file: that layout
Host -> firmware:
  model_update (navhd_msgs/ModelUpdate, latched)   FORMAT_FIXED_POINT blobs, sent as ModelChunks
  range_array (navhd_msgs/RangeArray, sensor QoS)  mode "host_driven": forwarded to the firmware,
                                                   which infers on them (hardware in the loop)
  zenoh navhd/<robot>/cmd/model_update, navhd/<robot>/cmd/range_array: the same, from zenoh

The link logic (handshake, silence, reconnect, chunking) is navhd.bridge; this is the adapter.
docs/BRIDGE.md describes the key space and the link protocol.
"""

from __future__ import annotations

import queue
import threading
import time

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Range

from navhd import wire
from navhd.bridge import (
    BridgeLink,
    CheckedBlob,
    KeySpace,
    LinkConfig,
    LinkDown,
    LinkEvents,
    LinkState,
    UpdateRefused,
    check_blob,
    robot_from_namespace,
)
from navhd.bridge import convert as cv
from navhd.bridge.zenoh_mirror import ZenohMirror, zenoh_config
from navhd.layout import SensorLayout as Layout
from navhd.layout import SensorSpec, load_layout
from navhd.ros import interface as ri
from navhd_msgs.msg import Action, Hello, ModelUpdate, RangeArray, SensorLayout, Telemetry

MODES = ("mirror", "host_driven")
STOP_PERIOD = 0.5  # s between fail-safe STOPs while the link is down


def _bytes(data) -> bytes:
    return data.tobytes() if hasattr(data, "tobytes") else bytes(data)


class BridgeNode(Node):
    def __init__(self) -> None:
        super().__init__("bridge_node")
        p = self._declare_parameters()
        self.mode = p["mode"]
        self.frame_id = p["base_frame"]
        self.layout = load_layout(p["layout_file"]) if p["layout_file"] else None
        expected = p["num_sensors"] or (len(self.layout) if self.layout else None)
        self.keys = KeySpace(p["robot"] or robot_from_namespace(self.get_namespace()))
        self.started = time.monotonic()
        self.fw_model_version = 0
        self.down_since: float | None = None
        self.last_stop = -float("inf")
        self.action_times: list[float] = []
        self.reported_drops = 0
        # The model the firmware should run: sent again when it comes back without it (a reboot
        # loses a model sent over the link), dropped when the firmware refuses it.
        self.desired: CheckedBlob | None = None
        self.updates: queue.Queue[CheckedBlob | None] = queue.Queue()
        self.update_attempts = p["update_attempts"]
        self._times_lock = threading.Lock()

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

        self.zenoh = None
        if p["zenoh_mode"] != "off":
            self.zenoh = ZenohMirror(
                zenoh_config(
                    p["zenoh_mode"],
                    p["zenoh_connect"],
                    p["zenoh_listen"],
                    p["zenoh_multicast_scouting"],
                )
            )
            self.zenoh.subscribe(self.keys.cmd_model_update, self.on_zenoh_model_update)
            self.zenoh.subscribe(self.keys.cmd_range_array, self.on_zenoh_range_array)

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
                on_up=self.on_link_up,
                on_down=self.on_link_down,
                on_hello=self.on_hello,
                on_range_array=self.on_fw_range_array,
                on_action=self.on_fw_action,
                on_telemetry=self.on_fw_telemetry,
            ),
            clock=lambda: cv.from_time(self.get_clock().now().to_msg()),
        )
        self.uploader = threading.Thread(
            target=self._upload_worker, name="bridge-upload", daemon=True
        )
        self.uploader.start()
        self.link.start()
        self.create_timer(p["telemetry_period"], self.on_report)
        self.create_timer(STOP_PERIOD / 2, self.on_failsafe)
        self.get_logger().info(
            f"bridging {p['port']} ({self.mode}) as robot '{self.keys.robot}', zenoh "
            f"{p['zenoh_mode']}"
            + "".join(f" {k} {p['zenoh_' + k]}" for k in ("connect", "listen") if p["zenoh_" + k])
            + f", expecting {expected or 'any number of'} sensors"
        )

    def _declare_parameters(self) -> dict:
        strings = ParameterType.PARAMETER_STRING_ARRAY
        specs = {
            "port": ("/dev/ttyACM0", "serial port: a device, a pty, or socket://HOST:PORT"),
            "baud": (115200, "serial baud rate (ignored by pty and socket ports)"),
            "mode": (
                "mirror",
                "'mirror': the firmware senses; 'host_driven': forward "
                "range_array to the firmware (hardware in the loop)",
            ),
            "robot": ("", "robot name in the zenoh keys navhd/<robot>/...; '' = the namespace"),
            "base_frame": ("base_link", "frame_id of the frames the bridge publishes"),
            "layout_file": ("", "YAML sensor layout (mirror mode: published, names range/*)"),
            "num_sensors": (0, "sensors the firmware's model must take; 0 = the layout's / any"),
            "silence_timeout": (2.5, "s without a firmware frame before the link counts as lost"),
            "handshake_timeout": (2.0, "s to wait for the firmware's Hello after opening"),
            "reconnect_max": (5.0, "s, longest wait between reconnect attempts"),
            "update_attempts": (3, "transfers of one model update before giving up"),
            "telemetry_period": (1.0, "s between the bridge's own Telemetry reports"),
            "zenoh_mode": ("peer", "peer | client | router | off"),
            "zenoh_connect": (strings, "zenoh endpoints to connect to, e.g. tcp/10.0.0.2:7447"),
            "zenoh_listen": (strings, "zenoh endpoints to listen on"),
            "zenoh_multicast_scouting": (True, "find zenoh peers by multicast (off in tests)"),
        }
        values = {}
        for name, (default, doc) in specs.items():
            if default is strings:
                self.declare_parameter(
                    name,
                    rclpy.Parameter.Type.STRING_ARRAY,
                    ParameterDescriptor(description=doc, type=strings),
                )
                try:
                    values[name] = list(self.get_parameter(name).value or [])
                except ParameterUninitializedException:  # typed, never set: none
                    values[name] = []
            else:
                # zenoh_mode: YAML reads a bare `off` as false; take that as "off" too.
                dynamic = name == "zenoh_mode"
                self.declare_parameter(
                    name, default, ParameterDescriptor(description=doc, dynamic_typing=dynamic)
                )
                values[name] = self.get_parameter(name).value
        if values["zenoh_mode"] is False:
            values["zenoh_mode"] = "off"
        if values["mode"] not in MODES:
            raise ValueError(f"parameter mode must be one of {MODES}, got {values['mode']!r}")
        if values["zenoh_mode"] not in ("peer", "client", "router", "off"):
            raise ValueError(
                f"parameter zenoh_mode must be peer, client, router or off, got "
                f"{values['zenoh_mode']!r}"
            )
        for name in ("silence_timeout", "handshake_timeout", "reconnect_max", "telemetry_period"):
            if not values[name] > 0:
                raise ValueError(f"parameter {name} must be > 0, got {values[name]}")
        return values

    def on_layout(self, msg: SensorLayout) -> None:
        try:
            layout = Layout(
                tuple(
                    SensorSpec(
                        s.frame_id, s.x, s.y, s.yaw, s.field_of_view, s.min_range, s.max_range
                    )
                    for s in msg.sensors
                ),
                version=msg.version,
            )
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
        want = self.desired
        if want is not None and hello.model_version != want.version:
            self.get_logger().warning(
                f"the firmware came back with model v{hello.model_version}: re-sending "
                f"v{want.version}"
            )
            self.updates.put(want)

    def on_link_down(self, down: LinkDown) -> None:
        if self.down_since is None:
            self.down_since = time.monotonic()
        verb = "refusing the firmware" if down.kind == "refused" else "link down"
        self.get_logger().error(f"{verb} ({down}); fail-safe STOP, reconnecting with backoff")
        self.on_failsafe()

    def on_hello(self, hello: wire.Hello) -> None:
        self.fw_model_version = hello.model_version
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
        self.fw_model_version = action.model_version
        msg = cv.action_to_ros(action, self.frame_id)
        self.action_pub.publish(msg)
        self._mirror(self.keys.action, msg)

    def on_fw_telemetry(self, telemetry: wire.Telemetry) -> None:
        msg = cv.telemetry_to_ros(telemetry, self.frame_id)
        self.telemetry_pub.publish(msg)
        self._mirror(self.keys.telemetry, msg)

    # --- host -> firmware -------------------------------------------------------------------
    def on_host_frame(self, msg: RangeArray) -> None:
        try:
            self.link.send(cv.range_array_from_ros(msg))
        except wire.WireError as exc:
            self.get_logger().error(
                f"cannot forward a range_array: {exc}", throttle_duration_sec=5.0
            )

    def on_zenoh_range_array(self, key: str, payload: bytes) -> None:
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
        self.submit_update(msg, "model_update")

    def on_zenoh_model_update(self, key: str, payload: bytes) -> None:
        msg = self._decode(key, payload, ModelUpdate)
        if msg is not None:
            self.submit_update(msg, key)

    def _decode(self, key: str, payload: bytes, msg_type):
        try:
            return deserialize_message(payload, msg_type)
        except Exception as exc:  # noqa: BLE001 (rclpy raises its own RMWError / others)
            self.get_logger().error(
                f"ignoring {len(payload)} bytes on {key}: not a CDR {msg_type.__name__} ({exc})"
            )
            return None

    def submit_update(self, msg: ModelUpdate, origin: str) -> None:
        v = msg.model_version
        if msg.format != ModelUpdate.FORMAT_FIXED_POINT:
            self.get_logger().info(
                f"model update v{v} from {origin} is format {msg.format}, "
                f"not FORMAT_FIXED_POINT: not for the firmware"
            )
            return
        fw = self.link.firmware
        sensors = (
            fw.num_sensors if fw and fw.num_sensors else None
        ) or self.link.config.expected_sensors
        try:
            checked = check_blob(v, _bytes(msg.data), msg.crc32, sensors)
        except UpdateRefused as exc:
            self.get_logger().error(f"refusing model update v{v} from {origin}: {exc}")
            return
        if fw is not None and fw.model_version == v:
            self.get_logger().info(f"model update v{v} from {origin}: the firmware runs it")
            self.desired = checked
            return
        self.get_logger().info(
            f"model update v{v} from {origin}: {len(checked.blob)} bytes "
            f"({checked.model.n}x{checked.model.d}), sending"
        )
        self.desired = checked
        self.updates.put(checked)

    def _upload_worker(self) -> None:
        while True:
            checked = self.updates.get()
            if checked is None:
                return
            while not self.updates.empty():  # only the newest pending model matters
                newer = self.updates.get()
                if newer is None:
                    return
                checked = newer
            fw = self.link.firmware
            if fw is not None and fw.model_version == checked.version:
                continue  # queued twice (an update and a relink): it is already running
            result = self.link.upload_model(
                checked.version, checked.blob, attempts=self.update_attempts
            )
            if result.ok:
                self.get_logger().info(
                    f"model v{checked.version} sent in {result.seconds:.2f} s "
                    f"({result.attempts} attempt(s)): {result.detail}"
                )
            elif result.refused:
                if self.desired is checked:
                    self.desired = None
                self.get_logger().error(
                    f"model v{checked.version} refused by the firmware after {result.attempts} "
                    f"attempt(s): {result.detail}"
                )
            else:
                self.get_logger().warning(
                    f"model v{checked.version} not sent ({result.detail}): sending it when the "
                    f"link is back"
                )

    # --- timers -----------------------------------------------------------------------------
    def on_failsafe(self) -> None:
        if self.down_since is None or self.link.state is LinkState.UP:
            return
        now = time.monotonic()
        if now - self.last_stop < STOP_PERIOD:
            return
        self.last_stop = now
        msg = cv.stop_action(self.get_clock().now().to_msg(), self.fw_model_version, self.frame_id)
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
        )
        msg.header.stamp, msg.header.frame_id = self.get_clock().now().to_msg(), self.frame_id
        self.bridge_telemetry_pub.publish(msg)
        self._mirror(self.keys.bridge_telemetry, msg)
        if s.dropped != self.reported_drops:
            self.reported_drops = s.dropped
            self.get_logger().warning(f"link: {s.summary()}")

    def destroy_node(self) -> None:
        self.link.close()
        self.updates.put(None)
        self.uploader.join(2)
        if self.zenoh is not None:
            self.zenoh.close()
        super().destroy_node()


def main(args=None) -> None:
    ri.spin_node(BridgeNode, args)


if __name__ == "__main__":
    main()
