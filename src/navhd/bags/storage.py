"""Open rosbag2 recordings (MCAP or SQLite3, whole, split, truncated or damaged) without ROS.

What a damaged recording gives back (decided here, tested in src/test/test_bags_storage.py):
- Every message that can be read is kept: the records of an MCAP file up to the first one that is
  cut off or fails its CRC (a recorder killed mid-run leaves a file with no footer: everything up
  to its last flushed chunk is still there), the rows of a SQLite3 file up to the first unreadable
  page, and the files of a bag directory that are present.
- Each problem is written, with the file, into `Bag.damage`; the dataset readers turn that into a
  `BagWarning` (default) or a `BagError` (`on_damage="raise"`). A recording from which nothing can
  be read is always a `BagError`. Nothing is dropped silently.

Message types come from the definitions stored in the bag itself (MCAP schemas, the SQLite3
`message_definitions` table), as Foxglove and `ros2 bag` do; bags without them (Humble's SQLite3
bags) use the type store of the distro the metadata names, or Humble for metadata version 5 and
older. That matters for `sensor_msgs/Range`, which gained `variance` after Humble.
"""
from __future__ import annotations

import shutil
import sqlite3
import struct
import tempfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeAlias

import yaml
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from navhd.ros_types import typestore as navhd_typestore

BAG_SUFFIXES = (".mcap", ".db3")
# A decoded message: rosbags makes its class at run time from the definitions in the bag, so its
# fields are known only then.
Msg: TypeAlias = Any
_SQL_BATCH = 5000


class BagError(ValueError):
    """A recording that cannot be used as asked; the message names the file and the reason."""


class BagWarning(UserWarning):
    """Part of a recording could not be read; what was readable is used."""


@dataclass
class TopicData:
    """Every message of one topic, in file order.

    Attributes:
        msgtype: full type name, e.g. 'sensor_msgs/msg/Range'.
        stamps: receive (log) times, ns.
        raws: CDR bytes, one per stamp.
    """

    msgtype: str
    stamps: list[int] = field(default_factory=list)
    raws: list[bytes] = field(default_factory=list)


@dataclass
class Bag:
    """One recording read into memory.

    Attributes:
        path: what was opened (a bag folder or a single .mcap/.db3 file).
        topics: topic name -> its messages (only the types asked for are kept).
        all_topics: topic name -> type, for every topic in the recording.
        store: the type store to decode this recording's messages with.
        distro: 'jazzy' or 'humble': the sensor_msgs/Range flavour of the recording.
        damage: one line per problem met while reading.
    """

    path: Path
    topics: dict[str, TopicData]
    all_topics: dict[str, str]
    store: Typestore
    distro: str
    damage: list[str]
    other_distro_decodes: int = 0

    def decode(self, topic: str, index: int) -> Msg:
        data = self.topics[topic]
        return self.store.deserialize_cdr(data.raws[index], data.msgtype)


def expand_paths(paths: str | Path | Iterable[str | Path]) -> list[Path]:
    """One path or many -> a list of Paths (a string is one path, not a sequence of letters)."""
    if isinstance(paths, str | Path):
        paths = [paths]
    out = [Path(p) for p in paths]
    if not out:
        raise BagError("no bag paths given")
    return out


