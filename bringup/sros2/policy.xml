<?xml version="1.0" encoding="UTF-8"?>
<!--
  SROS2 access policy of the NavHD graph (namespace /microbot), in the sros2 policy format that
  `ros2 security create_permission KEYSTORE ENCLAVE bringup/sros2/policy.xml` turns into each
  enclave's signed permissions.p7s. docs/SECURITY.md has the steps.

  What it enforces, with ROS_SECURITY_STRATEGY=Enforce on a Fast DDS built with -DSECURITY=ON:
  - only learner_node may publish model_update (a model changes what the robot does);
  - only policy_node, teleop_node and demonstrator_node may publish action / cmd_vel, and the
    bridge its firmware's actions (the robot's own decisions, mirrored);
  - only sim_node (simulation) or bridge_node (the robot) may publish the sensor topics and the
    sensor layout, so no other participant can feed the policy frames.
  Every enclave may read what it needs and nothing more. The PyPI wheels' Fast DDS has no
  security plugins, so this is not exercised on the CI machines (tests/test_sros2_policy.py
  checks the file and that Enforce fails closed there).
-->
<policy version="0.2.0">
  <enclaves>
    <enclave path="/microbot/sim_node">
      <profiles>
        <profile ns="/microbot" node="sim_node">
          <topics publish="ALLOW">
            <topic>range_array</topic>
            <topic>range/*</topic>
            <topic>sensor_layout</topic>
            <topic>odom</topic>
            <topic>transition</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>action</topic>
            <topic>cmd_vel</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/microbot/bridge_node">
      <profiles>
        <profile ns="/microbot" node="bridge_node">
          <topics publish="ALLOW">
            <topic>range_array</topic>
            <topic>range/*</topic>
            <topic>sensor_layout</topic>
            <topic>action</topic>
            <topic>telemetry</topic>
            <topic>bridge_node/telemetry</topic>
            <topic>bridge_node/hello</topic>
            <topic>adapt_reply</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>range_array</topic>
            <topic>sensor_layout</topic>
            <topic>model_update</topic>
            <!-- host drive mode obeys Actions; on-board learning takes COMMANDED ones as labels -->
            <topic>action</topic>
            <!-- signed on-board learning requests (navhd adapt); the bridge verifies each -->
            <topic>adapt_request</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/microbot/navhd_adapt">
      <profiles>
        <profile ns="/microbot" node="navhd_adapt">
          <topics publish="ALLOW">
            <topic>adapt_request</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>adapt_reply</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/microbot/policy_node">
      <profiles>
        <profile ns="/microbot" node="policy_node">
          <topics publish="ALLOW">
            <topic>action</topic>
            <topic>cmd_vel</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>range_array</topic>
            <topic>range/*</topic>
            <topic>sensor_layout</topic>
            <topic>model_update</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/microbot/learner_node">
      <profiles>
        <profile ns="/microbot" node="learner_node">
          <topics publish="ALLOW">
            <topic>model_update</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>transition</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/microbot/teleop_node">
      <profiles>
        <profile ns="/microbot" node="teleop_node">
          <topics publish="ALLOW">
            <topic>action</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/microbot/demonstrator_node">
      <profiles>
        <profile ns="/microbot" node="demonstrator_node">
          <topics publish="ALLOW">
            <topic>action</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>range_array</topic>
            <topic>sensor_layout</topic>
            <topic>transition</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/microbot/recorder_node">
      <profiles>
        <profile ns="/microbot" node="recorder_node">
          <topics subscribe="ALLOW">
            <topic>*</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
  </enclaves>
</policy>
