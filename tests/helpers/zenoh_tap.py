"""A zenoh peer in the test process, connected to bridge_node's zenoh session."""

from __future__ import annotations

import time


class ZenohTap:
    """Keeps every sample of navhd/<robot>/** with its arrival time; `z` puts commands."""

    def __init__(self, endpoint: str, robot: str) -> None:
        from navhd.bridge import KeySpace
        from navhd.bridge.zenoh_mirror import ZenohMirror, zenoh_config

        self.keys = KeySpace(robot)
        self.samples: list[tuple[float, str, bytes]] = []
        self.closed = False
        self.z = ZenohMirror(zenoh_config("peer", connect=[endpoint], multicast_scouting=False))
        self.z.subscribe(self.keys.all, lambda k, p: self.samples.append((time.monotonic(), k, p)))

    def decoded(self, key: str, msg_type) -> list:
        """The samples of one key, deserialized as msg_type (CDR, as on DDS)."""
        from rclpy.serialization import deserialize_message

        return [deserialize_message(p, msg_type) for _, k, p in list(self.samples) if k == key]

    def put(self, key: str, msg) -> None:
        """Publish msg (an rclpy message) on key as CDR."""
        from rclpy.serialization import serialize_message

        self.z.put(key, serialize_message(msg))

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.z.close()
