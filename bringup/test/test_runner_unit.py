"""The runner's pure parts: overrides, command lines, scenario files, the stop's escalation."""

import io
import threading

import pytest
import yaml
from navhd_bringup.runner import Runner, config_path, parse_overrides, ros_value
from navhd_bringup.scenarios import SCENARIOS


def test_parse_overrides_types_values_as_yaml():
    out = parse_overrides(["policy_node.model=a.pt", "sim_node.time_scale=4", "x.flag=true"])
    assert out == {
        "policy_node": {"model": "a.pt"},
        "sim_node": {"time_scale": 4},
        "x": {"flag": True},
    }


@pytest.mark.parametrize("bad", ["nodot=1", "node.param", ".p=1", "n.=1"])
def test_parse_overrides_rejects_malformed(bad):
    with pytest.raises(ValueError):
        parse_overrides([bad])


def test_ros_value_round_trips_through_yaml():
    for value in [1, 2.5, "text", True, ["a", "b"], []]:
        assert yaml.safe_load(ros_value(value)) == value


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_every_scenario_has_parameters_for_each_node(scenario):
    doc = yaml.safe_load(config_path(scenario).read_text())
    for spec in SCENARIOS[scenario]:
        assert "ros__parameters" in doc[f"/**/{spec.name}"], spec.name


def test_command_line_is_what_ros2_run_would_start():
    runner = Runner("sim_policy", "/robot7", {"policy_node": {"model": "m.pt", "epsilon": 0.2}})
    cmd = runner.command(SCENARIOS["sim_policy"][1])
    assert cmd[0].endswith("/lib/navhd/policy_node")
    assert cmd[1:5] == ["--ros-args", "-r", "__ns:=/robot7", "-r"]
    assert "--params-file" in cmd and "model:=m.pt" in cmd and "epsilon:=0.2" in cmd


def test_integer_overrides_of_double_parameters_become_doubles():
    runner = Runner("sim_policy", overrides={"sim_node": {"time_scale": 5, "seed": 3}})
    cmd = runner.command(SCENARIOS["sim_policy"][0])
    assert "time_scale:=5.0" in cmd and "seed:=3" in cmd


def test_unknown_scenario_and_override_node_are_refused():
    with pytest.raises(KeyError):
        Runner("nope")
    with pytest.raises(KeyError, match="learner_node"):
        Runner("sim_policy", overrides={"learner_node": {"a": 1}}).start()


STUBBORN = ("import signal\n"
            "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
            "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
            "print('ready', flush=True)\n"
            "while True:\n"
            "    signal.pause()  # only SIGKILL ends it\n")


class ReadyLog(io.StringIO):
    """The runner's output, with an event set once `want` nodes have printed "ready"."""

    def __init__(self, want: int) -> None:
        super().__init__()
        self.want, self.seen, self.all_ready = want, 0, threading.Event()

    def write(self, text: str) -> int:
        self.seen += sum(line.endswith("] ready") for line in text.splitlines())
        if self.seen >= self.want:
            self.all_ready.set()
        return super().write(text)


def test_stop_escalates_to_sigkill_and_says_what_each_survivor_was_doing(monkeypatch):
    """A node that ignores SIGINT and SIGTERM (a hang in its shutdown) is SIGKILLed and reaped;
    the log names it at each step with its threads' kernel states, and the total stop time."""
    import signal
    import sys

    from navhd_bringup import runner as runner_mod

    monkeypatch.setattr(runner_mod, "ESCALATION", ((signal.SIGTERM, 0.5), (signal.SIGKILL, 15.0)))
    out = ReadyLog(want=len(SCENARIOS["sim_policy"]))
    runner = Runner("sim_policy", out=out, insecure=True, grace=0.5)
    monkeypatch.setattr(runner, "command", lambda spec: [sys.executable, "-c", STUBBORN])
    runner.start()
    try:
        assert out.all_ready.wait(60), out.getvalue()  # the handlers are in place: stop now
    finally:
        runner.stop()
    log = out.getvalue()
    assert [n.returncode for n in runner.nodes] == [-signal.SIGKILL] * len(runner.nodes), log
    for n in runner.nodes:
        assert f"{n.spec.name} still running, sending SIGTERM: 1 threads" in log, log
        assert f"{n.spec.name} still running, sending SIGKILL: 1 threads" in log, log
        assert f"{n.process.pid}(python" in log, log  # each thread named
        assert f"{n.spec.name} exited with -9" in log
    assert "not reaped" not in log and "stopped in " in log
