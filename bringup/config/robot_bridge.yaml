# The physical micro:bot. bridge_node mirrors the firmware's serial stream onto ROS and zenoh, and
# policy_node runs a model on the mirrored frames beside it. Who drives the motors is `drive`:
#   onboard (default): the firmware's own NavHD model; policy_node only advises (Action.source
#                      tells the two apart) and the host's model can be sent down (`navhd export`)
#   host:              policy_node's Actions (or teleop_node's, started beside it) are forwarded
#                      and obeyed, each for 500 ms; silence or a malformed one stops the motors
#   navhd bringup robot_bridge --set bridge_node.drive=host
/**/bridge_node:
  ros__parameters:
    port: /dev/ttyACM0        # or socket://127.0.0.1:PORT for the firmware under QEMU
    baud: 115200
    mode: mirror              # mirror: the robot's sonars | host_driven: frames from range_array
    drive: onboard            # onboard: the firmware's model drives | host: Actions on `action`
    # The sonars (published latched, names range/<frame_id>, numbers the firmware's frames, which
    # carry layout_version 0). Without it policy_node refuses every mirrored frame as malformed.
    layout_file: bringup/config/microbot_layout.yaml
    zenoh_mode: peer          # peer | client | router | off
    zenoh_connect: []
    zenoh_listen: []          # none: tcp/127.0.0.1:0, this host only (zenoh's own: every interface)
    zenoh_multicast_scouting: false
    # The secured link instead: bridge.json5 from `navhd keys zenoh` (TLS client of the router,
    # with the bridge's certificate and password); it replaces the four zenoh_* keys above.
    zenoh_config: ''
    # Whose signed model updates go to the firmware. Left empty here on purpose: `navhd bringup`
    # gives the workspace's public key (.navhd/keys/navhd_signing.pub) unless --insecure, which
    # sets allow_unsigned_models instead. Empty and no switch: updates refused (hot swap off).
    trusted_keys: []
    allow_unsigned_models: false
    # On-board learning from the start (docs/BRIDGE.md): off | imitation (teleop_node's or
    # demonstrator_node's COMMANDED Actions are labels) | reinforce (the on-board reward) |
    # imitation+reinforce; `--set bridge_node.adapt=imitation`. While running, only a request
    # signed by one of trusted_keys changes it (`navhd adapt off|rollback|read --out DIR`).
    adapt: off
    adapt_rate: 16            # step gain 0..255
    adapt_max_step: 2         # 1..8 int8 units per dimension per update
    adapt_close_mm: 160       # a valid range under this is too close (reward -100)
    adapt_rollback_below: -5120  # running reward (Q8) under this rolls C back by itself
/**/policy_node:
  ros__parameters:
    model: models/navhd_dqn/model.pt
    timeout: 0.5
    max_unknown: 2
    epsilon: 0.0
    input: range_array
