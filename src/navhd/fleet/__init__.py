"""Many actors, one learner, over zenoh (docs/FLEET.md): the ROS-free transport.

- `keys`: the fleet's key expressions (`navhd/<actor>/transition`, `navhd/fleet/model_update`);
- `codec`: Transitions and ModelUpdates as CDR bytes, through rosbags and the navhd_msgs
  definitions (`navhd.ros_types`), the same bytes rclpy would put on the wire;
- `inbox`: the learner's bounded, drop-oldest queue of Transitions, with loss, overflow and
  rejoin counters per actor;
- `session`: opening the zenoh session (client of a router by default), a non-blocking put;
- `learner`: the learner process (`python -m navhd.fleet.learner`).

The actor process needs the simulator, so it lives above the core (`navhd_bringup.fleet`).
"""
