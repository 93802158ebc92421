"""A rosbag2 writer for raw CDR messages (what `ros2 bag record` does, without rosbag2).

`BagRecorder` wraps rosbags' writer with what recording live topics needs:
- the message definitions come from the navhd type store (navhd_msgs from its .msg files, the
  standard types from rosbags' Jazzy store), so readers (ours, `ros2 bag`, Foxglove, the `mcap`
  package) decode without a ROS install;
- it closes cleanly on any way out of the `with` block, Ctrl-C included (rosbags alone would
  abort and leave a bag without metadata or MCAP summary), and on SIGTERM when the owner calls
  `close()` from its handler;
- `flush()` (and `flush_interval`, checked on every write) puts what has been written on disk, so a
  recorder killed with SIGKILL loses at most the last interval: the MCAP chunk is closed and
  written, the SQLite3 transaction committed. `navhd.bags` reads such unclosed bags;
- every message is checksummed, so damage on disk is found rather than trained on
  (`navhd.bags.storage` checks): MCAP is written by the `mcap` package's writer (rosbags' own
  leaves the chunk CRC at 0, "not computed"), with the CRC-32 of every chunk and of the data
  section, into the same rosbag2 folder (rosbags still writes metadata.yaml); SQLite3 gets a
  `navhd.bags.storage.SQLITE_CRC_TABLE` with the CRC-32 of each message, in its transaction.
"""
from __future__ import annotations

import re
import threading
import time
import zlib
from importlib.metadata import version
from pathlib import Path
from types import TracebackType
from typing import Any

from mcap.writer import CompressionType
from mcap.writer import Writer as McapFileWriter
from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    MessageDefinitionFormat,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

from navhd.bags.storage import SQLITE_CRC_TABLE
from navhd.ros_types import typestore

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
MCAP_CHUNK_SIZE = 1 << 20  # bytes; rosbags' and rosbag2's default


