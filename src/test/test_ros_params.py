"""navhd.ros.params: typed node parameters, checked once, with one clear error per bad value."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from navhd.ros.params import Param, ParameterError, declare

RATE = Param("rate", 10.0, "Hz", low=0.0, low_exclusive=True)
RETRIES = Param("retries", 3, "attempts", low=0, high=10)
MODE = Param("mode", "mirror", "how", choices=("mirror", "host_driven"))
MODEL = Param("model", "", "checkpoint path", required=True)
BAGS = Param("bags", (), "bag files")
TOPICS = Param("topics", ("range_array", "action"), "topics", required=True)
GAINS = Param("gains", (1.0, 2.0), "per-wheel gains", item=float, low=0.0)
VERBOSE = Param("verbose", False, "log more")
PARAMS = (RATE, RETRIES, MODE, MODEL, BAGS, TOPICS, GAINS, VERBOSE)


# --- Param.check, without ROS -------------------------------------------------------------------
@pytest.mark.parametrize(
    ("param", "given", "expected"),
    [
        (RATE, None, 10.0),  # unset: the default
        (RATE, 2, 2.0),  # YAML `rate: 2` for a float
        (RATE, 0.5, 0.5),
        (RETRIES, 0, 0),  # inclusive bounds
        (RETRIES, 10, 10),
        (MODE, "host_driven", "host_driven"),
        (BAGS, None, []),  # a YAML `[]` reaches rclpy untyped: the typed default
        (BAGS, [], []),
        (BAGS, ["a.mcap", "b.mcap"], ["a.mcap", "b.mcap"]),
        (TOPICS, None, ["range_array", "action"]),
        (GAINS, [1, 2.5], [1.0, 2.5]),  # ints in a float list
        (VERBOSE, True, True),
    ],
)
def test_check_returns_the_typed_value(param, given, expected):
    value = param.check(given)
    assert value == expected and type(value) is type(expected)
    if isinstance(value, list):
        assert all(type(v) is param.item for v in value)


@pytest.mark.parametrize(
    ("param", "given", "message"),
    [
        (RATE, "fast", "node: parameter 'rate' must be a float, got 'fast'"),
        (RATE, True, "must be a float, got True"),  # a bool is no number here
        (RATE, float("nan"), "must be finite, got nan"),
        (RATE, [], "must be a float, got []"),
        (RATE, 0.0, "parameter 'rate' must be > 0.0, got 0.0"),
        (RATE, -1, "must be > 0.0, got -1.0"),
        (RETRIES, 2.0, "must be an int, got 2.0"),  # no silent truncation
        (RETRIES, 11, "must be >= 0 and <= 10, got 11"),
        (RETRIES, -1, "must be >= 0 and <= 10, got -1"),
        (MODE, "mirorr", "must be one of ['mirror', 'host_driven'], got 'mirorr'"),
        (MODE, 3, "must be a str, got 3"),
        (MODEL, None, "parameter 'model' is required: checkpoint path"),
        (MODEL, "", "is required"),
        (TOPICS, [], "parameter 'topics' is required: topics"),
        (BAGS, "a.mcap", "must be a list of str, got 'a.mcap'"),
        (BAGS, ["a.mcap", 3], "must be a list of str, got ['a.mcap', 3]"),
        (GAINS, [1.0, -2.0], "(element -2.0) must be >= 0.0, got -2.0"),
        (VERBOSE, 1, "must be a bool, got 1"),
    ],
)
def test_check_refuses_a_bad_value_with_one_clear_message(param, given, message):
    with pytest.raises(ParameterError) as err:
        param.check(given)
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_describe_says_type_choices_bounds():
    assert RATE.describe() == "float; > 0.0"
    assert RETRIES.describe() == "int; >= 0 and <= 10"
    assert MODE.describe() == "str; one of mirror, host_driven"
    assert MODEL.describe() == "str; required"
    assert GAINS.describe() == "list of float; >= 0.0"


# --- declare() on a real rclpy node, values from a parameter file ---------------------------
@pytest.fixture
def ros_node(tmp_path, monkeypatch):
    """make(yaml_text, *extra_args) -> an rclpy node named `t` given that parameter file."""
    rclpy = pytest.importorskip("rclpy")
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    made = []

    def make(params_yaml: str, *extra: str):
        path = tmp_path / f"params{len(made)}.yaml"
        path.write_text("/**/t:\n  ros__parameters:\n" + params_yaml)
        context = rclpy.Context()
        rclpy.init(context=context, args=["--ros-args", "--params-file", str(path), *extra],
                   domain_id=1 + os.getpid() % 100)
        node = rclpy.create_node("t", context=context, start_parameter_services=False,
                                 enable_rosout=False)
        made.append((node, context))
        return node

    yield make
    for node, context in made:
        node.destroy_node()
        context.try_shutdown()


GOOD = {
    "rate": "2",
    "retries": "4",
    "mode": "host_driven",
    "model": "m.pt",
    "bags": "[]",
    "gains": "[1, 3]",
}


def params_yaml(**changed: str) -> str:
    """GOOD with some values replaced (YAML text) or left out (None), as a node's section."""
    values = {**GOOD, **changed}
    return "".join(f"    {k}: {v}\n" for k, v in values.items() if v is not None)


