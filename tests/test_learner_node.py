"""learner_node learns from a live sim and the policy node hot-swaps what it publishes."""

from __future__ import annotations

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_live_transitions_become_a_model_the_policy_runs(untrained_checkpoint, tmp_path):
    from rosgraph import listener, nodes

    from navhd.checkpoint import load_checkpoint
    from navhd.ros import interface as ri
    from navhd.security.signing import Signer, generate_keypair, write_signature
    from navhd_msgs.msg import Action, ModelUpdate, Transition

    out = tmp_path / "learner"
    # signed end to end, as the runner sets it up: the learner signs, the policy trusts the key
    key, pub = generate_keypair(tmp_path / "keys")
    start = tmp_path / "start.pt"
    start.write_bytes(untrained_checkpoint.read_bytes())
    write_signature(start, Signer.from_file(key), 1, ModelUpdate.FORMAT_CHECKPOINT)
    sim = ("navhd_sim", "sim_node", {"time_scale": 10.0, "seed": 3, "per_sensor_topics": False})
    policy = (
        "navhd",
        "policy_node",
        {"model": str(start), "epsilon": 0.5, "timeout": 1.0, "trusted_keys": [str(pub)]},
    )
    learner = (
        "navhd",
        "learner_node",
        {
            "model": str(untrained_checkpoint),
            "out": str(out),
            "publish_every": 20,
            "learning_starts": 64,
            "signing_key": str(key),
        },
    )
    with listener() as lst:
        lst.subscribe(Action, ri.ACTION, ri.COMMAND_QOS)
        lst.subscribe(Transition, ri.TRANSITION, ri.TRANSITION_QOS)
        lst.subscribe(ModelUpdate, ri.MODEL_UPDATE, ri.LATCHED_QOS)
        with nodes(sim, policy, learner) as procs:
            lst.wait_for(
                lambda: any(a.model_version >= 2 for a in lst.messages(ri.ACTION)),
                90,
                "an Action from a learner-made model (v2+)",
                procs,
            )
            updates = lst.messages(ri.MODEL_UPDATE)
            assert updates and updates[0].model_version >= 2
            # logged before its first v2 action, but the line can reach our pipe after it
            lst.wait_for(lambda: "hot-swapped to model v2" in procs[1].output, 10,
                         "policy_node's hot-swap line", procs)
            # the learner's replay, not this listener's count, shows that learning_starts (64)
            # transitions came first: a listener whose discovery of sim_node finished late
            # (CI saw 11) misses the early ones, which the learner had
            assert lst.messages(ri.TRANSITION)
            # epsilon explores: every moving action shows up in the transitions. Waited for,
            # not read at this moment: on a loaded machine many early transitions are the
            # fail-safe's STOPs, so the first few dozen can miss one action.
            lst.wait_for(lambda: {t.action for t in lst.messages(ri.TRANSITION)} >= {1, 2, 3},
                         60, "transitions of actions 1, 2 and 3", procs)
            # the learner's checkpoint is on disk, atomically written, with its version
            ckpt = load_checkpoint(out / "model.pt")
            assert ckpt.extra["model_version"] >= 2 and ckpt.trainer_state["updates"] >= 20
            assert ckpt.trainer_state["replay"]["size"] >= 64
        # a restarted learner resumes from its last checkpoint instead of starting over
        last = load_checkpoint(out / "model.pt")
        with nodes(("navhd", "learner_node", {"out": str(out), "publish_every": 20})) as (again,):
            lst.wait_for(lambda: "resumed" in again.output, 60, "the resume message", [again])
            version, replay = last.extra["model_version"], last.trainer_state["replay"]["size"]
            assert f"at v{version}, {replay} transitions in replay" in again.output, again.output
