# sim_node + demonstrator_node: the scripted driver produces imitation data (record it).
/**/sim_node:
  ros__parameters:
    profile: nominal
    seed: 0
    time_scale: 4.0
    per_sensor_topics: true
    layout_file: ""
    action_timeout: 1.0
/**/demonstrator_node:
  ros__parameters:
    danger: 0.4             # m; turn when anything ahead is nearer
    clear: 0.6              # m; end that turn once everything ahead is farther
    reach: 1.0              # m; readings nearer than this push the robot away
    steer_threshold: 0.2    # veer when the push from one side exceeds this
