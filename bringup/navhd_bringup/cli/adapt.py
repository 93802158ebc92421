"""`navhd adapt`: switch the robot's on-board learning on, off or back, and read its model back.

    navhd adapt imitation|reinforce|imitation+reinforce [--rate R] [--max-step S]
                [--close-mm MM] [--rollback-below Q8]     learning on (the firmware's C changes)
    navhd adapt off                                       learning off (the adapted C stays)
    navhd adapt rollback                                  the C learning started from, back
    navhd adapt status                                    the firmware's learning state
    navhd adapt read --out DIR [--layout FILE]            the running model read back:
                                                          DIR/model.pt (a navhd-fixed checkpoint
                                                          for navhd eval) and DIR/navhd_model.bin

Each is one AdaptRequest on the robot's `adapt_request` topic (`--namespace`, default
/microbot), signed with this workspace's key (`.navhd/keys/navhd_signing.key`, or `--key`) for
the robot `--robot` (default: from the namespace, as bridge_node names itself). bridge_node
sends it to the firmware only when that key is one of its trusted_keys and the sequence is newer
than the last one it took (the Unix time in s, or `--sequence`). The bridge's reply (on
`adapt_reply`) is printed as one JSON object; a refused request exits 1 and names the cause.
The read-back is saved signed with the workspace key when there is one (`model.pt.sig`,
`navhd_model.bin.sig`), as `navhd export` and `navhd bringup` sign.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from navhd.bridge.adapt import COMMANDS
from navhd.export import adapt as adapt_rule
from navhd_bringup.security import keys_dir

FORMAT_CHECKPOINT, FORMAT_FIXED_POINT = 1, 2  # navhd_msgs/ModelUpdate.FORMAT_*
HISTORY_WAIT_S = 0.3  # s to take the bridge's kept replies in before choosing a sequence


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("what", metavar="COMMAND", choices=list(COMMANDS.values()),
                        help="one of %(choices)s")
    parser.add_argument("--namespace", default="/microbot", help="the robot's ROS namespace")
    parser.add_argument("--robot", default="", help="the robot's name (default: from the "
                        "namespace, as bridge_node's `robot`)")
    parser.add_argument("--key", type=Path, default=None,
                        help="private key to sign with (default: the workspace's, "
                             ".navhd/keys/navhd_signing.key)")
    parser.add_argument("--sequence", type=int, default=None,
                        help="the request's sequence (default: the Unix time in s)")
    parser.add_argument("--rate", type=int, default=adapt_rule.DEFAULT_RATE)
    parser.add_argument("--max-step", type=int, default=adapt_rule.DEFAULT_MAX_STEP)
    parser.add_argument("--close-mm", type=int, default=adapt_rule.DEFAULT_CLOSE_MM)
    parser.add_argument("--rollback-below", type=int,
                        default=adapt_rule.DEFAULT_ROLLBACK_BELOW_Q8,
                        help="running reward (Q8: 256 = +1) under which the firmware rolls back")
    parser.add_argument("--out", type=Path, default=None, help="read: folder for the model")
    parser.add_argument("--layout", type=Path, default=None,
                        help="read: the robot's sensor layout YAML for the checkpoint (default: "
                             "the default layout when its max ranges are the model's)")
    parser.add_argument("--timeout", type=float, default=15.0,
                        help="s to wait for the bridge and its reply")


def run(args: argparse.Namespace) -> int:
    from navhd.bridge import robot_from_namespace
    from navhd.bridge.adapt import command, next_sequence, sign_request
    from navhd.security.signing import Signer

    if args.what == "read" and args.out is None:
        print("navhd adapt read: --out DIR is needed", file=sys.stderr)
        return 2
    key = args.key or keys_dir() / "navhd_signing.key"
    try:
        signer = Signer.from_file(key)
        cmd = command(args.what, args.rate, args.max_step, args.close_mm,
                      args.rollback_below)
    except ValueError as exc:
        print(f"navhd adapt: {exc}", file=sys.stderr)
        return 2
    robot = args.robot or robot_from_namespace(args.namespace)

    def make_request(last_seen: int):
        sequence = args.sequence if args.sequence is not None else next_sequence(last_seen)
        return sign_request(signer, robot, cmd, sequence)

    reply = exchange(make_request, args.namespace, args.timeout)
    if reply is None:
        print(f"navhd adapt: no reply from the bridge in {args.namespace} within "
              f"{args.timeout} s", file=sys.stderr)
        return 1
    state = reply.state
    out = {"sequence": reply.sequence, "refused": reply.refused,
           "learning": COMMANDS.get(state.command, str(state.command)),
           "updates": state.updates, "refused_updates": state.refused, "frames": state.frames,
           "reward_avg": state.reward_avg / 256, "rolled_back": bool(state.rolled_back)}
    if reply.refused:
        print(json.dumps(out))
        print(f"navhd adapt: refused: {reply.refused}", file=sys.stderr)
        return 1
    if args.what == "read":
        blob = bytes(reply.model.data)
        try:
            out.update(save_read_back(blob, int(reply.model.crc32), args.out, args.layout, key,
                                      robot))
        except ValueError as exc:
            print(f"navhd adapt read: {exc}", file=sys.stderr)
            return 1
    print(json.dumps(out))
    return 0


def exchange(make_request, namespace: str, timeout: float):
    """Once the bridge listens, publish `make_request(last sequence seen)` and wait for its
    reply (None: none). The bridge keeps its latest replies (ri.REPLY_QOS); those that arrive
    first name the sequences already used, so the default sequence is above them and a reply
    with it is this request's."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from navhd.ros import interface as ri
    from navhd_msgs.msg import AdaptCommand, AdaptReply, AdaptRequest

    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("navhd_adapt", namespace=namespace, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    replies: list = []
    try:
        node.create_subscription(AdaptReply, ri.ADAPT_REPLY, replies.append, ri.REPLY_QOS)
        pub = node.create_publisher(AdaptRequest, ri.ADAPT_REQUEST, ri.REQUEST_QOS)
        deadline = time.monotonic() + timeout
        while pub.get_subscription_count() == 0 or node.count_publishers(ri.ADAPT_REPLY) == 0:
            if time.monotonic() > deadline:
                return None
            executor.spin_once(timeout_sec=0.05)
        history_until = time.monotonic() + HISTORY_WAIT_S  # the kept replies, if any
        while time.monotonic() < history_until:
            executor.spin_once(timeout_sec=0.05)
        request = make_request(max((r.sequence for r in replies), default=0))
        c = request.command
        pub.publish(AdaptRequest(sequence=request.sequence, key_id=request.key_id,
                                 signature=list(request.signature),
                                 command=AdaptCommand(command=c.command, rate=c.rate,
                                                      max_step=c.max_step, close_mm=c.close_mm,
                                                      rollback_below=c.rollback_below)))
        seen = len(replies)
        while time.monotonic() < deadline:
            mine = [r for r in replies[seen:] if r.sequence == request.sequence]
            if mine:
                return mine[0]
            executor.spin_once(timeout_sec=0.05)
        return None
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def save_read_back(blob: bytes, crc32: int, out: Path, layout_file: Path | None, key: Path,
                   robot: str) -> dict:
    """DIR/navhd_model.bin (the blob as read) and DIR/model.pt (a navhd-fixed checkpoint), each
    signed with `key` when it exists. Returns what was written."""
    from navhd.bridge.chunking import UpdateRefused, check_blob
    from navhd.checkpoint import save_checkpoint
    from navhd.export.fixed_point import from_blob
    from navhd.layout import default_layout, load_layout
    from navhd.models.fixed import NavHDFixed
    from navhd.security.signing import Signer, write_signature

    try:
        version = from_blob(blob).version if blob else 0
        checked = check_blob(version, blob, crc32)
    except (UpdateRefused, ValueError) as exc:
        raise ValueError(f"the read-back is not a valid model: {exc}") from None
    model = checked.model
    if layout_file is not None:
        layout = load_layout(layout_file)
    else:
        layout = default_layout()
        if [round(s.max_range * 1000) for s in layout.sensors] != model.max_range_mm.tolist():
            layout = None  # the eval's default; the checkpoint names no sensors
    if layout is not None and len(layout) != model.d:
        raise ValueError(f"the layout has {len(layout)} sensors, the model takes {model.d}")
    out.mkdir(parents=True, exist_ok=True)
    blob_path, ckpt_path = out / "navhd_model.bin", out / "model.pt"
    blob_path.write_bytes(blob)
    net = NavHDFixed.from_fixed(model)
    sha = save_checkpoint(ckpt_path, model_name="navhd-fixed", hyper=net.hyper, layout=layout,
                          model=net, extra={"model_version": model.version, "robot": robot,
                                            "source": "firmware read-back (navhd adapt read)",
                                            "blob_crc32": checked.crc32})
    written = {"checkpoint": str(ckpt_path), "blob": str(blob_path), "sha256": sha,
               "model_version": model.version, "signed": False}
    if key.is_file():
        signer = Signer.from_file(key)
        write_signature(ckpt_path, signer, model.version, FORMAT_CHECKPOINT)
        write_signature(blob_path, signer, model.version, FORMAT_FIXED_POINT)
        written["signed"] = True
    return written