def open_bag(path: str | Path, keep_types: set[str] | None = None) -> Bag:
    """Read a recording: a bag folder (metadata.yaml + files) or one bare .mcap/.db3 file.

    Args:
        path: the recording.
        keep_types: message types whose messages are kept (None keeps every type).

    Raises:
        BagError: the path is not a recording, or nothing at all could be read from it.
    """
    path = Path(path)
    damage: list[str] = []
    meta: dict = {}
    if path.is_dir():
        files, meta = _bag_folder_files(path, damage)
    elif path.is_file() and path.suffix in BAG_SUFFIXES:
        files = [path]
    elif not path.exists():
        raise BagError(f"{path}: no such bag")
    else:
        raise BagError(f"{path}: not a rosbag2 recording (a folder, a .mcap or a .db3 file)")

    topics: dict[str, TopicData] = {}
    all_topics: dict[str, str] = {}
    definitions: dict[str, tuple[str, str]] = {}
    distro_hint = meta.get("ros_distro") or None
    with tempfile.TemporaryDirectory(prefix="navhd_bag_") as tmp:
        readable = 0
        for file in files:
            src = _decompressed(file, meta, Path(tmp), damage)
            if src is None:
                continue
            reader = _read_mcap if src.suffix == ".mcap" else _read_sqlite
            try:
                hint = reader(src, keep_types, topics, all_topics, definitions, damage, Path(tmp))
            except _Unreadable as err:
                damage.append(f"{file}: {err}")
                continue
            readable += 1
            distro_hint = distro_hint or hint
    if not readable:
        raise BagError(f"{path}: nothing readable: " + "; ".join(damage or ["no storage files"]))
    if meta.get("compression_mode") == "message":
        _decompress_messages(topics, path, damage)
    distro = _guess_distro(definitions, distro_hint, meta.get("version"))
    store = _store_from_definitions(definitions, distro, damage, path)
    return Bag(path, topics, all_topics, store, distro, damage)


class _Unreadable(Exception):
    """A storage file that yields no message at all."""


def _bag_folder_files(path: Path, damage: list[str]) -> tuple[list[Path], dict]:
    meta_path = path / "metadata.yaml"
    if not meta_path.is_file():
        files = sorted(p for p in path.iterdir() if p.suffix in BAG_SUFFIXES)
        if not files:
            raise BagError(f"{path}: a folder without metadata.yaml or any .mcap/.db3 file")
        damage.append(f"{path}: no metadata.yaml (the recording was not closed); "
                      f"reading {[f.name for f in files]} directly")
        return files, {}
    try:
        doc = yaml.safe_load(meta_path.read_text())
        info = doc["rosbag2_bagfile_information"]
        names = [Path(p).name for p in info["relative_file_paths"]]
    except (yaml.YAMLError, KeyError, TypeError) as err:
        files = sorted(p for p in path.iterdir() if p.suffix in BAG_SUFFIXES)
        damage.append(f"{meta_path}: unreadable ({err}); reading {[f.name for f in files]}")
        return files, {}
    files = []
    for name in names:
        if (path / name).is_file():
            files.append(path / name)
        else:
            damage.append(f"{path / name}: listed in metadata.yaml but missing")
    meta = {
        "version": info.get("version"),
        "ros_distro": info.get("ros_distro"),
        "compression_mode": (info.get("compression_mode") or "").lower() or None,
        "compression_format": info.get("compression_format") or None,
    }
    if meta["compression_mode"] not in (None, "none", "file", "message"):
        raise BagError(f"{path}: unknown compression mode {meta['compression_mode']!r}")
    if meta["compression_mode"] in ("file", "message") and meta["compression_format"] != "zstd":
        raise BagError(f"{path}: compression {meta['compression_format']!r} is not supported "
                       "(zstd is)")
    return files, meta


def _decompressed(file: Path, meta: dict, tmp: Path, damage: list[str]) -> Path | None:
    """File-compressed bags hold `x.mcap.zstd`: unpack next to the other temporary files."""
    if meta.get("compression_mode") != "file":
        return file
    from backports import zstd

    out = tmp / file.stem
    try:
        with file.open("rb") as raw, zstd.open(raw, "rb") as src, out.open("wb") as dst:
            shutil.copyfileobj(src, dst)
    except (OSError, zstd.ZstdError, EOFError) as err:
        damage.append(f"{file}: zstd stream cut off or corrupt ({err}); reading what unpacked")
        if not out.exists() or out.stat().st_size == 0:
            return None
    return out


def _decompress_messages(topics: dict[str, TopicData], path: Path, damage: list[str]) -> None:
    from backports import zstd

    for name, data in topics.items():
        good_stamps, good_raws = [], []
        for stamp, raw in zip(data.stamps, data.raws, strict=True):
            try:
                good_raws.append(zstd.decompress(raw))
                good_stamps.append(stamp)
            except zstd.ZstdError:
                damage.append(f"{path}: a message on {name} at {stamp} ns does not unpack")
        data.stamps, data.raws = good_stamps, good_raws


def _keep(msgtype: str, keep_types: set[str] | None) -> bool:
    return keep_types is None or msgtype in keep_types


