"""viz_node: the live view, a Foxglove WebSocket server fed from the robot's topics.

Subscribes (in its namespace, robot side: it needs no simulator, only what is on the topics):
  odom, sensor_layout, range_array, action, transition, markers/world, markers/chasers
Serves ws://<host>:<port> (default ws://127.0.0.1:8765) with the channels of
`navhd.foxglove_scene`: /scene, /tf, /action (scores, plot-able), /counters. Open it in Foxglove
(Open connection > Foxglove WebSocket) with the layout bringup/foxglove/navhd.json.
"""

from __future__ import annotations

import foxglove
from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
from rclpy.node import Node

from navhd import foxglove_scene as fs
from navhd.ros import interface as ri
from navhd.ros.params import Param, declare
from navhd.ros.scene_feed import SceneFeed, stamp_ns
from navhd.scene import SceneState
from navhd_msgs.msg import Action, Transition

PARAMS = (
    Param("host", "127.0.0.1", "address the WebSocket server listens on"),
    Param("port", 8765, "its TCP port (0 = any free one, logged)", low=0, high=65535),
    Param("rate", 20.0, "Hz at which the scene is sent while it changes", low=0.0,
          low_exclusive=True),
)


class VizNode(Node):
    def __init__(self) -> None:
        super().__init__("viz_node")
        p = declare(self, PARAMS)
        self.scene = SceneState()
        self.changed = False
        try:
            self.server = foxglove.start_server(name="navhd", host=p["host"], port=p["port"])
        except Exception as exc:  # the SDK raises its own RuntimeError kinds
            raise ValueError(f"cannot serve ws://{p['host']}:{p['port']}: {exc}") from exc
        self.scene_channel = SceneUpdateChannel("/scene")
        self.tf_channel = FrameTransformsChannel("/tf")
        self.action_channel = foxglove.Channel("/action", schema=fs.ACTION_SCHEMA)
        self.counters_channel = foxglove.Channel("/counters", schema=fs.COUNTERS_SCHEMA)
        self.feed = SceneFeed(self, self.scene, on_change=self.on_change,
                              on_transition=self.on_transition, on_bad_layout=self.on_bad_layout)
        self.create_subscription(Action, ri.ACTION, self.on_action, ri.COMMAND_QOS)
        self.create_timer(1.0 / p["rate"], self.send_scene)
        self.url = f"ws://{p['host']}:{self.server.port}"
        self.get_logger().info(
            f"live view at {self.url}: in Foxglove, Open connection > Foxglove WebSocket > "
            f"{self.url}; layout bringup/foxglove/navhd.json")

    # --- topics -> the scene (SceneFeed) and the action channel ---------------------------
    def on_action(self, msg: Action) -> None:
        if msg.action >= Action.NUM_ACTIONS:
            return
        self.scene.action, self.scene.scores = int(msg.action), [float(s) for s in msg.scores]
        self.action_channel.log(fs.action_record(self.scene, msg.source, msg.reason),
                                log_time=stamp_ns(msg.header))

    def on_transition(self, msg: Transition) -> None:
        self.counters_channel.log(self.scene.counters.to_dict(), log_time=stamp_ns(msg.header))

    def on_change(self) -> None:
        self.changed = True

    def on_bad_layout(self, exc: ValueError) -> None:
        self.get_logger().warning(f"ignoring a bad sensor_layout: {exc}")

    # --- the scene -> Foxglove ----------------------------------------------------------------
    def send_scene(self) -> None:
        if not self.changed:
            return
        self.changed = False
        now = self.get_clock().now().nanoseconds
        self.scene_channel.log(fs.scene_update(self.scene, now), log_time=now)
        self.tf_channel.log(fs.frame_transforms(self.scene), log_time=now)

    def destroy_node(self) -> None:
        self.server.stop()
        super().destroy_node()


def main(args=None) -> None:
    ri.spin_node(VizNode, args)


if __name__ == "__main__":
    main()
