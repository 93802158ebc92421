"""The shipped SROS2 policy (bringup/sros2/policy.xml) and what SROS2 does on these machines.

The PyPI wheels' Fast DDS is built without the DDS Security plugins, so the policy cannot be
enforced here: these tests check the policy says what docs/SECURITY.md claims, and that a node
asked to enforce security with this build refuses to start instead of running unsecured.
"""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

POLICY = Path(__file__).resolve().parents[1] / "bringup" / "sros2" / "policy.xml"


def grants() -> dict[str, dict[str, set[str]]]:
    """node -> {"publish": topics, "subscribe": topics}."""
    out: dict[str, dict[str, set[str]]] = {}
    for profile in ET.parse(POLICY).getroot().iter("profile"):
        rules = out.setdefault(profile.get("node"), {"publish": set(), "subscribe": set()})
        for topics in profile.iter("topics"):
            for verb in ("publish", "subscribe"):
                if topics.get(verb) == "ALLOW":
                    rules[verb].update(t.text for t in topics.iter("topic"))
    return out


def publishers_of(topic: str) -> set[str]:
    return {node for node, rules in grants().items() if topic in rules["publish"]}


def test_only_the_learner_may_publish_models():
    assert publishers_of("model_update") == {"learner_node"}


def test_only_deciders_may_command_the_motors():
    assert publishers_of("action") == {"policy_node", "teleop_node", "demonstrator_node",
                                       "bridge_node"}
    assert publishers_of("cmd_vel") == {"policy_node"}


def test_only_the_sensor_sources_may_publish_frames_and_layouts():
    for topic in ("range_array", "range/*", "sensor_layout"):
        assert publishers_of(topic) == {"sim_node", "bridge_node"}, topic


def test_every_node_of_the_stack_has_an_enclave():
    assert set(grants()) == {"sim_node", "bridge_node", "policy_node", "learner_node",
                             "teleop_node", "demonstrator_node", "recorder_node",
                             "navhd_adapt"}


def test_only_the_adapt_cli_may_ask_for_on_board_learning_and_only_the_bridge_answers():
    assert publishers_of("adapt_request") == {"navhd_adapt"}
    assert publishers_of("adapt_reply") == {"bridge_node"}


@pytest.mark.ros
def test_enforced_security_fails_closed_with_the_wheels_fast_dds(tmp_path):
    enclave = tmp_path / "keystore" / "enclaves" / "microbot" / "policy_node"
    enclave.mkdir(parents=True)
    for name in ("identity_ca.cert.pem", "cert.pem", "key.pem", "permissions_ca.cert.pem",
                 "governance.p7s", "permissions.p7s"):
        (enclave / name).write_text("")
    env = {**os.environ, "ROS_SECURITY_ENABLE": "true", "ROS_SECURITY_STRATEGY": "Enforce",
           "ROS_SECURITY_KEYSTORE": str(tmp_path / "keystore")}
    code = ("import rclpy; rclpy.init(args=['--ros-args', '--enclave', "
            "'/microbot/policy_node']); from rclpy.node import Node; Node('policy_node')")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode != 0, "a node started unsecured under ROS_SECURITY_STRATEGY=Enforce"
    assert "doesn't have the security libraries" in out.stderr, out.stderr[-2000:]