def _read_mcap(path, keep_types, topics, all_topics, definitions, damage, _tmp) -> str | None:
    from mcap.records import Channel, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    schemas: dict[int, Schema] = {}
    channels: dict[int, tuple[str, str]] = {}
    distro = None
    count = 0
    finished = False
    with path.open("rb") as f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Message):
                    topic_type = channels.get(record.channel_id)
                    if topic_type is None:
                        damage.append(f"{path}: message on unknown channel {record.channel_id}")
                        continue
                    count += 1
                    topic, msgtype = topic_type
                    if _keep(msgtype, keep_types):
                        data = topics.setdefault(topic, TopicData(msgtype))
                        data.stamps.append(record.log_time)
                        data.raws.append(record.data)
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                    if record.data:
                        definitions.setdefault(
                            record.name, (record.encoding, record.data.decode("utf-8", "replace")))
                elif isinstance(record, Channel):
                    schema = schemas.get(record.schema_id)
                    msgtype = schema.name if schema is not None else ""
                    if record.message_encoding != "cdr":
                        damage.append(f"{path}: channel {record.topic} is "
                                      f"{record.message_encoding!r}, not CDR; skipped")
                        continue
                    channels[record.id] = (record.topic, msgtype)
                    _add_topic(all_topics, record.topic, msgtype, path)
                elif isinstance(record, Metadata) and record.name == "rosbag2":
                    distro = _distro_from_serialized(record.metadata.get("serialized_metadata"))
                elif isinstance(record, Footer):
                    finished = True
        except BagError:
            raise
        except Exception as err:  # noqa: BLE001 - any parse failure means "cut off here"
            where = f"after {count} messages"
            if not channels:
                raise _Unreadable(
                    f"not a readable MCAP file ({type(err).__name__}: {err})") from None
            damage.append(f"{path}: truncated or corrupt {where} ({type(err).__name__}: {err}); "
                          "the rest of the file is lost")
            return distro
    if not finished:
        damage.append(f"{path}: no MCAP footer after {count} messages (not closed)")
    return distro


def _distro_from_serialized(text: str | None) -> str | None:
    if not text:
        return None
    try:
        return (yaml.safe_load(text) or {}).get("ros_distro")
    except yaml.YAMLError:
        return None


def _add_topic(all_topics: dict[str, str], topic: str, msgtype: str, path: Path) -> None:
    known = all_topics.setdefault(topic, msgtype)
    if known != msgtype:
        raise BagError(f"{path}: topic {topic} carries two types, {known} and {msgtype}")


def _read_sqlite(path, keep_types, topics, all_topics, definitions, damage, tmp) -> str | None:
    db = path
    # A recorder killed mid-write leaves a hot journal; sqlite must roll it back, which needs a
    # writable copy (the original is never modified).
    if any(path.with_name(path.name + s).exists() for s in ("-journal", "-wal")):
        db = tmp / f"copy_{path.name}"
        for suffix in ("", "-journal", "-wal", "-shm"):
            if path.with_name(path.name + suffix).exists():
                shutil.copy(path.with_name(path.name + suffix), db.with_name(db.name + suffix))
        uri = f"file:{db}"
    else:
        uri = f"file:{db}?mode=ro"
    try:
        conn = sqlite3.connect(uri, uri=True)
    except sqlite3.Error as err:
        raise _Unreadable(f"cannot open as SQLite ({err})") from None
    try:
        try:
            rows = conn.execute("SELECT id, name, type FROM topics").fetchall()
        except sqlite3.Error as err:
            raise _Unreadable(f"not a readable rosbag2 SQLite3 file ({err})") from None
        ids: dict[int, tuple[str, str]] = {}
        for topic_id, name, msgtype in rows:
            _add_topic(all_topics, name, msgtype, path)
            ids[topic_id] = (name, msgtype)
        distro = None
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if "message_definitions" in tables:
            for msgtype, enc, text in conn.execute(
                    "SELECT topic_type, encoding, encoded_message_definition "
                    "FROM message_definitions"):
                if text:
                    definitions.setdefault(msgtype, (enc, text))
        if "schema" in tables:
            row = conn.execute("SELECT ros_distro FROM schema").fetchone()
            distro = row[0] if row else None
        wanted = [i for i, (_n, t) in ids.items() if _keep(t, keep_types)]
        _read_sqlite_rows(conn, path, ids, wanted, topics, damage)
        return distro
    finally:
        conn.close()


