"""A client of the Foxglove WebSocket protocol (subprotocol `foxglove.sdk.v1`), for tests.

It does what Foxglove does on "Open connection": reads the server's `serverInfo` and
`advertise` (JSON text frames), subscribes to the channels it wants by topic, and decodes the
binary `messageData` frames (opcode 1, subscription id u32 LE, log time u64 LE, payload) with
the schema each channel advertised: protobuf from its FileDescriptorSet, JSON as JSON. It runs
in a thread of its own (the `websockets` asyncio client) and keeps every message it decodes.
"""

from __future__ import annotations

import asyncio
import base64
import json
import struct
import threading
from dataclasses import dataclass
from typing import Any

import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01


@dataclass
class Received:
    topic: str
    log_time_ns: int
    data: Any  # a protobuf message (its fields as in the .proto), or the JSON's dict


def protobuf_decoder(schema_name: str, schema_b64: str):
    """bytes -> the protobuf message, for a channel whose schema is a base64 FileDescriptorSet."""
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:  # listed dependencies first, as the protocol's servers send them
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))
    return cls.FromString


class FoxgloveClient:
    """Connect to `url`, subscribe to `topics`, collect until `stop()` or the server closes."""

    def __init__(self, url: str, topics: set[str]) -> None:
        self.url, self.topics = url, topics
        self.server_info: dict | None = None
        self.channels: dict[str, dict] = {}
        self.received: list[Received] = []
        self.error: BaseException | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> FoxgloveClient:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def messages(self, topic: str) -> list[Received]:
        with self._lock:
            return [m for m in self.received if m.topic == topic]

    def _run(self) -> None:
        try:
            asyncio.run(self._session())
        except BaseException as exc:  # noqa: BLE001 - reported to the test through self.error
            self.error = exc

    async def _connect(self):
        while not self._stop.is_set():  # the server comes up with the demo: retry until then
            try:
                return await websockets.connect(self.url, subprotocols=[SUBPROTOCOL],
                                                max_size=None, open_timeout=5)
            except OSError:
                await asyncio.sleep(0.2)
        return None

    async def _session(self) -> None:
        ws = await self._connect()
        if ws is None:
            return
        decoders, by_subscription = {}, {}
        async with ws:
            while not self._stop.is_set():
                try:
                    frame = await asyncio.wait_for(ws.recv(), timeout=0.5)
                except TimeoutError:
                    continue
                except websockets.ConnectionClosed:
                    return
                if isinstance(frame, str):
                    await self._on_text(ws, json.loads(frame), decoders, by_subscription)
                elif frame[0] == MESSAGE_DATA:
                    sub, log_time = struct.unpack_from("<IQ", frame, 1)
                    topic = by_subscription[sub]
                    data = decoders[topic](frame[13:])
                    with self._lock:
                        self.received.append(Received(topic, log_time, data))

    async def _on_text(self, ws, msg: dict, decoders: dict, by_subscription: dict) -> None:
        if msg["op"] == "serverInfo":
            self.server_info = msg
        elif msg["op"] == "advertise":
            wanted = []
            for channel in msg["channels"]:
                topic = channel["topic"]
                self.channels[topic] = channel
                if topic not in self.topics or topic in decoders:
                    continue
                if channel["encoding"] == "protobuf":
                    decoders[topic] = protobuf_decoder(channel["schemaName"], channel["schema"])
                elif channel["encoding"] == "json":
                    decoders[topic] = json.loads
                else:
                    raise ValueError(f"{topic}: no decoder for encoding {channel['encoding']}")
                sub = len(by_subscription) + 1
                by_subscription[sub] = topic
                wanted.append({"id": sub, "channelId": channel["id"]})
            if wanted:
                await ws.send(json.dumps({"op": "subscribe", "subscriptions": wanted}))
