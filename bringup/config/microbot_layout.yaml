# The micro:bot's eight MB1010 sonars in the firmware's channel order (navhd.layout.default_layout,
# written by navhd.layout.save_layout). robot_bridge.yaml gives it to bridge_node, which publishes it
# latched and numbers the firmware's frames with its version: the firmware sends layout_version 0,
# which policy_node refuses as malformed (its checkpoint's layout is version 1).
version: 1
sensors:
- frame_id: sonar_front
  x: 0.0825
  y: 0.0
  yaw: 0.0
  fov: 0.6
  min_range: 0.15239999999999998
  max_range: 6.4516
- frame_id: sonar_left
  x: 0.0
  y: 0.075
  yaw: 1.5707963267948966
  fov: 0.6
  min_range: 0.15239999999999998
  max_range: 6.4516
- frame_id: sonar_rear
  x: -0.0825
  y: 0.0
  yaw: 3.141592653589793
  fov: 0.6
  min_range: 0.15239999999999998
  max_range: 6.4516
- frame_id: sonar_right
  x: 0.0
  y: -0.075
  yaw: -1.5707963267948966
  fov: 0.6
  min_range: 0.15239999999999998
  max_range: 6.4516
- frame_id: sonar_front_left
  x: 0.0825
  y: 0.075
  yaw: 0.7853981633974483
  fov: 0.6
  min_range: 0.15239999999999998
  max_range: 6.4516
- frame_id: sonar_rear_left
  x: -0.0825
  y: 0.075
  yaw: 2.356194490192345
  fov: 0.6
  min_range: 0.15239999999999998
  max_range: 6.4516
- frame_id: sonar_rear_right
  x: -0.0825
  y: -0.075
  yaw: -2.356194490192345
  fov: 0.6
  min_range: 0.15239999999999998
  max_range: 6.4516
- frame_id: sonar_front_right
  x: 0.0825
  y: -0.075
  yaw: -0.7853981633974483
  fov: 0.6
  min_range: 0.15239999999999998
  max_range: 6.4516
