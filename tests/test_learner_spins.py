"""learner_node learns off its executor: while it replays a bag or fits imitation it is already in
the ROS graph and answers (a parameter service, a subscription); the DQN learner's ModelUpdate
comes after.

The learner runs in its own process over DDS (tests/helpers/rosgraph.py); every wait ends on a
condition: a log line, a node in the graph, a service answer, a message.
"""

from __future__ import annotations

import threading
import time

import pytest
from test_learner_bags import demonstration_bag, drive_demonstrator, transition_bag

pytestmark = [pytest.mark.ros, pytest.mark.slow]
# s for a node process to import torch and start: seconds idle, half a minute on a loaded CI box
STARTUP = 180


def in_graph(lst, name: str) -> bool:
    from rosgraph import NAMESPACE

    return (name, NAMESPACE) in lst.node.get_node_names_and_namespaces()


def ask_parameter(lst, name: str, timeout: float = 30.0):
    """Ask learner_node's get_parameters service for `name`: (when it answered, the value)."""
    from rcl_interfaces.srv import GetParameters
    from rosgraph import NAMESPACE

    client = lst.node.create_client(GetParameters, f"{NAMESPACE}/learner_node/get_parameters")
    assert client.wait_for_service(timeout_sec=timeout), "no get_parameters service"
    answered = threading.Event()
    future = client.call_async(GetParameters.Request(names=[name]))
    future.add_done_callback(lambda _f: answered.set())
    assert answered.wait(timeout), f"get_parameters({name}) unanswered"
    return time.monotonic(), future.result().values[0]


def test_the_learner_answers_while_it_fits_imitation(tmp_path):
    from rosgraph import listener, nodes

    from navhd.ros import interface as ri
    from navhd_msgs.msg import ModelUpdate

    # A fit that cannot end on its own while the test runs (100,000 epochs, no early stop: hours),
    # so "it answered while fitting" does not hang on how fast this machine fits; the fit going on
    # after the answer is seen as a progress line printed after it. The publish at the end of a
    # fit is test_learner_bags' imitation test.
    layout, rows = drive_demonstrator(200, seed=1)
    bag = demonstration_bag(tmp_path / "demo", "mcap", layout, rows)
    params = {"algo": "imitation", "bags": [str(bag)], "out": str(tmp_path / "run"),
              "max_epochs": 100_000, "patience": 100_000}
    with listener() as lst:
        lst.subscribe(ModelUpdate, ri.MODEL_UPDATE, ri.LATCHED_QOS)
        with nodes(("navhd", "learner_node", params)) as procs:
            lst.wait_for(lambda: "fitting navhd" in procs[0].output, STARTUP, "the fit to start",
                         procs)
            lst.wait_for(lambda: in_graph(lst, "learner_node"), 30, "learner_node in the graph",
                         procs)
            _answered_at, algo = ask_parameter(lst, "algo")
            lines_at_answer = procs[0].output.count("fit epoch ")
            assert algo.string_value == "imitation"
            lst.wait_for(lambda: procs[0].output.count("fit epoch ") > lines_at_answer, 60,
                         "a progress line after the answer", procs)
            assert "fit epoch" in procs[0].output and "/100000: validation accuracy" in \
                procs[0].output
            assert not lst.messages(ri.MODEL_UPDATE) and "fitted in" not in procs[0].output
        # stopped mid-fit: it ends between epochs and writes no half-fitted model
        assert not (tmp_path / "run" / "model.pt").exists()


def test_the_learner_takes_live_transitions_while_it_learns_a_bag_and_publishes_after(tmp_path):
    from rosgraph import listener, nodes

    from navhd.checkpoint import load_checkpoint
    from navhd.ros import interface as ri
    from navhd_msgs.msg import ModelUpdate, Transition

    _layout, rows = drive_demonstrator(400)
    bag = transition_bag(tmp_path / "transitions", "mcap", rows)
    out = tmp_path / "run"
    # One update per 0.1 s step: the first model is due 150 updates = at least 15 s after the
    # replay, however fast the machine; everything before the ModelUpdate wait fits in that.
    params = {
        "bags": [str(bag)],
        "out": str(out),
        "publish_every": 150,
        "learning_starts": 64,
        "max_updates_per_tick": 1,
        "tick": 0.1,
    }
    with listener() as lst:
        lst.subscribe(ModelUpdate, ri.MODEL_UPDATE, ri.LATCHED_QOS)
        live = lst.publisher(Transition, ri.TRANSITION, ri.TRANSITION_QOS)
        with nodes(("navhd", "learner_node", params)) as procs:
            lst.wait_for(lambda: "replaying 400 transitions" in procs[0].output, STARTUP,
                         "the bag replay", procs)
            answered_at, every = ask_parameter(lst, "publish_every")
            assert every.integer_value == 150
            lst.wait_for(lambda: live.get_subscription_count() > 0, 30,
                         "the learner's transition subscription", procs)
            state = [0.5] * 8
            for i in range(10):
                live.publish(Transition(state=state, action=i % 4, reward=1.0,
                                        next_state=state, episode=1, step=i))
            assert not lst.messages(ri.MODEL_UPDATE), "v1 came before the node answered"
            lst.wait_for(lambda: lst.messages(ri.MODEL_UPDATE), 120, "the ModelUpdate", procs)
            ((received_at, update),) = lst.timed(ri.MODEL_UPDATE)
            assert answered_at < received_at and update.model_version == 1
            ckpt = load_checkpoint(out / "model.pt")
            assert ckpt.extra["model_version"] == 1
            assert ckpt.trainer_state["replay"]["size"] == 410  # the bag's 400 and the live 10
