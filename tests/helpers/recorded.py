"""What a recorder_node has put on disk so far, read while it is still recording.

recorder_node flushes every `flush_interval` s (an MCAP chunk closed, a SQLite3 commit), and
navhd.bags reads unclosed bags, so a test can wait until a message is on disk instead of
sleeping and hoping the recorder has caught up.
"""

from __future__ import annotations

from pathlib import Path


def recorded(bag: Path, topics: dict[str, type]) -> dict[str, list]:
    """topic (absolute name) -> its messages in `bag` now, deserialized as the type given; empty
    lists while nothing is readable yet."""
    from rclpy.serialization import deserialize_message

    from navhd.bags import open_bag

    try:
        held = open_bag(bag).topics
    except Exception:  # noqa: BLE001
        # A bag mid-write can be caught between any two writes; the tests' final reads, of the
        # closed bag, are the strict ones.
        held = {}
    return {
        topic: [deserialize_message(raw, msg_type) for raw in held[topic].raws]
        if topic in held else []
        for topic, msg_type in topics.items()
    }
