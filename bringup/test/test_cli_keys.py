"""`navhd keys generate` (model signing pair) and `navhd keys zenoh` (the link's certificates,
passwords and configs), in a scratch workspace (the current directory)."""

import json
import os
import socket
import stat

import pytest
from cryptography import x509
from navhd_bringup.cli import main


@pytest.fixture
def workspace(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_keys_generate_writes_an_owner_only_pair_under_the_workspace(workspace, capsys):
    from navhd.security.signing import Signer

    assert main(["keys", "generate"]) == 0
    out = json.loads(capsys.readouterr().out)
    key = workspace / ".navhd" / "keys" / "navhd_signing.key"
    assert out["private_key"] == str(key.relative_to(workspace))
    assert stat.S_IMODE(os.stat(key).st_mode) == 0o600
    assert (workspace / ".navhd" / "keys" / "navhd_signing.pub").is_file()
    assert Signer.from_file(key).key_id == out["key_id"]

    assert main(["keys", "generate"]) == 2  # an existing pair stays
    assert "navhd keys generate:" in capsys.readouterr().err
    assert Signer.from_file(key).key_id == out["key_id"]
    assert main(["keys", "generate", "--force"]) == 0
    assert json.loads(capsys.readouterr().out)["key_id"] != out["key_id"]


def test_keys_generate_into_a_named_folder(tmp_path, capsys):
    assert main(["keys", "generate", "--dir", str(tmp_path / "k"), "--name", "owner"]) == 0
    assert (tmp_path / "k" / "owner.key").is_file() and (tmp_path / "k" / "owner.pub").is_file()


def test_keys_sign_writes_a_signature_the_public_key_verifies(tmp_path, capsys):
    import shutil
    from pathlib import Path

    from navhd.security.signing import TrustStore, read_signature

    assert main(["keys", "generate", "--dir", str(tmp_path / "k")]) == 0
    model = tmp_path / "model.pt"
    shutil.copyfile(Path(__file__).resolve().parents[2] / "models" / "navhd_dqn" / "model.pt",
                    model)
    capsys.readouterr()
    assert main(["keys", "sign", str(model), "--key",
                 str(tmp_path / "k" / "navhd_signing.key")]) == 0
    sig, version, fmt = read_signature(model)
    TrustStore.from_files([str(tmp_path / "k")]).check(version, fmt, model.read_bytes(),
                                                       sig.key_id, sig.signature)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    key = str(tmp_path / "k" / "navhd_signing.key")
    assert main(["keys", "sign", str(junk), "--key", key]) == 2
    assert "will not sign an invalid checkpoint" in capsys.readouterr().err


def test_keys_zenoh_default_set_opens_a_router_and_lets_the_bridge_in(workspace, capsys):
    zenoh = pytest.importorskip("zenoh")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert main(["keys", "zenoh", "--port", str(port)]) == 0
    out = json.loads(capsys.readouterr().out)
    folder = workspace / ".navhd" / "zenoh"
    assert out["endpoint"] == f"tls/127.0.0.1:{port}"
    assert set(out["configs"]) == {"router", "bridge", "operator", "viewer"}
    for name in ("ca", "router", "bridge", "operator", "viewer"):
        assert stat.S_IMODE(os.stat(folder / f"{name}.key").st_mode) == 0o600
    router = zenoh.open(zenoh.Config.from_file(out["configs"]["router"]))
    try:
        bridge = zenoh.open(zenoh.Config.from_file(out["configs"]["bridge"]))
        bridge.close()
    finally:
        router.close()
    assert main(["keys", "zenoh", "--port", str(port)]) == 2  # the set is kept
    assert "already holds" in capsys.readouterr().err


def test_keys_zenoh_for_a_lan_router_one_robot_and_another_deploy_folder(tmp_path, capsys):
    zenoh = pytest.importorskip("zenoh")
    argv = ["keys", "zenoh", "--out", str(tmp_path / "z"), "--host", "10.1.2.3",
            "--robot", "microbot", "--deploy-dir", "/etc/navhd/zenoh"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["endpoint"] == "tls/10.1.2.3:7447"
    cert = x509.load_pem_x509_certificate((tmp_path / "z" / "router.pem").read_bytes())
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "10.1.2.3" in [str(a) for a in san.get_values_for_type(x509.IPAddress)]
    bridge = zenoh.Config.from_file(out["configs"]["bridge"])
    assert json.loads(bridge.get_json("transport/link/tls/root_ca_certificate")) == (
        "/etc/navhd/zenoh/ca.pem")
    assert json.loads(bridge.get_json("connect/endpoints")) == ["tls/10.1.2.3:7447"]
    rules = json.loads(zenoh.Config.from_file(out["configs"]["router"]).get_json(
        "access_control/rules"))
    keys = {k for r in rules for k in r["key_exprs"]}
    assert "navhd/microbot/cmd/**" in keys and "navhd/microbot/**" in keys
    assert not [k for k in keys if "*" in k.split("/")[1]]


def test_keys_zenoh_refuses_a_robot_name_that_is_not_one_key_chunk(tmp_path, capsys):
    assert main(["keys", "zenoh", "--out", str(tmp_path / "z"), "--robot", "a/b"]) == 2
    assert "navhd keys zenoh:" in capsys.readouterr().err
