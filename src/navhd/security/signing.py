"""Ed25519 signatures on models: who made a model, not only that it arrived intact.

A CRC or a SHA-256 proves integrity; anyone on the DDS graph or the zenoh network can compute one.
A model that changes what the robot does is accepted only when it is signed by a key the robot's
side trusts (`trusted_keys`), and only when its version is newer than the one running, so a
captured update cannot be replayed and an old model cannot be put back.

What is signed (`signed_message`): a domain tag, the signer's key id, the model version, the
format (ModelUpdate.FORMAT_*) and the SHA-256 of the model bytes. Binding the version into the
signature is what makes "newer" mean something: nobody without the key can relabel a genuine
model with a higher version.

Where a signature travels:
- `navhd_msgs/ModelUpdate`: `key_id` and `signature` fields (over DDS and, CDR-encoded, zenoh);
- a checkpoint or firmware blob file: a detached `<file>.sig` beside it (JSON, `write_signature`);
- the firmware's blob transfer: the bridge verifies before it sends a single ModelChunk.

Key files (`generate_keypair`): `<name>.key` (PKCS#8 PEM, mode 0600) and `<name>.pub`
(SubjectPublicKeyInfo PEM). The key id is the first 8 bytes of SHA-256 of the raw 32-byte public
key, in hex.
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import struct
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

DOMAIN = b"navhd-model-signature-v1\x00"
SIGNATURE_BYTES = 64
KEY_ID_CHARS = 16
SIG_SUFFIX = ".sig"

# Why an update was refused; each is counted and logged once per cause by its user.
UNSIGNED = "unsigned"
UNKNOWN_KEY = "unknown key"
BAD_SIGNATURE = "bad signature"
NOT_NEWER = "not newer"
CAUSES = (UNSIGNED, UNKNOWN_KEY, BAD_SIGNATURE, NOT_NEWER)


class SignatureError(ValueError):
    """An update refused; `cause` is one of CAUSES."""

    def __init__(self, cause: str, message: str) -> None:
        super().__init__(message)
        self.cause = cause


def key_id(public: Ed25519PublicKey) -> str:
    raw = public.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
    return hashlib.sha256(raw).hexdigest()[:KEY_ID_CHARS]


def signed_message(kid: str, version: int, fmt: int, data: bytes) -> bytes:
    """The exact bytes an Ed25519 signature covers."""
    if not (0 <= version < 2**32 and 0 <= fmt < 256):
        raise ValueError(f"version {version} / format {fmt} out of range")
    return (DOMAIN + kid.encode("ascii") + struct.pack("<IB", version, fmt)
            + hashlib.sha256(data).digest())


@dataclass(frozen=True)
class Signature:
    key_id: str
    signature: bytes

    def to_json(self, version: int, fmt: int, data: bytes) -> str:
        return json.dumps({
            "key_id": self.key_id, "model_version": version, "format": fmt,
            "sha256": hashlib.sha256(data).hexdigest(),
            "signature": base64.b64encode(self.signature).decode("ascii"),
        }, indent=2) + "\n"


class Signer:
    """Signs models with one Ed25519 private key."""

    def __init__(self, private: Ed25519PrivateKey) -> None:
        self.private = private
        self.key_id = key_id(private.public_key())

    @classmethod
    def from_file(cls, path: str | Path) -> Signer:
        path = Path(path)
        try:
            key = serialization.load_pem_private_key(path.read_bytes(), password=None)
        except (OSError, ValueError, TypeError) as exc:
            raise ValueError(f"{path}: not a readable PEM private key: {exc}") from None
        if not isinstance(key, Ed25519PrivateKey):
            raise ValueError(f"{path}: not an Ed25519 private key")
        return cls(key)

    def sign(self, version: int, fmt: int, data: bytes) -> Signature:
        return Signature(self.key_id, self.private.sign(signed_message(self.key_id, version,
                                                                       fmt, data)))


def load_public_key(path: str | Path) -> Ed25519PublicKey:
    path = Path(path)
    try:
        key = serialization.load_pem_public_key(path.read_bytes())
    except (OSError, ValueError, TypeError) as exc:
        raise ValueError(f"{path}: not a readable PEM public key: {exc}") from None
    if not isinstance(key, Ed25519PublicKey):
        raise ValueError(f"{path}: not an Ed25519 public key")
    return key


def public_key_files(paths: list[str] | tuple[str, ...]) -> list[Path]:
    """Each entry a `.pub` file, or a folder whose `*.pub` files are all taken."""
    out: list[Path] = []
    for entry in paths:
        p = Path(entry)
        if p.is_dir():
            out.extend(sorted(p.glob("*.pub")))
        else:
            out.append(p)
    return out


class TrustStore:
    """The public keys a robot-side node accepts models from, and the newest version it took.

    `check` raises SignatureError for an unsigned update, an unknown key id, a signature that does
    not verify, or a version not above the running one; the refusals are counted per cause.
    """

    def __init__(self, keys: list[Ed25519PublicKey], running_version: int = 0) -> None:
        if not keys:
            raise ValueError("a trust store needs at least one public key")
        self.keys = {key_id(k): k for k in keys}
        self.running_version = running_version
        self.refused: Counter[str] = Counter()

    @classmethod
    def from_files(cls, paths: list[str] | tuple[str, ...], running_version: int = 0
                   ) -> TrustStore:
        files = public_key_files(paths)
        if not files:
            raise ValueError(f"no public keys found in {list(paths)}")
        return cls([load_public_key(f) for f in files], running_version)

    def check(self, version: int, fmt: int, data: bytes, kid: str, signature: bytes) -> None:
        try:
            self._verify(version, fmt, data, kid, signature)
        except SignatureError as exc:
            self.refused[exc.cause] += 1
            raise

    def _verify(self, version: int, fmt: int, data: bytes, kid: str, signature: bytes) -> None:
        if not kid and not signature:
            raise SignatureError(UNSIGNED, "the update is not signed")
        key = self.keys.get(kid)
        if key is None:
            raise SignatureError(UNKNOWN_KEY, f"signed by key {kid!r}, which is not trusted")
        if len(signature) != SIGNATURE_BYTES:
            raise SignatureError(BAD_SIGNATURE, f"a signature is {SIGNATURE_BYTES} bytes, "
                                                f"got {len(signature)}")
        try:
            key.verify(bytes(signature), signed_message(kid, version, fmt, data))
        except (InvalidSignature, ValueError):
            raise SignatureError(BAD_SIGNATURE, f"the signature of v{version} does not verify "
                                                f"with key {kid}") from None
        if version <= self.running_version:
            raise SignatureError(NOT_NEWER, f"v{version} is not newer than the running "
                                            f"v{self.running_version}")

    def accept(self, version: int) -> None:
        """The update passed `check` and now runs."""
        self.running_version = version


def generate_keypair(folder: str | Path, name: str = "navhd_signing",
                     overwrite: bool = False) -> tuple[Path, Path]:
    """Write `<folder>/<name>.key` (0600) and `<folder>/<name>.pub`; returns both paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    key_path, pub_path = folder / f"{name}.key", folder / f"{name}.pub"
    if not overwrite and (key_path.exists() or pub_path.exists()):
        raise FileExistsError(f"{key_path} or {pub_path} exists (overwrite=True replaces it)")
    private = Ed25519PrivateKey.generate()
    pem = private.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                serialization.NoEncryption())
    tmp = key_path.with_suffix(".key.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(pem)
    os.replace(tmp, key_path)
    pub_path.write_bytes(private.public_key().public_bytes(
        serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo))
    return key_path, pub_path


def ensure_keypair(folder: str | Path, name: str = "navhd_signing") -> tuple[Path, Path, bool]:
    """The workspace key pair, made on first use: (key, pub, made_now)."""
    folder = Path(folder)
    key_path, pub_path = folder / f"{name}.key", folder / f"{name}.pub"
    if key_path.exists() and pub_path.exists():
        return key_path, pub_path, False
    key_path, pub_path = generate_keypair(folder, name, overwrite=True)
    return key_path, pub_path, True


def signature_path(model_path: str | Path) -> Path:
    return Path(str(model_path) + SIG_SUFFIX)


def write_signature(model_path: str | Path, signer: Signer, version: int, fmt: int) -> Path:
    """Sign the file's bytes as model `version` of format `fmt`; writes `<file>.sig`."""
    data = Path(model_path).read_bytes()
    sig = signer.sign(version, fmt, data)
    out = signature_path(model_path)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    tmp.write_text(sig.to_json(version, fmt, data))
    os.replace(tmp, out)  # a reader sees no signature or a whole one, never half
    return out


def read_signature(model_path: str | Path) -> tuple[Signature, int, int] | None:
    """(signature, version, format) from `<file>.sig`, None when there is none."""
    path = signature_path(model_path)
    if not path.exists():
        return None
    try:
        doc = json.loads(path.read_text())
        sig = Signature(str(doc["key_id"]), base64.b64decode(doc["signature"], validate=True))
        return sig, int(doc["model_version"]), int(doc["format"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SignatureError(BAD_SIGNATURE, f"{path}: unreadable signature file: {exc}") from None
