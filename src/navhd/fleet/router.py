"""A zenoh router as a Python session in router mode, for machines without `zenohd`.

    python -m navhd.fleet.router --listen tcp/0.0.0.0:7447      # or: zenohd -c router.json5

It routes, and does nothing else: the same role `zenohd` plays in a real deployment (the
fleet's processes cannot tell them apart). Without --listen it listens on tcp/127.0.0.1:7447,
this host only; with --zenoh-config the JSON5 file is used as is (TLS, users, ACL).
"""

from __future__ import annotations

import argparse
import sys

from navhd.bridge.zenoh_mirror import config_from_file, describe, zenoh_config
from navhd.fleet.session import open_session, stop_on_signals

READY = "router ready"  # the line a launcher waits for on stdout


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m navhd.fleet.router",
                                description=__doc__.splitlines()[0])
    p.add_argument("--listen", action="append", default=[],
                   help="endpoint (repeatable); default tcp/127.0.0.1:7447")
    p.add_argument("--zenoh-config", default="", help="a zenoh JSON5 router config, used as is")
    args = p.parse_args(argv)
    try:
        config = (config_from_file(args.zenoh_config) if args.zenoh_config
                  else zenoh_config("router", (), args.listen))
        session = open_session(config, wait_s=0.0)
    except (ValueError, ConnectionError) as exc:
        print(f"error: router: {exc}", file=sys.stderr)
        return 2
    stop = stop_on_signals()
    print(f"{READY}: {describe(config)}", flush=True)
    try:
        stop.wait()
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
