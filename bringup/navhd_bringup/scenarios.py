"""The scenarios: which nodes each one starts. Shared by the launch files and `navhd bringup`.

Parameters live in `config/<scenario>.yaml` (the ROS 2 parameter-file format, one section per
node), so `ros2 launch` and the runner start the same nodes with the same values.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class NodeSpec:
    package: str
    executable: str
    name: str
    required: bool = True  # the scenario stops when a required node exits


SIM = NodeSpec("navhd_sim", "sim_node", "sim_node")
POLICY = NodeSpec("navhd", "policy_node", "policy_node")
LEARNER = NodeSpec("navhd", "learner_node", "learner_node")
BRIDGE = NodeSpec("navhd", "bridge_node", "bridge_node")
RECORDER = NodeSpec("navhd", "recorder_node", "recorder_node")
DEMONSTRATOR = NodeSpec("navhd", "demonstrator_node", "demonstrator_node")
TELEOP = NodeSpec("navhd", "teleop_node", "teleop_node")
# the live view (Foxglove WebSocket): added by --viz; optional, a busy port stops only the view
VIZ = NodeSpec("navhd", "viz_node", "viz_node", required=False)
VIZ_PORT = 8765


def viz_url(port: int = VIZ_PORT) -> str:
    return f"ws://127.0.0.1:{port}"

SCENARIOS: dict[str, tuple[NodeSpec, ...]] = {
    "sim": (SIM,),  # drive it yourself: teleop_node, or your own policy
    "sim_policy": (SIM, POLICY),
    "sim_policy_learner": (SIM, POLICY, LEARNER),
    "sim_demonstrator": (SIM, DEMONSTRATOR),
    "robot_bridge": (BRIDGE, POLICY),
}
