"""Open rosbag2 recordings (MCAP or SQLite3, whole, split, truncated or damaged) without ROS.

What a damaged recording gives back (decided here, tested in src/test/test_bags_storage.py and
src/test/test_bag_integrity.py):
- Every message that can be read and verified is kept: the MCAP records up to the first one that
  is cut off (a recorder killed mid-run leaves a file with no footer: everything up to its last
  flushed chunk is still there), less every chunk that fails its CRC-32 (skipped whole: its bytes
  are not what was written); the SQLite3 rows up to the first unreadable page, less every row that
  fails its CRC-32 (`SQLITE_CRC_TABLE`); and the files of a bag directory that are present.
- Each problem is written, with the file, into `Bag.damage`; the dataset readers turn that into a
  `BagWarning` (default) or a `BagError` (`on_damage="raise"`). A recording from which nothing can
  be read is always a `BagError`. Nothing is dropped silently.

Checksums (`navhd.recorder` writes them): MCAP chunks carry the CRC-32 of their uncompressed
records (the MCAP spec's own field; `ros2 bag`, Foxglove and the `mcap` tools check it too), and
the data section its CRC-32. SQLite3 has no checksum of its own (its page checks find broken
b-trees, not a flipped byte inside a BLOB), so the recorder adds a `SQLITE_CRC_TABLE` with the
CRC-32 of each message's bytes, written in the same transaction as the message; rosbag2 ignores
tables it does not know. Files without checksums (older recorders, other tools; an MCAP chunk
CRC of 0 means "not computed") are read unverified and named in `Bag.unchecked`.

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
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeAlias

import yaml
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from navhd.ros_types import typestore as navhd_typestore

BAG_SUFFIXES = (".mcap", ".db3")
# A decoded message: rosbags makes its class at run time from the definitions in the bag, so its
# fields are known only then.
Msg: TypeAlias = Any
_SQL_BATCH = 5000
# message id -> CRC-32 of its `data`: the checksum SQLite3 bags lack (written by navhd.recorder).
SQLITE_CRC_TABLE = "navhd_message_crc32"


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
        unchecked: one line per file whose records carry no checksum (read unverified).
    """

    path: Path
    topics: dict[str, TopicData]
    all_topics: dict[str, str]
    store: Typestore
    distro: str
    damage: list[str]
    other_distro_decodes: int = 0
    unchecked: list[str] = field(default_factory=list)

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
    unchecked: list[str] = []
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
                hint = reader(src, keep_types, topics, all_topics, definitions, damage, Path(tmp),
                              unchecked)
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
    return Bag(path, topics, all_topics, store, distro, damage, unchecked=unchecked)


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


def _read_mcap(path, keep_types, topics, all_topics, definitions, damage, _tmp,
               unchecked) -> str | None:
    from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk

    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    # Messages are matched to their channel at the end: a channel defined in a chunk that fails
    # its CRC is still known from the summary, when the file has one.
    messages: list[Message] = []
    distro = None
    finished = cut = False
    data_crc = 0
    chunks = {"bad": 0, "crc": 0, "no_crc": 0}
    loose = 0  # messages outside any chunk: nothing checks them but the data section CRC

    def take(record) -> None:
        nonlocal distro, loose
        if isinstance(record, Message):
            messages.append(record)
        elif isinstance(record, Schema):
            schemas.setdefault(record.id, record)
        elif isinstance(record, Channel):
            channels.setdefault(record.id, record)
        elif isinstance(record, Metadata) and record.name == "rosbag2":
            distro = _distro_from_serialized(record.metadata.get("serialized_metadata"))

    with path.open("rb") as f:
        try:
            for record in StreamReader(f, emit_chunks=True).records:
                if isinstance(record, Chunk):
                    inner = _chunk_records(record, path, damage, breakup_chunk)
                    if inner is None:
                        chunks["bad"] += 1
                        continue
                    chunks["crc" if record.uncompressed_crc else "no_crc"] += 1
                    for r in inner:
                        take(r)
                elif isinstance(record, Message):
                    loose += 1
                    take(record)
                elif isinstance(record, DataEnd):
                    data_crc = record.data_section_crc
                elif isinstance(record, Footer):
                    finished = True
                else:
                    take(record)
        except BagError:
            raise
        except Exception as err:  # noqa: BLE001 - any parse failure means "cut off here"
            if not channels and not messages:
                raise _Unreadable(
                    f"not a readable MCAP file ({type(err).__name__}: {err})") from None
            damage.append(f"{path}: truncated or corrupt after {len(messages)} messages "
                          f"({type(err).__name__}: {err}); the rest of the file is lost")
            cut = True
    if data_crc and not chunks["bad"] and finished:
        _check_data_section(path, data_crc, damage)
    plain = [f"{chunks['no_crc']} of {sum(chunks.values())} chunks"] if chunks["no_crc"] else []
    plain += [f"{loose} messages outside chunks"] if loose and not data_crc else []
    if plain:
        unchecked.append(f"{path}: {' and '.join(plain)} carry no CRC; read unverified")
    if not finished and not cut:
        damage.append(f"{path}: no MCAP footer after {len(messages)} messages (not closed)")
    _mcap_topics(path, messages, schemas, channels, keep_types, topics, all_topics,
                 definitions, damage)
    return distro


