# sim_node + policy_node + learner_node: online Double DQN, actor-learner style. The policy explores
# (epsilon), the learner replays the sim's Transitions and publishes a ModelUpdate every
# `publish_every` updates, which the policy hot-swaps.
/**/sim_node:
  ros__parameters:
    profile: nominal
    seed: 0
    time_scale: 4.0
    per_sensor_topics: false
    layout_file: ""
    action_timeout: 1.0
/**/policy_node:
  ros__parameters:
    model: models/navhd_dqn/model.pt
    timeout: 0.5
    max_unknown: 2
    epsilon: 0.1
    input: range_array
/**/learner_node:
  ros__parameters:
    model: models/navhd_dqn/model.pt   # starting point; "" = a fresh model
    out: runs/online                   # checkpoints (resumes from here after a crash)
    publish_every: 200                 # gradient updates between ModelUpdates
    learning_starts: 256               # transitions in the replay before the first update
    updates_per_transition: 1.0
    bags: []                           # rosbag2 files of Transitions to replay first
    seed: 0
