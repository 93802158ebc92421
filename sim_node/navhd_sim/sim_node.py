"""sim_node: the simulated micro:bot on ROS 2, stepping at the sensor rate (times `time_scale`).

Publishes:
  range/<frame_id> (sensor_msgs/Range, sensor QoS)   each sonar, REP 117, if per_sensor_topics
  range_array (navhd_msgs/RangeArray, sensor QoS)    all sonars of one frame
  sensor_layout (navhd_msgs/SensorLayout, latched)
  odom (nav_msgs/Odometry)                           pose in the arena frame, body velocities
  transition (navhd_msgs/Transition, reliable deep)  (s, a, r, s', terminated, truncated) per step
  /tf, /tf_static (tf2_msgs/TFMessage)              odom -> base_link per frame; base_link ->
                                                     each sensor, latched (if publish_tf)
  markers/world, markers/chasers (MarkerArray)       arena, pillars, footprint (latched, at each
                                                     reset); chasers per frame (if publish_markers)
Subscribes:
  action (navhd_msgs/Action), cmd_vel (geometry_msgs/Twist): whichever came last drives the next
  step; none for `action_timeout` s of sim time and the robot stops, as the firmware's watchdog
  would.

Each tick: step the world with the command in force, publish the Transition, publish the new
frame (which the policy answers before the next tick), and reset when the episode ended.
"""

from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Range

from navhd.layout import load_layout
from navhd.ros import interface as ri
from navhd.ros import scene as rs
from navhd.ros.params import Param, declare
from navhd_msgs.msg import Action, RangeArray, SensorLayout, Transition
from navhd_sim.env import MicrobotEnv
from navhd_sim.profiles import PROFILES

PARAMS = (
    Param("profile", "nominal", "navhd_sim profile", choices=tuple(PROFILES)),
    Param("seed", 0, "seed of the first episode; the next ones follow from it", low=0),
    Param("time_scale", 1.0, "sim seconds per wall second", low=0.0, low_exclusive=True),
    Param("per_sensor_topics", True, "also publish each sensor on range/<frame_id>"),
    Param("layout_file", "", "YAML sensor layout; '' = the default eight sonars"),
    Param("action_timeout", 1.0, "sim s without a command before the robot stops", low=0.0),
    Param("max_episodes", 0, "stop stepping after this many episodes (0 = never)", low=0),
    Param("base_frame", "base_link", "frame of the robot", required=True),
    Param("odom_frame", "odom", "frame of the arena (its corner is the origin)", required=True),
    Param("publish_tf", True, "publish /tf (odom -> base_link) and /tf_static (the sensors)"),
    Param("publish_markers", True, "publish markers/world and markers/chasers"),
)


