"""The fleet's zenoh key space, named once.

| key | payload | who puts |
|---|---|---|
| `navhd/<actor>/transition` | navhd_msgs/Transition | actor `<actor>`, one sample per step |
| `navhd/<actor>/telemetry` | navhd_msgs/Telemetry | actor `<actor>`, about once a second |
| `navhd/fleet/model_update` | navhd_msgs/ModelUpdate | the learner; a get answers the latest |

Actors sit in the robot's place in `navhd/<robot>/...` (docs/BRIDGE.md), so a monitoring tool
reads an actor as it reads a robot. `fleet` is the learner's chunk and no actor may take it.
"""

from __future__ import annotations

import re

ROOT = "navhd"
FLEET = "fleet"
MODEL_UPDATE = f"{ROOT}/{FLEET}/model_update"
ALL_TRANSITIONS = f"{ROOT}/*/transition"
ALL_TELEMETRY = f"{ROOT}/*/telemetry"
# One zenoh key chunk: no wildcards, no '/', no selector characters, not empty.
_NAME = re.compile(r"^[A-Za-z0-9_\-.]+$")


def check_actor_name(name: str) -> str:
    """`name` if it may name an actor, else ValueError saying why."""
    if not _NAME.match(name):
        raise ValueError(f"actor name {name!r} is not one zenoh key chunk "
                         "(use letters, digits, _ - .)")
    if name == FLEET:
        raise ValueError(f"actor name {FLEET!r} is the learner's key chunk")
    return name


def transition_key(actor: str) -> str:
    return f"{ROOT}/{check_actor_name(actor)}/transition"


def telemetry_key(actor: str) -> str:
    return f"{ROOT}/{check_actor_name(actor)}/telemetry"


def actor_of(key: str) -> str:
    """The actor chunk of `navhd/<actor>/...`; ValueError for another key."""
    parts = key.split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        raise ValueError(f"{key!r} is not a navhd/<actor>/... key")
    return parts[1]
