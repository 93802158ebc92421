"""`navhd keys`: the workspace's secrets.

    navhd keys generate [--dir .navhd/keys]       the Ed25519 pair that signs models
    navhd keys sign FILE [--key KEY] [--version V] [--format checkpoint|fixed_point]
                                                  sign a checkpoint or firmware blob: FILE.sig
    navhd keys zenoh [--out .navhd/zenoh] [--host 127.0.0.1] [--port 7447] [--robot NAME]
                     [--fleet-actors actor0,actor1,...]
                                                  the zenoh link's CA, certificates, passwords
                                                  and the router's / clients' configs; with
                                                  --fleet-actors also the fleet's identities
                                                  (each actor, the learner) and their ACL

Both default to folders under the current directory (the workspace root); `.navhd/` is git-
ignored. Nothing is overwritten unless --force is given. docs/SECURITY.md says which file goes
to which host.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

DEFAULT_KEYS_DIR = Path(".navhd") / "keys"
DEFAULT_ZENOH_DIR = Path(".navhd") / "zenoh"
TEMPLATES_CHECKOUT = Path(__file__).resolve().parents[2] / "zenoh"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)

    gen = sub.add_parser("generate", help="the Ed25519 key pair that signs models")
    gen.add_argument("--dir", type=Path, default=DEFAULT_KEYS_DIR,
                     help=f"folder for <name>.key (0600) and <name>.pub "
                          f"(default {DEFAULT_KEYS_DIR})")
    gen.add_argument("--name", default="navhd_signing", help="file name stem")
    gen.add_argument("--force", action="store_true", help="replace an existing pair")

    sig = sub.add_parser("sign", help="sign a checkpoint or a firmware blob (writes FILE.sig)")
    sig.add_argument("file", type=Path)
    sig.add_argument("--key", type=Path, default=DEFAULT_KEYS_DIR / "navhd_signing.key",
                     help=f"private key (default {DEFAULT_KEYS_DIR}/navhd_signing.key)")
    sig.add_argument("--version", type=int, default=None,
                     help="model version to sign as (default: the checkpoint's model_version, "
                          "or a blob's own)")
    sig.add_argument("--format", choices=("checkpoint", "fixed_point"), default="checkpoint")

    z = sub.add_parser("zenoh", help="the zenoh link's CA, certificates, passwords and configs")
    z.add_argument("--out", type=Path, default=DEFAULT_ZENOH_DIR,
                   help=f"folder to write into (default {DEFAULT_ZENOH_DIR})")
    z.add_argument("--host", default="127.0.0.1",
                   help="the router's address: it listens there and its certificate names it "
                        "(default 127.0.0.1: this host only)")
    z.add_argument("--port", type=int, default=7447)
    z.add_argument("--robot", default="*",
                   help="the one robot name the ACL allows (default *: any robot)")
    z.add_argument("--days", type=int, default=365, help="validity of the certificates")
    z.add_argument("--deploy-dir", type=Path, default=None,
                   help="the folder the configs name for the files, when they are copied there "
                        "(e.g. /etc/navhd/zenoh); default: --out")
    z.add_argument("--fleet-actors", type=_names, default=(), metavar="A,B,...",
                   help="the fleet's actor names (navhd fleet --tls names them actor0, "
                        "actor1, ...): a certificate, password and config each, one for the "
                        "learner, and the router's fleet ACL (docs/FLEET.md)")
    z.add_argument("--templates", type=Path, default=None,
                   help="folder of router/bridge/operator/viewer/fleet_client_tls.json5 "
                        "(default: the shipped ones)")
    z.add_argument("--force", action="store_true", help="replace an existing set")


def run(args: argparse.Namespace) -> int:
    try:
        if args.action == "generate":
            return _generate(args)
        if args.action == "sign":
            return _sign(args)
        return _zenoh(args)
    except (FileExistsError, ValueError, OSError) as exc:
        print(f"navhd keys {args.action}: {exc}", file=sys.stderr)
        return 2


def _generate(args: argparse.Namespace) -> int:
    from navhd.security.signing import Signer, generate_keypair

    key, pub = generate_keypair(args.dir, args.name, overwrite=args.force)
    kid = Signer.from_file(key).key_id
    print(json.dumps({"private_key": str(key), "public_key": str(pub), "key_id": kid}))
    return 0


def _sign(args: argparse.Namespace) -> int:
    """Sign FILE as model `version` of its format; the version defaults to the file's own."""
    from navhd.security.signing import Signer, write_signature

    fmt = 1 if args.format == "checkpoint" else 2  # navhd_msgs/ModelUpdate.FORMAT_*
    version = args.version
    if version is None:
        if fmt == 1:
            from navhd.checkpoint import CheckpointError, load_checkpoint

            try:
                version = int(load_checkpoint(args.file).extra.get("model_version", 0))
            except CheckpointError as exc:
                raise ValueError(f"will not sign an invalid checkpoint: {exc}") from None
        else:
            from navhd.export.fixed_point import from_blob

            version = int(from_blob(args.file.read_bytes()).version)
    out = write_signature(args.file, Signer.from_file(args.key), version, fmt)
    print(json.dumps({"file": str(args.file), "signature": str(out), "model_version": version}))
    return 0


def _zenoh(args: argparse.Namespace) -> int:
    from navhd.security.zenoh_tls import make_zenoh_link

    link = make_zenoh_link(args.out, args.templates or templates_dir(), host=args.host,
                           port=args.port, robot=args.robot, deploy_dir=args.deploy_dir,
                           days=args.days, overwrite=args.force,
                           fleet_actors=args.fleet_actors)
    print(json.dumps({
        "folder": str(link.folder),
        "endpoint": link.endpoint,
        "ca": str(link.ca.cert),
        "configs": {name: str(path) for name, path in link.configs.items()},
        "users_file": str(link.users_file),
    }))
    return 0


def _names(text: str) -> tuple[str, ...]:
    """'a0,a1, a2' -> ('a0', 'a1', 'a2'); the names are judged by make_zenoh_link."""
    return tuple(n.strip() for n in text.split(",") if n.strip())


def templates_dir() -> Path:
    """The shipped JSON5 templates: the package share (installed) or this checkout."""
    try:
        from ament_index_python.packages import get_package_share_directory

        installed = Path(get_package_share_directory("navhd_bringup")) / "zenoh"
        if (installed / "router.json5").is_file():
            return installed
    except (ImportError, LookupError, OSError):
        pass
    return TEMPLATES_CHECKOUT