def _chunk_records(chunk, path: Path, damage: list[str], breakup_chunk) -> list | None:
    """The records of a chunk whose CRC-32 holds (or that has none); None, and a damage line,
    for one whose bytes are not what was written."""
    from mcap.records import Message

    try:
        return breakup_chunk(chunk, validate_crc=True)
    except Exception as err:  # noqa: BLE001 - a CRC mismatch, or bytes that do not unpack
        try:  # how much is lost, if the damaged bytes still parse
            lost = str(sum(isinstance(r, Message) for r in breakup_chunk(chunk)))
        except Exception:  # noqa: BLE001
            lost = "all the"
        damage.append(f"{path}: a chunk fails its check ({err}); its {lost} messages, logged "
                      f"{chunk.message_start_time}..{chunk.message_end_time} ns, skipped")
        return None


def _check_data_section(path: Path, want: int, damage: list[str]) -> None:
    """The data section's CRC-32, over the file's bytes: it covers what the chunk CRCs do not
    (chunk headers, the rosbag2 metadata record, the message indexes)."""
    size = path.stat().st_size
    with path.open("rb") as f:
        # The MCAP spec's fixed layout: ... DataEnd (0x0F, length 4, crc) [summary] Footer
        # (0x02, length 20: summary_start, summary_offset_start, summary_crc) magic.
        f.seek(max(size - 8 - 29, 0))
        footer = f.read(29)
        if len(footer) != 29 or footer[:9] != b"\x02" + struct.pack("<Q", 20):
            return  # damage of the tail is found by the record parser
        summary_start = struct.unpack_from("<Q", footer, 9)[0]
        data_end = (summary_start or size - 8 - 29) - 13
        f.seek(max(data_end, 0))
        if f.read(9) != b"\x0f" + struct.pack("<Q", 4):
            return  # a padded DataEnd record: nowhere to start from
        f.seek(0)
        crc, left = 0, data_end
        while left > 0 and (block := f.read(min(left, 1 << 20))):
            crc = zlib.crc32(block, crc)
            left -= len(block)
    if crc != want:
        damage.append(f"{path}: the data section fails its CRC-32 outside the message chunks, "
                      "which all pass theirs (chunk headers, message indexes or metadata)")


def _mcap_topics(path, messages, schemas, channels, keep_types, topics, all_topics, definitions,
                 damage) -> None:
    from mcap.records import Channel

    for schema in schemas.values():
        if schema.data:
            definitions.setdefault(schema.name, (schema.encoding,
                                                 schema.data.decode("utf-8", "replace")))
    known: dict[int, tuple[str, str]] = {}
    for channel in channels.values():
        assert isinstance(channel, Channel)
        schema = schemas.get(channel.schema_id)
        msgtype = schema.name if schema is not None else ""
        if channel.message_encoding != "cdr":
            damage.append(f"{path}: channel {channel.topic} is {channel.message_encoding!r}, "
                          "not CDR; skipped")
            continue
        known[channel.id] = (channel.topic, msgtype)
        _add_topic(all_topics, channel.topic, msgtype, path)
    lost: dict[int, int] = {}
    for message in messages:
        topic_type = known.get(message.channel_id)
        if topic_type is None:
            if message.channel_id not in channels:
                lost[message.channel_id] = lost.get(message.channel_id, 0) + 1
            continue
        topic, msgtype = topic_type
        if _keep(msgtype, keep_types):
            data = topics.setdefault(topic, TopicData(msgtype))
            data.stamps.append(message.log_time)
            data.raws.append(message.data)
    for channel_id, count in sorted(lost.items()):
        damage.append(f"{path}: {count} messages on channel {channel_id}, whose definition "
                      "was not readable; skipped")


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