@pytest.mark.ros
def test_declare_gives_typed_values_from_a_parameter_file(ros_node):
    node = ros_node(params_yaml())
    assert declare(node, PARAMS) == {
        "rate": 2.0,  # an int for a float
        "retries": 4,
        "mode": "host_driven",
        "model": "m.pt",
        "bags": [],  # the YAML `[]` that crashed learner_node (ParameterUninitializedException)
        "topics": ["range_array", "action"],  # left out: the typed default
        "gains": [1.0, 3.0],
        "verbose": False,
    }
    # ...and the descriptor says what is expected, for `ros2 param describe`
    (descriptor,) = node.describe_parameters(["rate"])
    assert descriptor.description == "Hz" and descriptor.additional_constraints == "float; > 0.0"


@pytest.mark.ros
def test_a_yaml_empty_list_is_an_empty_list_not_the_default(ros_node):
    node = ros_node(params_yaml(topics="[]"))
    with pytest.raises(ParameterError, match="t: parameter 'topics' is required"):
        declare(node, PARAMS)


@pytest.mark.ros
def test_the_command_line_overrides_the_file(ros_node):
    node = ros_node(params_yaml(), "-p", "rate:=5", "-p", "bags:=['x.mcap']")
    p = declare(node, PARAMS)
    assert p["rate"] == 5.0 and p["bags"] == ["x.mcap"]


@pytest.mark.ros
@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("rate", "[]", "t: parameter 'rate' must be a float, got []"),
        ("rate", "fast", "t: parameter 'rate' must be a float, got 'fast'"),
        ("retries", "2.5", "t: parameter 'retries' must be an int, got 2.5"),
        ("rate", "-1.0", "t: parameter 'rate' must be > 0.0, got -1.0"),
        ("retries", "11", "t: parameter 'retries' must be >= 0 and <= 10, got 11"),
        ("mode", "off", "t: parameter 'mode' must be a str, got False"),  # YAML 1.1's `off`
        ("model", "''", "t: parameter 'model' is required: checkpoint path"),
        ("model", None, "t: parameter 'model' is required: checkpoint path"),  # missing
        ("bags", "[1, 2]", "t: parameter 'bags' must be a list of str, got [1, 2]"),
    ],
)
def test_declare_refuses_a_bad_file_value(ros_node, key, value, message):
    node = ros_node(params_yaml(**{key: value}))
    with pytest.raises(ParameterError) as err:
        declare(node, PARAMS)
    assert str(err.value) == message


# --- a node process started with a bad parameter ------------------------------------------
def node_executable(package: str, name: str) -> Path:
    from ament_index_python.packages import get_package_prefix

    return Path(get_package_prefix(package)) / "lib" / package / name


@pytest.mark.ros
@pytest.mark.parametrize(
    ("executable", "params_yaml", "args", "message"),
    [
        ("demonstrator_node", "danger: fast", (),
         "error: demonstrator_node: parameter 'danger' must be a float, got 'fast'"),
        ("demonstrator_node", "", ("-p", "reach:=0.0"),
         "error: demonstrator_node: parameter 'reach' must be > 0.0, got 0.0"),
        ("recorder_node", "topics: []", (),
         "error: recorder_node: parameter 'topics' is required: topic names or fnmatch "
         "patterns to record"),
    ],
)
def test_a_node_with_a_bad_parameter_exits_2_with_one_line(
    tmp_path, executable, params_yaml, args, message
):
    params = tmp_path / "params.yaml"
    section = params_yaml or "danger: 0.4"
    params.write_text(f"/**/{executable}:\n  ros__parameters:\n    {section}\n")
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_DOMAIN_ID=str(1 + os.getpid() % 100))
    env.pop("ROS_LOCALHOST_ONLY", None)
    proc = subprocess.run(
        [str(node_executable("navhd", executable)), "--ros-args", "-r", "__ns:=/navhd_test_params",
         "--params-file", str(params), *args],
        capture_output=True, text=True, timeout=60, env=env, cwd=tmp_path,
    )
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert proc.stderr.strip() == message
    assert "Traceback" not in proc.stdout + proc.stderr