def _read_sqlite_rows(conn, path, ids, wanted, topics, damage) -> None:
    """Rows in id order, a batch at a time, so a bad page loses only what lies beyond it."""
    if not wanted:
        return
    marks = ",".join("?" * len(wanted))
    last = -1
    count = 0
    while True:
        try:
            batch = conn.execute(
                f"SELECT id, topic_id, timestamp, data FROM messages WHERE id > ? "  # noqa: S608
                f"AND topic_id IN ({marks}) ORDER BY id LIMIT {_SQL_BATCH}",
                (last, *wanted)).fetchall()
        except sqlite3.DatabaseError as err:
            damage.append(f"{path}: unreadable after {count} messages ({err}); the rest is lost")
            return
        if not batch:
            return
        for row_id, topic_id, stamp, data in batch:
            name, msgtype = ids[topic_id]
            entry = topics.setdefault(name, TopicData(msgtype))
            entry.stamps.append(int(stamp))
            entry.raws.append(bytes(data))
            last = row_id
        count += len(batch)


def _guess_distro(definitions: dict[str, tuple[str, str]], hint: str | None,
                  version: int | None) -> str:
    """'humble' or 'jazzy': which sensor_msgs/Range the recording's bytes follow."""
    text = definitions.get("sensor_msgs/msg/Range", (None, None))[1]
    if text is not None:
        first = text.split("=" * 80)[0]
        return "jazzy" if any(line.split()[1:2] == ["variance"]
                              for line in first.splitlines() if line.strip()) else "humble"
    if hint and hint.lower() in ("foxy", "galactic", "humble"):
        return "humble"
    if hint and hint.lower() not in ("rosbags", "navhd"):
        return "jazzy"
    if version is not None and int(version) <= 5:  # Humble's rosbag2 writes version 5
        return "humble"
    return "jazzy"


def _store_from_definitions(definitions: dict[str, tuple[str, str]], distro: str,
                            damage: list[str], path: Path) -> Typestore:
    """The bag's own definitions first; the distro's store (with navhd_msgs) for the rest."""
    base = navhd_typestore(distro)
    if not definitions:
        return base
    types: dict = {}
    for msgtype, (encoding, text) in definitions.items():
        try:
            if encoding == "ros2idl":
                for part in text.split("=" * 80 + "\n")[1:] or [text]:
                    types.update(get_types_from_idl(part.split("\n", 1)[-1]))
            else:
                types.update(get_types_from_msg(text, msgtype))
        except Exception as err:  # noqa: BLE001 - a bad definition falls back to the base store
            damage.append(f"{path}: definition of {msgtype} unparsable ({err}); "
                          f"using the {distro} one")
    store = get_typestore(Stores.EMPTY)
    store.register(types)
    store.register({k: v for k, v in base.fielddefs.items() if k not in store.fielddefs})
    return store


def iter_decoded(bag: Bag, topic: str) -> Iterator[tuple[int, Msg | None]]:
    """(receive time ns, message or None when the bytes do not decode) for one topic."""
    data = bag.topics.get(topic)
    if data is None:
        return
    other = navhd_typestore("humble" if bag.distro == "jazzy" else "jazzy")
    for stamp, raw in zip(data.stamps, data.raws, strict=True):
        try:
            yield stamp, bag.store.deserialize_cdr(raw, data.msgtype)
            continue
        except _DECODE_ERRORS:
            pass
        # Metadata can lie (a Humble bag re-indexed by a newer tool): try the other Range flavour
        # before calling the bytes invalid, and count it so the caller can see it happened.
        try:
            msg = other.deserialize_cdr(raw, data.msgtype)
        except _DECODE_ERRORS:
            yield stamp, None
            continue
        bag.other_distro_decodes += 1
        yield stamp, msg


_DECODE_ERRORS = (struct.error, IndexError, ValueError, UnicodeDecodeError, KeyError,
                  AssertionError)