def _read_sqlite(path, keep_types, topics, all_topics, definitions, damage, tmp,
                 unchecked) -> str | None:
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
        checked = SQLITE_CRC_TABLE in tables
        if not checked:
            unchecked.append(f"{path}: no {SQLITE_CRC_TABLE} table; messages read unverified")
        _read_sqlite_rows(conn, path, ids, wanted, topics, damage, checked)
        return distro
    finally:
        conn.close()


def _read_sqlite_rows(conn, path, ids, wanted, topics, damage, checked) -> None:
    """Rows in id order, a batch at a time, so a bad page loses only what lies beyond it; with
    `checked`, each row against its CRC-32, a row that fails (or has none) skipped and named."""
    if not wanted:
        return
    marks = ",".join("?" * len(wanted))
    crc = (f"(SELECT crc32 FROM {SQLITE_CRC_TABLE} WHERE message_id = messages.id)" if checked
           else "NULL")
    last = -1
    count = 0
    bad: dict[str, list[int]] = {}
    while True:
        try:
            batch = conn.execute(
                f"SELECT id, topic_id, timestamp, data, {crc} FROM messages "  # noqa: S608
                f"WHERE id > ? AND topic_id IN ({marks}) ORDER BY id LIMIT {_SQL_BATCH}",
                (last, *wanted)).fetchall()
        except sqlite3.DatabaseError as err:
            damage.append(f"{path}: unreadable after {count} messages ({err}); the rest is lost")
            break
        if not batch:
            break
        for row_id, topic_id, stamp, data, want in batch:
            last = row_id
            name, msgtype = ids[topic_id]
            raw = bytes(data)
            if checked and want != zlib.crc32(raw):
                bad.setdefault(name, []).append(row_id)
                continue
            entry = topics.setdefault(name, TopicData(msgtype))
            entry.stamps.append(int(stamp))
            entry.raws.append(raw)
        count += len(batch)
    for name, rows in bad.items():
        damage.append(f"{path}: {len(rows)} messages on {name} fail their CRC-32 or have none "
                      f"(ids {_few(rows)}); skipped")


def _few(ids: list[int], n: int = 5) -> str:
    return ", ".join(map(str, ids[:n])) + (f" and {len(ids) - n} more" if len(ids) > n else "")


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


def check_definition(bag: Bag, topic: str) -> None:
    """Refuse a topic whose type, as the bag defines it, lacks a field of navhd's definition.

    The bag's own definitions decode its bytes (module docstring); one without a field this code
    reads (a hand-edited schema, another version of the package) cannot give that field.

    Raises:
        BagError: naming the bag, the topic and the first missing field (dotted: 'header.stamp').
    """
    msgtype = bag.all_topics[topic]
    reference = navhd_typestore(bag.distro)
    if msgtype not in reference.fielddefs:
        return  # not a type navhd reads
    missing = _missing_field(bag.store, reference, msgtype, "")
    if missing:
        raise BagError(f"{bag.path}: topic {topic}: the bag's definition of {msgtype} has no "
                       f"field '{missing}'; its messages cannot be read")


def _missing_field(store: Typestore, reference: Typestore, msgtype: str, prefix: str) -> str:
    if msgtype not in store.fielddefs:
        return prefix.rstrip(".") or msgtype
    have: dict[str, Any] = dict(store.fielddefs[msgtype][1])
    for name, field_type in reference.fielddefs[msgtype][1]:
        if name not in have:
            return prefix + name
        want: Any = field_type
        got = have[name]
        while want[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE) and got[0] == want[0]:
            want, got = want[1][0], got[1][0]  # the element type
        if want[0] == got[0] == Nodetype.NAME and want[1] == got[1]:  # a nested message
            missing = _missing_field(store, reference, want[1], f"{prefix}{name}.")
            if missing:
                return missing
    return ""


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
