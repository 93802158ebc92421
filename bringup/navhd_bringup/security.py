"""Secure by default: the workspace's signing key, and which node gets which part of it.

`navhd bringup` (and `make demo`, `navhd record`) start the shipped scenarios secured with no
manual step. On first use the workspace gets an Ed25519 key pair (`.navhd/keys/`, git-ignored;
`NAVHD_KEYS_DIR` moves it); then:

- `learner_node` signs every ModelUpdate with the private key (`signing_key`);
- `policy_node` and `bridge_node` trust the public key (`trusted_keys`): an update from anyone
  else, or an older one, is refused;
- the model `policy_node` starts with must carry a signature by that key: a checkpoint of this
  workspace without one (the shipped model, a fresh `navhd train`) is signed once, on the
  grounds that a file the owner points the scenario at is the owner's choice. A file whose
  signature does not verify is never re-signed: the node then refuses to start.

`navhd bringup --insecure` is the explicit development switch (unsigned updates accepted, with a
loud warning from each node). Parameters given with --set win over all of this.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from navhd.security.signing import (
    SignatureError,
    Signer,
    TrustStore,
    ensure_keypair,
    read_signature,
    write_signature,
)

KEYS_ENV = "NAVHD_KEYS_DIR"
DEFAULT_KEYS_DIR = Path(".navhd") / "keys"
VERIFIERS = ("policy_node", "bridge_node")
SIGNERS = ("learner_node",)
FORMAT_CHECKPOINT = 1  # navhd_msgs/ModelUpdate.FORMAT_CHECKPOINT


def keys_dir() -> Path:
    return Path(os.environ.get(KEYS_ENV) or DEFAULT_KEYS_DIR)


@contextlib.contextmanager
def workspace_lock() -> Iterator[None]:
    """Held while the key pair is made and the startup model signed: two scenarios started at
    once on a fresh clone (or the two workers of `make test`) would otherwise each make a key
    pair, and one would sign the model with a key the other then replaces."""
    folder = keys_dir()
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".lock", "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)  # released when the file closes
        yield


def workspace_keys(log: Callable[[str], None]) -> tuple[Path, Path]:
    """(private key, public key) of this workspace, made on first use."""
    key, pub, made = ensure_keypair(keys_dir())
    if made:
        log(f"made this workspace's model signing key pair: {key} (0600) and {pub}")
    return key, pub


def sign_if_unsigned(model: Path, key: Path, pub: Path, log: Callable[[str], None]) -> None:
    """Give a workspace checkpoint its signature once; refuse one whose signature is wrong."""
    if not model.is_file():
        return  # the node reports a missing model itself
    found = read_signature(model)
    if found is None:
        from navhd.checkpoint import CheckpointError, load_checkpoint

        try:
            version = int(load_checkpoint(model).extra.get("model_version", 0))
        except CheckpointError as exc:
            raise ValueError(f"{model}: will not sign an invalid checkpoint: {exc}") from None
        write_signature(model, Signer.from_file(key), version, FORMAT_CHECKPOINT)
        log(f"signed {model} (v{version}) with the workspace key: {model}.sig")
        return
    sig, version, fmt = found
    try:
        TrustStore.from_files([str(pub)]).check(version, fmt, model.read_bytes(), sig.key_id,
                                                sig.signature)
    except SignatureError as exc:
        raise ValueError(f"{model}: its signature ({model}.sig) does not verify with the "
                         f"workspace key: {exc}") from None


def secure_overrides(nodes: Iterable[str], params: Callable[[str], dict],
                     log: Callable[[str], None], insecure: bool = False) -> dict[str, dict]:
    """The parameters that secure `nodes`; `params(node)` gives a node's effective parameters
    (YAML and --set) so the policy's model can be signed."""
    nodes = list(nodes)
    if not any(n in VERIFIERS + SIGNERS for n in nodes):
        return {}
    if insecure:
        log("INSECURE: --insecure given: model updates are accepted unsigned")
        return {n: {"allow_unsigned_models": True} for n in nodes if n in VERIFIERS}
    out: dict[str, dict] = {}
    with workspace_lock():
        key, pub = workspace_keys(log)
        for node in nodes:
            if node in VERIFIERS:
                out[node] = {"trusted_keys": [str(pub)]}
                model = params(node).get("model")
                if node == "policy_node" and model:
                    sign_if_unsigned(Path(model), key, pub, log)
            elif node in SIGNERS:
                out[node] = {"signing_key": str(key)}
    return out
