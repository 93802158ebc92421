# sim_node + policy_node: the simulated micro:bot driven by a trained NavHD policy.
# ROS 2 parameter-file format; `/**/NAME` matches the node in any namespace (default /microbot).
/**/sim_node:
  ros__parameters:
    profile: nominal        # navhd_sim profile: nominal | field
    seed: 0
    time_scale: 1.0         # 1 = real time (5 Hz sensor rate); larger runs faster
    per_sensor_topics: true # also publish each sonar as sensor_msgs/Range on range/<frame_id>
    layout_file: ""         # YAML sensor layout (navhd.layout.save_layout); "" = default eight
    action_timeout: 1.0     # s without an Action or cmd_vel before the simulated robot stops
/**/policy_node:
  ros__parameters:
    model: models/navhd_dqn/model.pt
    timeout: 0.5            # s without a frame before the fail-safe STOP
    max_unknown: 2
    epsilon: 0.0
    input: range_array
