"""Fleet payloads as CDR, through rosbags and the navhd_msgs definitions (`navhd.ros_types`).

The bytes are those `rclpy.serialization.serialize_message` makes (padding aside), so a ROS
tool, a bag, or `deserialize_message` reads them; no rclpy is needed here.

A Transition's `header.frame_id` names its stream, `<incarnation>/env<i>`: the actor's vector-env
row it came from, and which run of the actor process (a restarted actor is a new incarnation).
`episode` and `step` count within that stream, which is what the learner's loss count reads.
"""

from __future__ import annotations

import dataclasses
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from navhd.learn.data import TransitionArrays
from navhd.model_gate import Update
from navhd.ros_types import typestore

TRANSITION = "navhd_msgs/msg/Transition"
MODEL_UPDATE = "navhd_msgs/msg/ModelUpdate"
TELEMETRY = "navhd_msgs/msg/Telemetry"
FORMAT_CHECKPOINT = 1  # ModelUpdate.FORMAT_CHECKPOINT
MAX_STATE = 128  # float32[<=128] in Transition.msg


class CodecError(ValueError):
    """A payload that is not the CDR of the expected message."""


def _types() -> tuple[Any, Any, Any]:
    ts = typestore()
    return ts, ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]


def _header(stamp_ns: int, frame_id: str = "") -> Any:
    _, header, time = _types()
    return header(stamp=time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000),
                  frame_id=frame_id)


def _decode(payload: bytes, typename: str) -> Any:
    try:
        return typestore().deserialize_cdr(payload, typename)
    except Exception as exc:  # noqa: BLE001 (rosbags raises several kinds on garbage)
        raise CodecError(f"not a CDR {typename.rsplit('/', 1)[-1]}: {exc}") from None


def stream_id(incarnation: str, env: int) -> str:
    return f"{incarnation}/env{env}"


@dataclass(frozen=True)
class Received:
    """One decoded Transition, with the stream it belongs to."""

    incarnation: str
    env: int
    episode: int
    step: int
    state: np.ndarray
    action: int
    reward: float
    next_state: np.ndarray
    terminated: bool
    truncated: bool


def encode_transitions(batch: TransitionArrays, envs: np.ndarray, episodes: np.ndarray,
                       steps: np.ndarray, incarnation: str, stamp_ns: int) -> list[bytes]:
    """One CDR Transition per row of `batch`; envs, episodes, steps [B] name each row's stream.

    Raises:
        ValueError: a state wider than Transition.msg allows, or rows of unequal counts.
    """
    n = len(batch.actions)
    if not len(envs) == len(episodes) == len(steps) == n:
        raise ValueError(f"{n} transitions but {len(envs)} envs, {len(episodes)} episodes, "
                         f"{len(steps)} steps")
    if n and batch.obs.shape[1] > MAX_STATE:
        raise ValueError(f"states of {batch.obs.shape[1]} values; Transition holds {MAX_STATE}")
    ts, _, _ = _types()
    cls = ts.types[TRANSITION]
    obs = np.asarray(batch.obs, np.float32)
    nxt = np.asarray(batch.next_obs, np.float32)
    out = []
    for i in range(n):
        msg = cls(header=_header(stamp_ns, stream_id(incarnation, int(envs[i]))),
                  state=obs[i], action=int(batch.actions[i]), reward=float(batch.rewards[i]),
                  next_state=nxt[i], terminated=bool(batch.terminated[i]),
                  truncated=bool(batch.truncated[i]), episode=int(episodes[i]),
                  step=int(steps[i]))
        out.append(bytes(ts.serialize_cdr(msg, TRANSITION)))
    return out


def decode_transition(payload: bytes) -> Received:
    """Raises CodecError for bytes that are not a Transition with a fleet stream id."""
    m = _decode(payload, TRANSITION)
    incarnation, _, env = str(m.header.frame_id).rpartition("/env")
    if not incarnation or not env.isdigit():
        raise CodecError(f"Transition frame_id {m.header.frame_id!r} is not <incarnation>/env<i>")
    return Received(incarnation, int(env), int(m.episode), int(m.step),
                    np.asarray(m.state, np.float32), int(m.action), float(m.reward),
                    np.asarray(m.next_state, np.float32), bool(m.terminated), bool(m.truncated))


def to_arrays(rows: list[Received], width: int) -> tuple[TransitionArrays, int]:
    """Rows -> TransitionArrays of the rows `width` wide, and how many had another width."""
    good = [r for r in rows if len(r.state) == width and len(r.next_state) == width]
    if not good:
        empty = np.zeros((0, width), np.float32)
        return TransitionArrays(empty, np.zeros(0, np.int64), np.zeros(0, np.float32),
                                empty.copy(), np.zeros(0, bool), np.zeros(0, bool)), len(rows)
    return TransitionArrays(
        obs=np.stack([r.state for r in good]),
        actions=np.array([r.action for r in good], np.int64),
        rewards=np.array([r.reward for r in good], np.float32),
        next_obs=np.stack([r.next_state for r in good]),
        terminated=np.array([r.terminated for r in good], bool),
        truncated=np.array([r.truncated for r in good], bool),
    ), len(rows) - len(good)


def encode_model_update(version: int, data: bytes, stamp_ns: int, key_id: str = "",
                        signature: bytes = b"", fmt: int = FORMAT_CHECKPOINT) -> bytes:
    ts, _, _ = _types()
    msg = ts.types[MODEL_UPDATE](
        header=_header(stamp_ns), model_version=version, format=fmt,
        data=np.frombuffer(data, np.uint8), crc32=zlib.crc32(data), key_id=key_id,
        signature=np.frombuffer(signature, np.uint8))
    return bytes(ts.serialize_cdr(msg, MODEL_UPDATE))


def decode_model_update(payload: bytes, origin: str) -> Update:
    """The ModelUpdate as the model gate takes it (nothing of the model is parsed)."""
    return Update.from_msg(_decode(payload, MODEL_UPDATE), origin=origin)


@dataclass(frozen=True)
class ActorTelemetry:
    """An actor's health as navhd_msgs/Telemetry carries it (the fields' fleet meaning)."""

    uptime_ms: int
    step_period: float  # loop_period: s per vector step since the last report
    transitions_put: int  # frames_received
    transitions_not_put: int  # frames_dropped: puts zenoh refused
    model_version: int


def encode_telemetry(t: ActorTelemetry, stamp_ns: int) -> bytes:
    ts, _, _ = _types()
    u32 = 2**32 - 1
    cls = ts.types[TELEMETRY]
    given = dict(
        header=_header(stamp_ns), uptime_ms=min(t.uptime_ms, u32), loop_period=t.step_period,
        frames_received=min(t.transitions_put, u32),
        frames_dropped=min(t.transitions_not_put, u32), model_version=t.model_version)
    # The robot's fields (inference counts, CRC errors, the fail-safe's counters and stop_reason)
    # mean nothing for an actor: 0, whichever of them this navhd_msgs defines.
    zeros = {f.name: 0 for f in dataclasses.fields(cls)
             if f.name not in given and f.default is dataclasses.MISSING}
    return bytes(ts.serialize_cdr(cls(**given, **zeros), TELEMETRY))


def decode_telemetry(payload: bytes) -> ActorTelemetry:
    m = _decode(payload, TELEMETRY)
    return ActorTelemetry(int(m.uptime_ms), float(m.loop_period), int(m.frames_received),
                          int(m.frames_dropped), int(m.model_version))