class McapStorage:
    """rosbags' storage-writer interface over the `mcap` package's writer (chunk CRCs).

    What rosbags' MCAP writer writes, the same way: profile 'ros2', ros2msg/ros2idl schemas, CDR
    channels with their `offered_qos_profiles`, the 'rosbag2' metadata record; plus the CRCs.
    """

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        if compression not in (CompressionMode.NONE, CompressionMode.STORAGE):
            raise RecorderError(f"MCAP storage cannot do {compression.name} compression")
        self.path = path / f"{path.name}.mcap"
        self._file = self.path.open("xb")
        self._writer = McapFileWriter(
            self._file, chunk_size=MCAP_CHUNK_SIZE,
            compression=(CompressionType.ZSTD if compression == CompressionMode.STORAGE
                         else CompressionType.NONE),
            enable_crcs=True, enable_data_crcs=True)
        self._writer.start(profile="ros2", library=f"navhd, mcap-{version('mcap')}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[int, int] = {}
        self.ros_distro = "jazzy"  # set by the writer before close()

    def add_msgtype(self, connection: Connection) -> None:
        fmt = connection.msgdef.format
        self._schemas[connection.msgtype] = self._writer.register_schema(
            connection.msgtype, "ros2msg" if fmt == MessageDefinitionFormat.MSG else "ros2idl",
            connection.msgdef.data.encode())

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        assert isinstance(connection.ext, ConnectionExtRosbag2)
        self._channels[connection.id] = self._writer.register_channel(
            connection.topic, connection.ext.serialization_format,
            self._schemas[connection.msgtype], {"offered_qos_profiles": offered_qos_profiles})

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        self._writer.add_message(self._channels[connection.id], log_time=timestamp,
                                 data=bytes(data), publish_time=timestamp)

    def flush(self) -> None:
        """Close the chunk in progress and hand the bytes to the OS."""
        self._writer.flush()

    def close(self, version: int, metadata: str) -> None:
        del version  # the metadata text carries it
        self._writer.add_metadata("rosbag2", {
            "serialized_metadata": name_distro(metadata, self.ros_distro)})
        self._writer.finish()
        self._file.close()

    def abort(self) -> None:
        self._file.close()


class Sqlite3Storage(Sqlite3Writer):
    """rosbags' SQLite3 writer, plus the CRC-32 of each message in `SQLITE_CRC_TABLE`."""

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        super().__init__(path, compression)
        self.conn.execute(f"CREATE TABLE {SQLITE_CRC_TABLE}("
                          "message_id INTEGER PRIMARY KEY, crc32 INTEGER NOT NULL)")
        self.ros_distro = "jazzy"  # set by the writer before close()

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        super().write(connection, timestamp, data)
        self.cursor.execute(f"INSERT INTO {SQLITE_CRC_TABLE} VALUES(?, ?)",  # noqa: S608
                            (self.cursor.lastrowid, zlib.crc32(data)))

    def flush(self) -> None:
        self.conn.commit()

    def close(self, version: int, metadata: str) -> None:
        super().close(version, name_distro(metadata, self.ros_distro))


class _Writer(Writer):
    """rosbags' writer, with the metadata naming the ROS distro of the definitions, not
    'rosbags' (tools show it as the bag's distro)."""

    STORAGE_PLUGINS = {StoragePlugin.MCAP: McapStorage, StoragePlugin.SQLITE3: Sqlite3Storage}
    ros_distro = "jazzy"

    def close(self) -> None:
        if isinstance(self.storage, McapStorage | Sqlite3Storage):  # its copy of the metadata
            self.storage.ros_distro = self.ros_distro
        super().close()
        self.metapath.write_text(name_distro(self.metapath.read_text(), self.ros_distro))


def name_distro(metadata: str, distro: str) -> str:
    """rosbag2 metadata YAML with `ros_distro: distro` where rosbags wrote its own name."""
    return re.sub(r"^(\s*)ros_distro: rosbags$", rf"\g<1>ros_distro: {distro}", metadata,
                  flags=re.MULTILINE)


class RecorderError(RuntimeError):
    """A recorder used out of order (unknown topic, closed bag) or a type it cannot describe."""


def qos_for_bag(qos: Any) -> list[Qos]:
    """rosbag2's offered_qos_profiles entry for an rclpy QoSProfile (or a rosbags Qos, or None).

    Duck-typed on the profile's policy values so this module needs no rclpy.
    """
    if qos is None:
        return []
    if isinstance(qos, Qos):
        return [qos]
    zero = QosTime(0, 0)

    def policy(value, enum):
        return enum(int(getattr(value, "value", value)))

    return [Qos(
        history=policy(qos.history, QosHistory),
        depth=int(qos.depth),
        reliability=policy(qos.reliability, QosReliability),
        durability=policy(qos.durability, QosDurability),
        deadline=zero, lifespan=zero,
        liveliness=policy(qos.liveliness, QosLiveliness),
        liveliness_lease_duration=zero,
        avoid_ros_namespace_conventions=bool(qos.avoid_ros_namespace_conventions),
    )]


class BagRecorder:
    """Write raw CDR messages to a new rosbag2 bag folder.

    Args:
        path: the bag folder to create (must not exist).
        storage: "mcap" or "sqlite3".
        distro: type store for the message definitions ("jazzy"; "humble" writes Humble's
            sensor_msgs/Range, for tests of foreign bags).
        flush_interval: s between automatic flushes (None: only on close / `flush()`).

    Example:
        with BagRecorder("run1", storage="mcap") as bag:
            bag.add_topic("/microbot/action", "navhd_msgs/msg/Action")
            bag.write("/microbot/action", time.time_ns(), bytes(serialize_message(msg)))
    """

    def __init__(self, path: str | Path, storage: str = "mcap", *, distro: str = "jazzy",
                 flush_interval: float | None = 1.0) -> None:
        if storage not in STORAGES:
            raise ValueError(f"storage must be one of {sorted(STORAGES)}, got {storage!r}")
        self.path = Path(path)
        self.storage = storage
        self.store = typestore(distro)
        self.flush_interval = flush_interval
        self.counts: dict[str, int] = {}
        self._writer = _Writer(self.path, version=9, storage_plugin=STORAGES[storage])
        self._writer.ros_distro = distro
        self._connections: dict[str, Connection] = {}
        self._lock = threading.Lock()  # writes come from executor threads, close from a signal
        self._open = False
        self._closed = False
        self._last_flush = time.monotonic()

    # ------------------------------------------------------------ lifecycle
    def open(self) -> BagRecorder:
        self._writer.open()
        self._open = True
        return self

    def close(self) -> None:
        """Write the index and metadata.yaml; safe to call twice."""
        with self._lock:
            if self._open and not self._closed:
                self._closed = True
                self._writer.close()

    def __enter__(self) -> BagRecorder:
        return self.open()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        # Close, not abort, whatever ended the block: what was recorded is worth keeping.
        self.close()

    @property
    def closed(self) -> bool:
        return self._closed

    # ------------------------------------------------------------ writing
    def add_topic(self, name: str, msgtype: str, qos: Any = None) -> None:
        """Declare a topic before writing to it.

        Args:
            name: full topic name, e.g. '/microbot/range_array'.
            msgtype: 'pkg/msg/Type', known to the type store (navhd_msgs and the standard types).
            qos: the publisher's QoS (rclpy QoSProfile or rosbags Qos), kept for playback.
        """
        self._check_open()
        if name in self._connections:
            raise RecorderError(f"topic {name} was already added")
        if msgtype not in self.store.fielddefs:
            raise RecorderError(f"no message definition for {msgtype} (topic {name})")
        with self._lock:
            self._connections[name] = self._writer.add_connection(
                name, msgtype, typestore=self.store, offered_qos_profiles=qos_for_bag(qos))
            self.counts[name] = 0

    def has_topic(self, name: str) -> bool:
        return name in self._connections

    def write(self, topic: str, stamp_ns: int, cdr_bytes: bytes | memoryview) -> None:
        """Append one message: `stamp_ns` is its receive time, `cdr_bytes` its CDR encoding."""
        self._check_open()
        conn = self._connections.get(topic)
        if conn is None:
            raise RecorderError(f"write to {topic} before add_topic")
        with self._lock:
            if self._closed:  # a message arriving while a signal handler closes the bag
                return
            self._writer.write(conn, int(stamp_ns), bytes(cdr_bytes))
            self.counts[topic] += 1
            if (self.flush_interval is not None
                    and time.monotonic() - self._last_flush >= self.flush_interval):
                self._flush_locked()

    def flush(self) -> None:
        """Put everything written so far on disk (an MCAP chunk, a SQLite3 commit)."""
        with self._lock:
            if self._open and not self._closed:
                self._flush_locked()

    def _flush_locked(self) -> None:
        # rosbags' Writer has no flush(); its `storage` is one of ours, which do.
        storage = self._writer.storage
        if not isinstance(storage, McapStorage | Sqlite3Storage):
            raise RecorderError(f"{self.path}: cannot flush storage {storage!r}")
        storage.flush()
        self._last_flush = time.monotonic()

    def _check_open(self) -> None:
        if not self._open or self._closed:
            raise RecorderError(f"{self.path}: the recorder is not open")
