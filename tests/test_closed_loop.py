"""sim_node and policy_node close the loop over DDS: the robot moves, and the shipped NavHD
policy collides less than a random one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

SHIPPED = Path(__file__).resolve().parents[1] / "models" / "navhd_dqn" / "model.pt"
STEPS = 800  # sim steps (160 sim seconds) per policy: random collides ~10 times


def run_loop(policy_params: dict, seed: int) -> tuple[list, list]:
    """STEPS transitions (and the odometry beside them) driven by the policy: counted from the
    policy's first decision, since the sim steps with STOP while policy_node still imports torch
    (seconds idle, most of a run's 16 s on a loaded machine)."""
    from nav_msgs.msg import Odometry
    from rosgraph import listener, nodes

    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action, Transition

    decided = (Action.REASON_GREEDY, Action.REASON_EXPLORE)

    def driven(lst, topic: str) -> list:
        """`topic`'s messages received after the policy's first decision (not a fail-safe)."""
        first = next((t for t, a in lst.timed(ri.ACTION)
                      if a.source == Action.SOURCE_POLICY and a.reason in decided), None)
        return [] if first is None else [m for t, m in lst.timed(topic) if t > first]

    sim = ("navhd_sim", "sim_node", {"time_scale": 10.0, "seed": seed, "per_sensor_topics": False})
    with listener() as lst:
        lst.subscribe(Action, ri.ACTION, ri.COMMAND_QOS)
        lst.subscribe(Transition, ri.TRANSITION, ri.TRANSITION_QOS)
        lst.subscribe(Odometry, ri.ODOM, ri.STATUS_QOS)
        with nodes(sim, ("navhd", "policy_node", policy_params)) as procs:
            lst.wait_for(
                lambda: len(driven(lst, ri.TRANSITION)) >= STEPS,
                180,
                f"{STEPS} transitions after the policy's first decision",
                procs,
            )
        return driven(lst, ri.TRANSITION)[:STEPS], driven(lst, ri.ODOM)


def test_trained_policy_moves_the_robot_and_collides_less_than_random(untrained_checkpoint):
    assert SHIPPED.exists(), f"the shipped policy {SHIPPED} is missing (see README)"
    trained, odom = run_loop({"model": str(SHIPPED)}, seed=11)
    random, _ = run_loop({"model": str(untrained_checkpoint), "epsilon": 1.0}, seed=11)

    xy = np.array([(o.pose.pose.position.x, o.pose.pose.position.y) for o in odom])
    steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    travelled = steps[steps < 0.5].sum()  # larger jumps are resets between episodes
    assert travelled > 2.0, f"the robot moved only {travelled:.2f} m in {STEPS} steps"
    # The reward (alpha - 100 beta) pays for staying safe, not for moving, so STOP is a fair
    # choice when nothing is near; the policy must still drive a good part of the time.
    moving = sum(t.action != 0 for t in trained)
    assert moving > STEPS // 5, f"the policy chose STOP {STEPS - moving} of {STEPS} times"

    crashes = {
        name: sum(t.terminated for t in run)
        for name, run in (("trained", trained), ("random", random))
    }
    print("collisions in", STEPS, "steps:", crashes, f"travelled {travelled:.1f} m")
    assert crashes["random"] >= 3, crashes
    assert crashes["trained"] < crashes["random"] / 2, crashes
