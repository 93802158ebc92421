"""navhd_bringup.security: the workspace key, made once, and what each node is given."""

import pytest
from navhd_bringup import security
from navhd_bringup.runner import Runner

from navhd.security.signing import read_signature


@pytest.fixture
def keys(tmp_path, monkeypatch):
    monkeypatch.setenv(security.KEYS_ENV, str(tmp_path / "keys"))
    return tmp_path / "keys"


@pytest.fixture
def model(tmp_path, untrained):
    return untrained


@pytest.fixture
def untrained(tmp_path):
    import torch

    from navhd.checkpoint import save_checkpoint
    from navhd.layout import default_layout
    from navhd.models import build

    torch.manual_seed(0)
    m = build("navhd")
    path = tmp_path / "model.pt"
    save_checkpoint(path, model_name="navhd", hyper=m.hyper, layout=default_layout(), model=m,
                    extra={"model_version": 3})
    return path


def test_the_learner_scenario_is_secured_with_one_key_made_on_first_use(keys, model):
    lines = []
    runner = Runner("sim_policy_learner", overrides={"policy_node": {"model": str(model)}})
    got = security.secure_overrides([s.name for s in runner.specs], runner.params_of,
                                    lines.append)
    pub, key = keys / "navhd_signing.pub", keys / "navhd_signing.key"
    assert got == {"policy_node": {"trusted_keys": [str(pub)]},
                   "learner_node": {"signing_key": str(key)}}
    assert any("made this workspace's model signing key pair" in line for line in lines)
    sig, version, _ = read_signature(model)
    assert version == 3 and sig.key_id
    lines.clear()
    security.secure_overrides(["policy_node"], runner.params_of, lines.append)
    assert lines == []  # the same key, the signature kept: nothing made twice


def test_a_model_whose_signature_does_not_verify_is_not_re_signed(keys, model):
    runner = Runner("sim_policy", overrides={"policy_node": {"model": str(model)}})
    security.secure_overrides(["policy_node"], runner.params_of, print)
    model.write_bytes(model.read_bytes() + b"tampered")
    with pytest.raises(ValueError, match="does not verify"):
        security.secure_overrides(["policy_node"], runner.params_of, print)
    assert runner.run(1.0) == 1  # the scenario refuses to start


def test_insecure_is_explicit_and_gives_no_keys(keys):
    got = security.secure_overrides(["policy_node", "learner_node"], lambda n: {}, print,
                                    insecure=True)
    assert got == {"policy_node": {"allow_unsigned_models": True}}
    assert not keys.exists()


def test_a_scenario_without_model_updates_needs_no_key(keys):
    assert security.secure_overrides(["sim_node"], lambda n: {}, print) == {}
    assert not keys.exists()


RACE = """
import sys
from navhd_bringup import security
from navhd_bringup.runner import Runner

runner = Runner("sim_policy", overrides={"policy_node": {"model": sys.argv[1]}})
sys.stdin.readline()  # both processes wait here, then secure the scenario at the same moment
security.secure_overrides(["policy_node"], runner.params_of, print)
"""


def test_two_scenarios_started_at_once_on_a_fresh_workspace_share_one_key(keys, model):
    """The two workers of `make test` (or two terminals) securing a fresh clone at once: one key
    pair is made, and the model's signature verifies with it (each process checks it)."""
    import os
    import subprocess
    import sys

    procs = [subprocess.Popen([sys.executable, "-c", RACE, str(model)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env=os.environ.copy()) for _ in range(4)]
    for p in procs:
        p.stdin.write("go\n")
        p.stdin.flush()
    outs = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0] * 4, [err[-2000:] for _, err in outs]
    made = sum("made this workspace's model signing key pair" in out for out, _ in outs)
    signed = sum("signed " in out for out, _ in outs)
    assert (made, signed) == (1, 1)
    assert sorted(p.name for p in keys.iterdir()) == [".lock", "navhd_signing.key",
                                                       "navhd_signing.pub"]