class SimNode(Node):
    def __init__(self) -> None:
        super().__init__("sim_node")
        p = declare(self, PARAMS)
        layout = load_layout(p["layout_file"]) if p["layout_file"] else None
        self.env = MicrobotEnv(p["profile"], layout=layout)
        self.layout = self.env.layout
        self.base_frame, self.odom_frame = p["base_frame"], p["odom_frame"]
        self.obs, _ = self.env.reset(seed=p["seed"])
        self.episode, self.max_episodes = 0, p["max_episodes"]
        self.command: tuple[int, tuple[float, float] | None] = (Action.STOP, None)
        self.command_age = math.inf  # s of sim time since the last command
        self.action_timeout = p["action_timeout"]
        self.dt = self.env.config.dt

        self.range_array_pub = self.create_publisher(RangeArray, ri.RANGE_ARRAY, ri.SENSOR_QOS)
        self.range_pubs = (
            [
                self.create_publisher(Range, ri.range_topic(f), ri.SENSOR_QOS)
                for f in self.layout.frame_ids
            ]
            if p["per_sensor_topics"]
            else []
        )
        self.range_msgs = [
            Range(
                radiation_type=Range.ULTRASOUND,
                field_of_view=s.fov,
                min_range=s.min_range,
                max_range=s.max_range,
            )
            for s in self.layout.sensors
        ]
        for msg, s in zip(self.range_msgs, self.layout.sensors, strict=True):
            msg.header.frame_id = s.frame_id
        self.odom_pub = self.create_publisher(Odometry, ri.ODOM, ri.STATUS_QOS)
        self.transition_pub = self.create_publisher(Transition, ri.TRANSITION, ri.TRANSITION_QOS)
        layout_pub = self.create_publisher(SensorLayout, ri.SENSOR_LAYOUT, ri.LATCHED_QOS)
        layout_pub.publish(
            ri.layout_to_msg(self.layout, self.get_clock().now().to_msg(), self.base_frame)
        )
        self.create_subscription(Action, ri.ACTION, self.on_action, ri.COMMAND_QOS)
        self._init_scene(p["publish_tf"], p["publish_markers"])
        self.create_subscription(Twist, ri.CMD_VEL, self.on_cmd_vel, ri.COMMAND_QOS)

        self.publish_frame()
        self.timer = self.create_timer(self.dt / p["time_scale"], self.on_tick)
        self.get_logger().info(
            f"profile {p['profile']}, {len(self.layout)} sensors, {1 / self.dt:.1f} Hz sim rate "
            f"x{p['time_scale']}, seed {p['seed']}"
        )

    def _init_scene(self, publish_tf: bool, publish_markers: bool) -> None:
        """TF and markers: the one-off messages now, per-step ones reused (a few us a step)."""
        self.tf_pub = self.world_pub = self.chaser_pub = None
        if publish_tf:
            self.tf_pub = self.create_publisher(rs.TFMessage, rs.TF, rs.TF_QOS)
            self.odom_tf = rs.TFMessage(transforms=[
                rs.transform(self.odom_frame, self.base_frame, 0.0, 0.0, 0.0, None)])
            static = self.create_publisher(rs.TFMessage, rs.TF_STATIC, rs.TF_STATIC_QOS)
            static.publish(rs.sensor_transforms(self.layout, self.base_frame,
                                                self.get_clock().now().to_msg()))
        if publish_markers:
            self.world_pub = self.create_publisher(rs.MarkerArray, rs.WORLD_MARKERS,
                                                   ri.LATCHED_QOS)
            self.chaser_pub = self.create_publisher(rs.MarkerArray, rs.CHASER_MARKERS,
                                                    ri.STATUS_QOS)
            cfg = self.env.config
            self.chaser_markers = rs.ChaserMarkers(cfg.num_chasers, cfg.chaser_radius,
                                                   self.odom_frame)
            self.publish_world()

    def publish_world(self) -> None:
        """markers/world for the episode that just began (pillars move at every reset)."""
        if self.world_pub is None:
            return
        cfg = self.env.config
        self.world_pub.publish(rs.world_markers(
            (cfg.arena_width, cfg.arena_height), cfg.walls, self.env.obstacles.tolist(),
            (cfg.robot_length, cfg.robot_width), self.odom_frame, self.base_frame,
            self.get_clock().now().to_msg()))

    # --- commands ---------------------------------------------------------------------------
    def on_action(self, msg: Action) -> None:
        if msg.action >= Action.NUM_ACTIONS:
            self.get_logger().warning(f"ignoring action {msg.action}", throttle_duration_sec=5.0)
            return
        self.command, self.command_age = (int(msg.action), None), 0.0

    def on_cmd_vel(self, msg: Twist) -> None:
        wheels = self.env.twist_to_wheels(msg.linear.x, msg.angular.z)
        if not all(math.isfinite(w) for w in wheels):
            self.get_logger().warning("ignoring a non-finite cmd_vel", throttle_duration_sec=5.0)
            return
        self.command, self.command_age = (self._nearest_action(wheels), wheels), 0.0

    def _nearest_action(self, wheels) -> int:
        table = np.asarray(self.env.config.action_wheels)
        return int(np.argmin(np.abs(table - np.asarray(wheels)).sum(axis=1)))

    # --- stepping ---------------------------------------------------------------------------
    def on_tick(self) -> None:
        if self.max_episodes and self.episode >= self.max_episodes:
            return
        action, wheels = self.command
        if self.command_age > self.action_timeout:
            action, wheels = Action.STOP, None
        self.command_age += self.dt
        state = self.obs
        if wheels is None:
            self.obs, reward, terminated, truncated, info = self.env.step(action)
        else:
            self.obs, reward, terminated, truncated, info = self.env.step_wheels(*wheels)
        now = self.get_clock().now().to_msg()
        t = Transition(
            state=state.tolist(),
            action=action,
            reward=reward,
            next_state=self.obs.tolist(),
            terminated=terminated,
            truncated=truncated,
            episode=self.episode,
            step=info["steps"] - 1,
        )
        t.header.stamp = now
        self.transition_pub.publish(t)
        if terminated or truncated:
            ending = ("collision" if info["collision"]
                      else "out of bounds" if info["out_of_bounds"] else "time limit")
            self.get_logger().info(
                f"episode {self.episode}: {info['steps']} steps, "
                f"{info['distance']:.2f} m, {ending}"
            )
            self.episode += 1
            self.obs, _ = self.env.reset()
            self.publish_world()
        self.publish_frame()

    def publish_frame(self) -> None:
        stamp = self.get_clock().now().to_msg()
        ranges = self.env.ranges_m
        frame = RangeArray(layout_version=self.layout.version, ranges=ranges.tolist())
        frame.header.stamp, frame.header.frame_id = stamp, self.base_frame
        self.range_array_pub.publish(frame)
        for pub, msg, r in zip(self.range_pubs, self.range_msgs, ranges, strict=False):
            msg.header.stamp, msg.range = stamp, float(r)
            pub.publish(msg)
        self.odom_pub.publish(self.odometry(stamp))
        x, y, theta = self.env.pose
        if self.tf_pub is not None:
            t = self.odom_tf.transforms[0]
            t.header.stamp = stamp
            t.transform.translation.x, t.transform.translation.y = x, y
            t.transform.rotation.z = math.sin(theta / 2)
            t.transform.rotation.w = math.cos(theta / 2)
            self.tf_pub.publish(self.odom_tf)
        if self.chaser_pub is not None and self.chaser_markers.msg.markers:
            self.chaser_pub.publish(self.chaser_markers.update(
                self.env.chaser_positions.tolist(), self.env.chaser_modes.tolist(), stamp))

    def odometry(self, stamp) -> Odometry:
        x, y, theta = self.env.pose
        v, omega = self.env.velocity
        odom = Odometry()
        odom.header.stamp, odom.header.frame_id = stamp, self.odom_frame
        odom.child_frame_id = self.base_frame
        odom.pose.pose.position.x, odom.pose.pose.position.y = x, y
        odom.pose.pose.orientation.z = math.sin(theta / 2.0)
        odom.pose.pose.orientation.w = math.cos(theta / 2.0)
        odom.twist.twist.linear.x, odom.twist.twist.angular.z = v, omega
        return odom


def main(args=None) -> None:
    ri.spin_node(SimNode, args)


if __name__ == "__main__":
    main()
