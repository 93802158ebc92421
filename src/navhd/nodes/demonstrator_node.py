"""demonstrator_node: the scripted demonstrator drives, so its play can be recorded and imitated.

Subscribes:
  sensor_layout (navhd_msgs/SensorLayout, latched)   the sensors the rules read (required)
  range_array (navhd_msgs/RangeArray, sensor QoS)    each frame is answered with one Action
  transition (navhd_msgs/Transition, reliable)       an episode's end resets the rules' state
Publishes:
  action (navhd_msgs/Action, commands QoS)           source SOURCE_DEMONSTRATOR, reason
                                                     REASON_COMMANDED, the frame's stamp copied
                                                     (so a bag labels each frame exactly)

The driving itself is `navhd.demonstrator.ScriptedDemonstrator`; this node only adapts
messages. Frames that do not fit the layout (length, layout_version) are not answered and are
logged once per run of bad frames; frames before a layout arrived are counted and waited out.
"""
from __future__ import annotations

import numpy as np
from rclpy.node import Node

from navhd.demonstrator import ScriptedDemonstrator
from navhd.layout import SensorLayout as Layout
from navhd.ros import interface as ri
from navhd.ros.params import Param, declare
from navhd_msgs.msg import Action, RangeArray, SensorLayout, Transition

NAN_SCORES = [float("nan")] * Action.NUM_ACTIONS

# The ScriptedDemonstrator's rules, passed to it by name.
PARAMS = (
    Param("danger", 0.4, "m; turn when anything ahead is nearer", low=0.0, low_exclusive=True),
    Param("clear", 0.6, "m; end that turn once everything ahead is farther", low=0.0,
          low_exclusive=True),
    Param("reach", 1.0, "m; readings nearer than this push the robot away", low=0.0,
          low_exclusive=True),
    Param("steer_threshold", 0.2, "veer when the push from one side exceeds this", low=0.0),
)


class DemonstratorNode(Node):
    def __init__(self) -> None:
        super().__init__("demonstrator_node")
        self.rules = declare(self, PARAMS)
        self.layout: Layout | None = None
        self.demonstrator: ScriptedDemonstrator | None = None
        self.waiting_frames = 0
        self.bad_run = 0  # consecutive frames that did not fit the layout
        self.action_pub = self.create_publisher(Action, ri.ACTION, ri.COMMAND_QOS)
        self.create_subscription(SensorLayout, ri.SENSOR_LAYOUT, self.on_layout, ri.LATCHED_QOS)
        self.create_subscription(RangeArray, ri.RANGE_ARRAY, self.on_frame, ri.SENSOR_QOS)
        self.create_subscription(Transition, ri.TRANSITION, self.on_transition, ri.TRANSITION_QOS)
        self.get_logger().info(f"waiting for {ri.SENSOR_LAYOUT}; rules {self.rules}")

    def on_layout(self, msg: SensorLayout) -> None:
        try:
            layout = ri.layout_from_msg(msg)
            demonstrator = ScriptedDemonstrator(layout, **self.rules)
        except ValueError as err:
            self.get_logger().error(f"layout v{msg.version} refused: {err}")
            return
        self.layout, self.demonstrator = layout, demonstrator
        self.get_logger().info(f"driving with layout v{layout.version} ({len(layout)} sensors)")

    def on_frame(self, msg: RangeArray) -> None:
        if self.demonstrator is None:
            self.waiting_frames += 1
            return
        ranges = np.asarray(msg.ranges, dtype=np.float64)
        if len(ranges) != len(self.layout) or msg.layout_version != self.layout.version:
            if self.bad_run == 0:
                self.get_logger().warning(
                    f"frames of {len(ranges)} ranges, layout v{msg.layout_version}: the layout "
                    f"is v{self.layout.version} with {len(self.layout)} sensors; not answering")
            self.bad_run += 1
            return
        if self.bad_run:
            self.get_logger().info(f"frames fit again after {self.bad_run} bad ones")
            self.bad_run = 0
        action = Action(action=int(self.demonstrator.act(ranges, normalized=False)),
                        scores=NAN_SCORES, model_version=0,
                        source=Action.SOURCE_DEMONSTRATOR, reason=Action.REASON_COMMANDED)
        action.header = msg.header
        self.action_pub.publish(action)

    def on_transition(self, msg: Transition) -> None:
        if (msg.terminated or msg.truncated) and self.demonstrator is not None:
            self.demonstrator.reset()


def main(args=None) -> None:
    ri.spin_node(DemonstratorNode, args)


if __name__ == "__main__":
    main()
