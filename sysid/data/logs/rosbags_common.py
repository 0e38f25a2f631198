"""What the ROS 1 and ROS 2 bag readers share: pose and reference streams read with rosbags'
:class:`AnyReader`.  The bags sysid writes are built in :mod:`sysid.data.writers.rosbags_common`.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sysid.digest import file_sha256
from sysid.errors import LogFormatError, opt
from sysid.data.logs import cdr, posefield, rosmsg, setpoint, tf
from sysid.data.logs.types import ChannelInfo, PoseStream, ReferenceStream

FRAME = "enu"


# -- hashing -------------------------------------------------------------------


sha256_path = file_sha256  # the one content hash (sysid.digest)


# -- message types -------------------------------------------------------------


def register_extra_types(typestore) -> None:
    """Add the message types a stock typestore lacks (``mocap4r2_msgs/RigidBodies``,
    ``mavros_msgs/PositionTarget``) to ``typestore``."""
    from rosbags.typesys import get_types_from_msg

    sep = "=" * 80 + "\n"
    types = {}
    for main in (rosmsg.RIGID_BODIES, rosmsg.POSITION_TARGET, rosmsg.NAMED_POSE_ARRAY, rosmsg.TF_MESSAGE):
        if main in typestore.fielddefs:
            continue
        package = main.split("/", 1)[0] + "/"
        parts = rosmsg.MSG_DEFINITIONS[main].split(sep)
        types.update(get_types_from_msg(parts[0], main))
        for part in parts[1:]:
            head, body = part.split("\n", 1)
            name = head.removeprefix("MSG: ").strip()
            if name.startswith(package):
                types.update(get_types_from_msg(body, rosmsg.normalize_type(name)))
    if types:
        typestore.register(types)


# -- reading -------------------------------------------------------------------


def _header_ns(msg) -> int:
    header = getattr(msg, "header", None)
    if header is None:
        return 0
    return int(header.stamp.sec) * 10**9 + int(header.stamp.nanosec)


def _xyz(obj) -> tuple[float, float, float]:
    return float(obj.x), float(obj.y), float(obj.z)


def _xyzw(obj) -> tuple[float, float, float, float]:
    return float(obj.x), float(obj.y), float(obj.z), float(obj.w)


class _PoseExtractor:
    """Position (3,) and quaternion (4,) of one pose message of a given type."""

    def __init__(self, source: str, topic: str, msgtype: str, rigid_body: str | None):
        self.source, self.topic, self.msgtype, self.rigid_body = source, topic, msgtype, rigid_body
        self.chosen: str | None = None
        self.seen: set[str] = set()

    def __call__(self, msg):
        t = self.msgtype
        if t == rosmsg.POSE_STAMPED:
            return _xyz(msg.pose.position), _xyzw(msg.pose.orientation)
        if t == rosmsg.POINT_STAMPED:
            return _xyz(msg.point), (np.nan,) * 4
        if t == rosmsg.VECTOR3_STAMPED:
            return _xyz(msg.vector), (np.nan,) * 4
        if t == rosmsg.TRANSFORM_STAMPED:
            return _xyz(msg.transform.translation), _xyzw(msg.transform.rotation)
        if t == rosmsg.ODOMETRY:
            return _xyz(msg.pose.pose.position), _xyzw(msg.pose.pose.orientation)
        if t == rosmsg.RIGID_BODIES:
            bodies = {b.rigid_body_name: b for b in msg.rigidbodies}
            self.seen.update(bodies)
            name = self._choose(bodies)
            if name not in bodies:
                return (np.nan,) * 3, (np.nan,) * 4
            return _xyz(bodies[name].pose.position), _xyzw(bodies[name].pose.orientation)
        raise LogFormatError(self.source, f"topic {self.topic!r} has type {t}, which cannot carry the pose")

    def _choose(self, bodies: dict) -> str:
        if self.rigid_body is not None:
            self.chosen = self.rigid_body
        elif self.chosen is None:
            if len(bodies) != 1:
                raise LogFormatError(
                    self.source,
                    f"topic {self.topic!r} carries rigid bodies {', '.join(bodies) or '(none)'}; pass "
                    f"{opt('rigid_body', 'NAME')}",
                )
            self.chosen = next(iter(bodies))
        return self.chosen


def _bag_path(path: Path, fmt: str) -> Path:
    """The bag a path means: a ROS 2 bag's ``.db3`` / ``.mcap`` / ``metadata.yaml`` means its directory."""
    from sysid.data.logs.registry import bag_directory

    if fmt == "bag2" and (bag_directory(path) is not None or (path.suffix == ".mcap" and (path.parent / "metadata.yaml").is_file())):
        return path.parent
    return path


class _Damaged(Exception):
    """The records of a bag cannot be read (what rosbags raised while reading them)."""


def _damage_errors() -> tuple:
    """What rosbags (and the decompressors under it) raise on damaged bytes: its own errors, and
    the assertions, struct and decoding errors of records whose fields are not what it expects."""
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as ReaderError1
    from rosbags.rosbag2 import ReaderError as ReaderError2

    return (AnyReaderError, ReaderError1, ReaderError2, AssertionError, struct.error, EOFError, ValueError,
            IndexError, KeyError, UnicodeDecodeError, OverflowError, MemoryError, RuntimeError)


def _reason(exc: BaseException) -> str:
    """What rosbags said, in one line; for a bare assertion or a struct error, what kind it is too."""
    text = " ".join(str(exc).split())
    if type(exc).__name__ in ("AnyReaderError", "ReaderError", "FileNotFoundError") and text:
        return text
    return f"{type(exc).__name__}: {text}" if text else f"{type(exc).__name__} (a record is not what it should be)"


METADATA_MAX_BYTES = 1 << 20
"""Largest ``metadata.yaml`` a ROS 2 bag directory may hold [bytes] (recorders write a few kB)."""


def check_bag_directory(path: Path) -> None:
    """Refuse a ROS 2 bag directory that cannot be read in bounded time, before any library opens it.

    ``metadata.yaml`` must be a regular file of at most :data:`METADATA_MAX_BYTES`, UTF-8 YAML
    holding a ``rosbag2_bagfile_information`` mapping; every storage file it names (and every
    ``.db3`` / ``.mcap`` beside it) must be a regular file (a FIFO or a device would block the
    reader forever)."""
    meta = path / "metadata.yaml"
    source = str(path)
    if not meta.is_file():
        raise LogFormatError(source, "metadata.yaml is not a regular file")
    if meta.stat().st_size > METADATA_MAX_BYTES:
        raise LogFormatError(source, f"metadata.yaml holds {meta.stat().st_size} bytes, more than the "
                                     f"{METADATA_MAX_BYTES} a ROS 2 bag's metadata needs: not bag metadata")
    try:
        from ruamel.yaml import YAML

        doc = YAML(typ="safe").load(meta.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise LogFormatError(source, f"metadata.yaml is not UTF-8 text (byte {exc.start}): not bag metadata") from None
    except Exception as exc:  # ruamel's parser and scanner errors
        first = " ".join(str(exc).split())[:200]
        raise LogFormatError(source, f"metadata.yaml is not valid YAML ({type(exc).__name__}: {first})") from None
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise LogFormatError(source, "metadata.yaml holds no rosbag2_bagfile_information mapping: not bag metadata")
    names = info.get("relative_file_paths") or []
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise LogFormatError(source, "metadata.yaml: relative_file_paths is not a list of file names")
    files = [path / n for n in names] + [f for f in path.iterdir() if f.suffix.lower() in (".db3", ".mcap")]
    missing = [n for n in names if not (path / n).exists()]
    if missing:
        kinds = sorted({Path(n).suffix.lower() or "storage" for n in missing})
        raise LogFormatError(
            source, f"the bag's {'/'.join(kinds)} file{'s are' if len(missing) > 1 else ' is'} missing: "
            f"{', '.join(missing)} (named by metadata.yaml's relative_file_paths, absent from the directory)"
        )
    for f in files:
        if not f.exists():
            continue
        if not f.is_file():
            raise LogFormatError(source, f"{f.name} is not a regular file (a FIFO or device would never end)")


def check_mcap_storage(path: Path) -> None:
    """Refuse a ROS 2 bag directory whose ``.mcap`` storage files are damaged: each is scanned with
    :func:`sysid.data.logs.mcap_scan.scan` (chunk CRCs, the summary's message count), which rosbags
    does not do before reading them.  A bag's storage cannot be salvaged here: rosbags reads it."""
    from sysid.data.logs.mcap_scan import scan
    from sysid.data.logs.salvage import describe

    for f in sorted(path.glob("*.mcap")) if path.is_dir() else []:
        found = scan(f)
        if found.losses:
            first = min((int(t.min()) for parts in found.log_ns.values() for t in parts if t.size), default=None)
            raise LogFormatError(str(path), f"damaged ROS 2 bag: {f.name}: {describe(found.losses, first)}")


def _open(path: Path, fmt: str, default_store, salvage: bool = False):
    from rosbags.highlevel import AnyReader

    if not path.exists():
        raise LogFormatError(str(path), "no such file or directory")
    if path.is_file() and path.stat().st_size == 0:
        raise LogFormatError(str(path), "file is empty")
    if path.is_dir() and not (path / "metadata.yaml").exists():
        raise LogFormatError(str(path), "directory is not a ROS 2 bag (no metadata.yaml)")
    if path.is_dir():
        check_bag_directory(path)
    elif not path.is_file():
        raise LogFormatError(str(path), "is not a regular file (a FIFO or device would never end)")
    target, tmp = path, None
    if fmt == "bag1" and path.suffix != ".bag":  # rosbags tells ROS 1 from ROS 2 by the suffix
        import tempfile

        tmp = tempfile.TemporaryDirectory(prefix="sysid-bag1-")
        target = Path(tmp.name) / "log.bag"
        target.symlink_to(path.resolve())
    try:
        reader = AnyReader([target], default_typestore=default_store)
        reader.open()
        reader._sysid_tmp = tmp
        reader._sysid_warnings = []
    except (FileNotFoundError, *_damage_errors()) as exc:
        reason = _reason(exc).replace(str(target), str(path))
        if fmt == "bag1" and path.is_file():
            salvaged = _salvage(path, default_store, tmp, reason, salvage)
            if salvaged is not None:
                return salvaged
        hint = "; if the recording was cut short, run `rosbag reindex` on it" if fmt == "bag1" and "index" in reason else ""
        if tmp is not None:
            tmp.cleanup()
        raise LogFormatError(str(path), f"not a readable {_KIND[fmt]} ({reason}){hint}") from None
    return reader


def _salvage(path: Path, default_store, tmp, reason: str, salvage: bool = False):
    """An open reader of what ROS 1 bag ``path`` still holds (None: not a bag at all).

    ``reason`` is why rosbags could not read it, for the error when nothing can be salvaged.  A
    recording cut short keeps its complete chunks (a warning says where it ends and what the cut
    chunk held); damage is judged by :func:`sysid.data.logs.salvage.verdict` (refused beyond
    :data:`sysid.data.logs.salvage.MAX_FRACTION` of the messages unless ``salvage``).
    """
    import tempfile

    from rosbags.highlevel import AnyReader

    from sysid.data.logs import bag1_salvage
    from sysid.data.logs.salvage import Loss, verdict

    with path.open("rb") as fh:
        if fh.read(len(bag1_salvage.MAGIC)) != bag1_salvage.MAGIC:
            if tmp is not None:
                tmp.cleanup()
            return None
    found = bag1_salvage.walk(path)
    first = min([t for _, t, _ in found.messages] + [x.start_ns for x in found.losses if x.start_ns is not None],
                default=None)
    try:
        if not found.messages and found.cut_at is not None:
            raise LogFormatError(
                str(path), f"not a readable ROS 1 bag ({reason}), and no complete chunk to salvage before byte "
                f"{found.cut_at} (recording stopped mid-write before its first chunk was written?)"
            )
        if not found.messages:
            raise LogFormatError(str(path), f"not a readable ROS 1 bag ({reason}), and no message to salvage from it")
        verdict(str(path), found.losses, len(found.messages), first, salvage)  # refused before any work
    except LogFormatError:
        if tmp is not None:
            tmp.cleanup()
        raise
    tmp = tmp or tempfile.TemporaryDirectory(prefix="sysid-bag1-")
    out = Path(tmp.name) / "salvaged.bag"
    n = bag1_salvage.rewrite(found, out)
    try:
        reader = AnyReader([out], default_typestore=default_store)
        reader.open()
    except _damage_errors() as exc:
        tmp.cleanup()
        raise LogFormatError(str(path), f"ROS 1 bag that could not be salvaged ({_reason(exc)})") from None
    reader._sysid_tmp = tmp
    reader._sysid_salvaged = True
    losses = list(found.losses)
    if not losses and found.cut_at is None:  # damage the walk does not see, but rosbags did: say so
        losses.append(Loss("the bag", f"cannot be read as written ({reason}); its records were re-indexed", 0))
    reader._sysid_losses = (losses, len(found.messages), first, salvage)
    warnings = []
    if found.cut_at is not None:
        cut = found.cut_chunk
        held = ""
        if cut is not None and cut.count:
            held = (f"; the chunk cut at byte {found.cut_at} held {cut.count} more message(s) from "
                    f"{(cut.start_ns - first) / 1e9:.3f} s to {(cut.end_ns - first) / 1e9:.3f} s (log time), dropped")
        warnings.append(f"file is truncated at byte {found.cut_at} of {path.stat().st_size} (recording stopped "
                        f"mid-write?): read the {n} messages of its {found.chunks} complete chunk(s){held}")
    reader._sysid_warnings = warnings
    return reader


STAMP_DAMAGE_S = 0.1
"""A message of a salvaged bag whose header stamp departs from the topic's typical offset to its
receive time by more than this (or 50 times the offsets' median absolute deviation, if more) has
a damaged header [s] (transport delays are milliseconds)."""


def _drop_damaged_stamps(lists, extra: list | None) -> list[int]:
    """Remove, in place, the messages of one topic of a salvaged bag whose header stamp is damaged
    (see :data:`STAMP_DAMAGE_S`; of a pair out of order, the one further off the typical offset)
    from its ``(stamps, log times, positions, quaternions)`` lists and ``extra`` (its decoded
    messages); their log times."""
    hdr, log = np.asarray(lists[0], np.int64), np.asarray(lists[1], np.int64)
    stamped = hdr != 0
    if stamped.sum() < 3:
        return []
    offset = (hdr - log).astype(np.float64)
    dev = np.abs(offset - np.median(offset[stamped]))
    bad = stamped & (dev > max(STAMP_DAMAGE_S * 1e9, 50 * float(np.median(dev[stamped]))))
    kept = np.flatnonzero(stamped & ~bad)
    back = np.flatnonzero(np.diff(hdr[kept]) < 0)  # a stamp out of order: the one further off its offset
    bad[np.where(dev[kept[back]] > dev[kept[back + 1]], kept[back], kept[back + 1])] = True
    if not bad.any():
        return []
    keep = np.flatnonzero(~bad).tolist()
    for values in (*lists, extra):
        if values:
            values[:] = [values[k] for k in keep]
    return log[bad].tolist()


def _finite_reference(ref: ReferenceStream, log_ns: np.ndarray) -> tuple[ReferenceStream, list[int]]:
    """``ref`` without the messages (of a salvaged bag) holding a value that is not finite, and their log times."""
    from dataclasses import replace

    arrays = [ref.position] + [a for a in (ref.velocity, ref.acceleration) if a is not None]
    bad = ~np.all(np.column_stack([np.isfinite(np.asarray(a, dtype=float)).all(axis=1) for a in arrays]), axis=1)
    if not bad.any():
        return ref, []
    keep = ~bad
    return replace(ref, t_ns=ref.t_ns[keep], position=ref.position[keep],
                   velocity=None if ref.velocity is None else ref.velocity[keep],
                   acceleration=None if ref.acceleration is None else ref.acceleration[keep]), log_ns[bad].tolist()


def _salvage_warnings(reader, path: Path, undecodable: list) -> list[str]:
    """The verdict on what a salvaged reader's bag lost (:func:`sysid.data.logs.salvage.verdict`), the
    messages kept that do not decode (``undecodable``: their log times) counted as lost as well."""
    from sysid.data.logs.salvage import Loss, verdict

    losses, kept, first, salvage = reader._sysid_losses
    if undecodable:
        losses = losses + [Loss("messages", "kept by the salvage do not decode or have a damaged header stamp",
                                len(undecodable), min(undecodable), max(undecodable))]
    return verdict(str(path), losses, kept - len(undecodable), first, salvage)


def _close(reader) -> None:
    reader.close()
    if getattr(reader, "_sysid_tmp", None) is not None:
        reader._sysid_tmp.cleanup()


_KIND = {"bag1": "ROS 1 bag", "bag2": "ROS 2 bag"}


def default_typestore(fmt: str):
    """Typestore used when a bag carries no type definitions (ROS 1 Noetic / ROS 2 Humble + mocap4r2)."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if fmt == "bag1" else Stores.ROS2_HUMBLE)
    register_extra_types(store)
    return store


def _channels(reader, rates: bool, tf_messages: dict | None = None, path: Path | None = None) -> list[ChannelInfo]:
    """Topics of an open reader; bag-time rates only when ``rates`` (that reads every message).

    A topic whose metadata counts no messages (some ROS 2 recorders leave 0 in
    ``metadata.yaml``) is counted by reading it.  ``tf_messages`` (a dict) collects
    ``topic -> (log times, decoded messages)`` of the TF topics while reading.
    """
    counts: dict[str, int] = {}
    types: dict[str, str] = {}
    for conn in reader.connections:
        counts[conn.topic] = counts.get(conn.topic, 0) + max(int(conn.msgcount), 0)
        types.setdefault(conn.topic, rosmsg.normalize_type(conn.msgtype))
    times: dict[str, list[int]] = {topic: [] for topic in counts}
    direct = _direct(reader, path) if path is not None else False
    uncounted = {c.topic for c in reader.connections if counts[c.topic] == 0}
    if direct:
        counts = {t: 0 for t in counts}
        uncounted = set(counts)
    if rates or uncounted:
        for conn, log_ns, raw in _messages(reader, path, None if rates else uncounted, direct):
            times[conn.topic].append(log_ns)
            if tf_messages is not None and tf.is_tf(conn.msgtype):
                log, msgs = tf_messages.setdefault(conn.topic, ([], []))
                log.append(log_ns)
                msgs.append(_deserialize(reader, raw, conn))
    return [
        ChannelInfo(topic, types[topic], len(times[topic]) if rates or topic in uncounted else counts[topic],
                    rosmsg.median_rate(np.asarray(times[topic], dtype=np.int64)))
        for topic in sorted(counts)
    ]  # fmt: skip


@dataclass(frozen=True)
class _Conn:
    """Topic and type of a message read from a sqlite3 file directly (see :func:`_messages`)."""

    topic: str
    msgtype: str


def _sqlite_counts(path: Path) -> dict[str, int] | None:
    """Messages per topic name counted in the ``.db3`` files of a ROS 2 bag directory (None: not sqlite3)."""
    import sqlite3

    files = sorted(path.glob("*.db3")) if path.is_dir() else []
    if not files:
        return None
    counts: dict[str, int] = {}
    for f in files:
        db = sqlite3.connect(f"file:{f}?immutable=1", uri=True)
        try:
            for name, n in db.execute(
                "SELECT topics.name, COUNT(messages.id) FROM topics LEFT JOIN messages ON messages.topic_id = topics.id "
                "GROUP BY topics.id"
            ):
                counts[name] = counts.get(name, 0) + int(n)
        except sqlite3.DatabaseError:
            return None
        finally:
            db.close()
    return counts


def _direct(reader, path: Path) -> bool:
    """Whether the messages of a ROS 2 bag are read from its uncompressed ``.db3`` files directly
    (rows decoded by rosbags all the same).  rosbags' own sqlite3 path yields no message at all from
    some bags older recorders wrote (``metadata.yaml`` version 4, e.g. rosbag2's talker test bag)."""
    if _sqlite_counts(path) is None:
        return False
    from ruamel.yaml import YAML

    try:
        info = YAML(typ="safe").load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    except Exception:  # unreadable metadata: rosbags has already said so when opening
        return False
    return not (info.get("compression_mode") or "").strip() and not (info.get("compression_format") or "").strip()


def _messages(reader, path: Path, topics: set | None, direct: bool):
    """``(conn, log_ns, raw)`` of the messages of ``topics`` (all when None) in bag-time order;
    :class:`_Damaged` when the bag's records cannot be read."""
    if not direct:
        conns = None if topics is None else [c for c in reader.connections if c.topic in topics]
        it = reader.messages(connections=conns)
        damage = _damage_errors()
        while True:
            try:
                item = next(it)
            except StopIteration:
                return
            except damage as exc:
                raise _Damaged(_reason(exc)) from None
            yield item
    import sqlite3

    rows = []
    for f in sorted(path.glob("*.db3")):
        db = sqlite3.connect(f"file:{f}?immutable=1", uri=True)
        try:
            rows += db.execute(
                "SELECT topics.name, topics.type, messages.timestamp, messages.data FROM messages "
                "JOIN topics ON messages.topic_id = topics.id ORDER BY messages.timestamp"
            ).fetchall()
        except sqlite3.DatabaseError as exc:
            raise _Damaged(f"{f.name}: {exc}") from None
        finally:
            db.close()
    rows.sort(key=lambda r: r[2])
    for name, msgtype, ts, data in rows:
        if topics is None or name in topics:
            yield _Conn(name, msgtype), int(ts), bytes(data)


def _deserialize(reader, raw, conn):
    from rosbags.highlevel import AnyReaderError

    try:
        return reader.deserialize(raw, conn.msgtype)
    except (AnyReaderError, struct.error, IndexError, ValueError, UnicodeDecodeError) as exc:  # corrupt data
        raise LogFormatError(_source(reader), f"cannot decode a {conn.msgtype} message on {conn.topic} ({exc})") from None


def _source(reader) -> str:
    return str(getattr(reader, "paths", ["bag"])[0])


def list_channels(path: str | os.PathLike, fmt: str, *, child_frame: str | None = None) -> list[ChannelInfo]:
    """Every topic of bag ``path`` with type, message count, median bag-time rate and role;
    each TF topic is followed by its child frames (see :func:`sysid.data.logs.tf.expand`)."""
    path = _bag_path(Path(path), fmt)
    store = default_typestore(fmt)
    reader = _open(path, fmt, store, salvage=True)  # a list shows what can be read
    tf_messages: dict = {}
    try:
        try:
            infos = _channels(reader, rates=True, tf_messages=tf_messages, path=path)
        except _Damaged as exc:
            if fmt != "bag1" or getattr(reader, "_sysid_salvaged", False):
                raise LogFormatError(str(path), f"damaged {_KIND[fmt]}: {exc}") from None
            _close(reader)
            reader = None
            reader = _salvage(path, store, None, str(exc), salvage=True)
            tf_messages.clear()
            infos = _channels(reader, rates=True, tf_messages=tf_messages, path=path)
        infos = rosmsg.roles(infos, child_frame=child_frame)
    finally:
        if reader is not None:
            _close(reader)
    frames = {topic: tf.split(str(path), topic, msgs, np.asarray(log, np.int64)) for topic, (log, msgs) in tf_messages.items()}
    return tf.expand(infos, frames, child_frame)


def _gather(reader, path: Path, *, pose_topic, ref_topic, rigid_body, ref_field, pose_field, child_frame, reference,
            bulk_encoding=None):
    """Pick the pose and reference topics of an open reader and collect their messages (see :func:`read`);
    raises :class:`_Damaged` when the bag's records cannot be read.  ``bulk_encoding``: the messages'
    serialization (``'cdr'`` ROS 2, ``'ros1'``), for which a pose of a fixed-layout type is decoded in bulk
    (:func:`_bulk_pose`); None decodes every message by rosbags."""
    from rosbags.highlevel import AnyReaderError

    channels = _channels(reader, rates=False, path=path)
    direct = _direct(reader, path)
    pose_name, ref_name = rosmsg.pick_channels(  # any type will do for a topic whose field is named
        path, channels, pose_topic, ref_topic, child_frame, reference_given=reference is not None,
        pose_any_type=pose_field is not None, ref_any_type=ref_field is not None,
    )
    types = {c.name: c.type_name for c in channels}
    if child_frame is not None and not tf.is_tf(types[pose_name]):
        raise LogFormatError(str(path), f"{opt('child_frame')} applies to a TF topic; pose topic {pose_name!r} is {types[pose_name]}")
    generic = pose_field is not None or tf.is_tf(types[pose_name]) or posefield.default_field(types[pose_name])
    bulk = (bulk_encoding is not None and not generic and rosmsg.normalize_type(types[pose_name]) in cdr.LAYOUTS
            and not getattr(reader, "_sysid_salvaged", False))  # a salvaged bag's messages: one by one
    bulk_raw = []  # the pose messages' bytes, decoded together after the loop (see _bulk_pose)
    generic_msgs = []
    pose_fn = _PoseExtractor(str(path), pose_name, types[pose_name], rigid_body)
    ref_msgs = []
    streams = {pose_name: ([], [], [], [])}
    if ref_name is not None:
        streams[ref_name] = ([], [], [], [])
    salvaged = getattr(reader, "_sysid_salvaged", False)
    undecodable = []  # log times of the messages of a salvaged bag that do not decode (damaged bytes)
    for conn, log_ns, raw in _messages(reader, path, set(streams), direct):
        if bulk and conn.topic == pose_name:
            streams[pose_name][1].append(log_ns)
            bulk_raw.append((raw, conn))
            continue
        try:
            msg = reader.deserialize(raw, conn.msgtype)
        except (AnyReaderError, struct.error, IndexError, ValueError, UnicodeDecodeError) as exc:  # corrupt data
            if salvaged:
                undecodable.append(int(log_ns))
                continue
            raise LogFormatError(str(path), f"cannot decode a {conn.msgtype} message on {conn.topic} ({exc})") from None
        hdr, log, a, b = streams[conn.topic]
        hdr.append(_header_ns(msg))
        log.append(log_ns)
        try:
            if conn.topic == pose_name and generic:
                generic_msgs.append(msg)
            elif conn.topic == pose_name:
                p, q = pose_fn(msg)
                a.append(p)
                b.append(q)
            else:
                ref_msgs.append(msg)
        except AttributeError as exc:
            raise LogFormatError(
                str(path), f"message on {conn.topic} ({conn.msgtype}) lacks field {exc.name!r}"
            ) from None
    if bulk:
        stamp, position, quaternion = _bulk_pose(reader, pose_fn, bulk_raw, bulk_encoding == "ros1")
        streams[pose_name] = (stamp, streams[pose_name][1], position, quaternion)
    return channels, pose_name, ref_name, types, generic, generic_msgs, pose_fn, ref_msgs, streams, undecodable


def ros1_decode(type_name: str, rows: np.ndarray) -> "cdr.Decoded":
    """Decode a batch of equal-length ROS 1 messages of a fixed-layout type (a key of
    :data:`sysid.data.logs.cdr.LAYOUTS`), as :func:`sysid.data.logs.cdr.decode` does CDR ones.

    ROS 1 serialization packs its fields without alignment: ``uint32 seq, uint32 sec, uint32 nsec``,
    the frame id (``uint32`` length, its bytes, no NUL) [, the child frame id likewise], then the
    float64 values.  Rows whose strings do not end where the values of the row's length begin have
    ``ok`` False (frame ids are not returned).
    """
    layout = cdr.LAYOUTS[rosmsg.normalize_type(type_name)]
    rows = np.asarray(rows, dtype=np.uint8)
    n, length = rows.shape
    stamp = np.zeros(n, dtype=np.int64)
    values = np.full((n, layout.n_read), np.nan)
    ok = np.zeros(n, dtype=bool)

    def u32(sel, at):
        return np.ascontiguousarray(rows[sel, at : at + 4]).view("<u4").ravel().astype(np.int64)

    groups = [(np.arange(n), 12)] if length >= 16 + 4 * (layout.n_strings - 1) + 8 * layout.n_doubles else []
    for _ in range(layout.n_strings):  # split the rows by where each string ends
        nxt = []
        for sel, at in groups:
            if at + 4 > length:
                continue
            ends = at + 4 + u32(sel, at)
            for end in np.unique(ends).tolist():
                nxt.append((sel[ends == end], end))
        groups = nxt
    for sel, first in groups:
        if first + 8 * layout.n_doubles != length:
            continue
        block = np.ascontiguousarray(rows[sel])
        stamp[sel] = cdr.stamp_ns(u32_col(block, 4), u32_col(block, 8))
        values[sel] = block[:, first : first + 8 * layout.n_read].copy().view("<f8")
        ok[sel] = True
    return cdr.Decoded(stamp, values, ok, ())


def u32_col(block: np.ndarray, at: int) -> np.ndarray:
    """The little-endian uint32 at byte ``at`` of every row of ``block`` (n, L) uint8."""
    return np.ascontiguousarray(block[:, at : at + 4]).view("<u4").ravel()


def _bulk_pose(reader, pose_fn, items: list, ros1: bool) -> tuple:
    """Header stamps (n,) [ns], positions (n, 3) and quaternions (n, 4) of pose messages (CDR, or ROS 1
    serialized) of a fixed-layout type (:data:`sysid.data.logs.cdr.LAYOUTS`) given as ``(raw, connection)``:
    the messages of each length decoded at once by :func:`sysid.data.logs.cdr.decode` (or
    :func:`ros1_decode`), those off its layout by rosbags one by one (as every message of the other types)."""
    layout = cdr.LAYOUTS[rosmsg.normalize_type(pose_fn.msgtype)]
    n = len(items)
    stamp = np.zeros(n, dtype=np.int64)
    pos = np.full((n, 3), np.nan)
    quat = np.full((n, 4), np.nan)
    lengths = np.fromiter((len(raw) for raw, _ in items), dtype=np.int64, count=n)
    for length in np.unique(lengths).tolist():
        idx = np.flatnonzero(lengths == length)
        rows = np.frombuffer(b"".join(bytes(items[i][0]) for i in idx.tolist()), np.uint8).reshape(idx.size, length)
        d = (ros1_decode if ros1 else cdr.decode)(layout.type_name, rows)
        stamp[idx], pos[idx] = d.stamp_ns, d.field("position", layout)
        if "quaternion" in layout.fields:
            quat[idx] = d.field("quaternion", layout)
        for i in idx[~d.ok].tolist():
            raw, conn = items[i]
            msg = _deserialize(reader, raw, conn)
            stamp[i] = _header_ns(msg)
            pos[i], quat[i] = pose_fn(msg)
    return stamp, pos, quat


OPTIONS = ("rigid_body", "ref_field", "ref_velocity_field", "ref_acceleration_field", "pose_field", "child_frame",
           "reference")
"""The reader options a ROS 2 bag takes (a ROS 1 bag takes ``salvage`` too)."""


def _read_streams(path: Path, fmt: str, salvage: bool, options: dict):
    """Open the bag and gather its streams (:func:`_gather` with ``options``); a ROS 1 bag that turns
    out damaged is read again through the salvage.  Returns the (closed) reader, which carries the
    salvage's record, and what :func:`_gather` found."""
    store = default_typestore(fmt)
    reader = _open(path, fmt, store, salvage)
    if fmt == "bag2":
        try:
            check_mcap_storage(path)
        except LogFormatError:
            _close(reader)
            raise
    try:
        try:
            got = _gather(reader, path, **options)
        except _Damaged as exc:
            if fmt != "bag1" or getattr(reader, "_sysid_salvaged", False):
                raise LogFormatError(str(path), f"damaged {_KIND[fmt]}: {exc}") from None
            _close(reader)
            reader = None
            reader = _salvage(path, store, None, str(exc), salvage)
            if reader is None:  # pragma: no cover - rosbags opened it, so it is a ROS 1 bag
                raise LogFormatError(str(path), f"damaged {_KIND[fmt]}: {exc}") from None
            got = _gather(reader, path, **options)
    finally:
        if reader is not None:
            _close(reader)
    return reader, got


def decode_bag(path: str | os.PathLike, fmt: str, opts, progress=None):
    """Read the pose and reference streams of a ROS 1 or ROS 2 bag.

    Parameters
    ----------
    path : bag file (ROS 1) or bag directory (ROS 2)
    fmt : {'bag1', 'bag2'}
    opts : sysid.data.logs.reader.ReaderOptions, of which:
    pose_topic, ref_topic : str, optional, see :func:`sysid.data.logs.rosmsg.pick_channels`
    time_source : {'header', 'log'}, see :func:`sysid.data.logs.rosmsg.stamp_or_logtime`
    rigid_body : str, optional, body name inside ``mocap4r2_msgs/RigidBodies``
    ref_field : str, optional
        Dotted field path to an ``x, y, z`` object inside the reference message
        (e.g. ``pose.position``), for reference types other than PointStamped /
        PoseStamped; needs ``ref_topic``.  See :mod:`sysid.data.logs.setpoint` for the path syntax.
    ref_velocity_field, ref_acceleration_field : str, optional
        Likewise for the reference velocity and acceleration (types that carry them,
        :data:`sysid.data.logs.setpoint.FIELDS`, need none).
    pose_field : str, optional
        Field path of the pose inside the messages of ``pose_topic`` (needs it), for any
        type; see :mod:`sysid.data.logs.posefield`.
    child_frame : str, optional, child frame id of the body on a TF topic (:mod:`sysid.data.logs.tf`)
    reference : path, optional, side reference CSV replacing a reference topic (:mod:`sysid.data.logs.sideref`)
    salvage : bool, ROS 1: read a damaged bag whatever its salvage drops (by default more than
        :data:`sysid.data.logs.salvage.MAX_FRACTION` of its messages is refused; see
        :mod:`sysid.data.logs.bag1_salvage`)

    Returns
    -------
    sysid.data.logs.reader.Decoded, positions and quaternions in the bag's frame (``enu``), int64 ns times.
    """
    from sysid.data.logs.reader import Decoded, SideFile

    pose_topic, ref_topic, time_source = opts.pose_topic, opts.ref_topic, opts.time_source
    rigid_body, ref_field, pose_field, child_frame = opts.rigid_body, opts.ref_field, opts.pose_field, opts.child_frame
    ref_velocity_field, ref_acceleration_field, reference = opts.ref_velocity_field, opts.ref_acceleration_field, opts.reference
    salvage = opts.salvage
    path = _bag_path(Path(path), fmt)
    rosmsg.check_topic_options(opts)
    options = dict(pose_topic=pose_topic, ref_topic=ref_topic, rigid_body=rigid_body, ref_field=ref_field,
                   pose_field=pose_field, child_frame=child_frame, reference=reference,
                   bulk_encoding="cdr" if fmt == "bag2" else "ros1")
    reader, got = _read_streams(path, fmt, salvage, options)
    channels, pose_name, ref_name, types, generic, generic_msgs, pose_fn, ref_msgs, streams, undecodable = got
    salvaged = getattr(reader, "_sysid_salvaged", False)
    if salvaged:
        for topic, lists in streams.items():
            extra = generic_msgs if topic == pose_name and generic else ref_msgs if topic != pose_name else None
            undecodable += _drop_damaged_stamps(lists, extra)

    hdr, log, p, q = streams[pose_name]
    if not log:
        raise LogFormatError(str(path), f"pose topic {pose_name!r} has no messages")
    rows = None
    if generic:
        log_a = np.asarray(log, dtype=np.int64)
        if tf.is_tf(types[pose_name]) and pose_field is None:
            rows = tf.pose_rows(str(path), pose_name, generic_msgs, log_a, child_frame)
        else:
            rows = posefield.extract(str(path), pose_name, types[pose_name], generic_msgs, log_a,
                                     pose_field=pose_field, rigid_body=rigid_body)
        hdr, log, p, q = rows.stamp_ns, rows.log_ns, rows.position, rows.quaternion
    if pose_fn.chosen is not None and pose_fn.chosen not in pose_fn.seen:
        raise LogFormatError(
            str(path),
            f"no rigid body named {pose_fn.chosen!r} on {pose_name!r}; rigid bodies: {', '.join(sorted(pose_fn.seen)) or '(none)'}",
        )
    t_pose, used = rosmsg.stamp_or_logtime(np.array(hdr, dtype=np.int64), np.array(log, dtype=np.int64), time_source)
    warnings = list(getattr(reader, "_sysid_warnings", []))
    pose = PoseStream(
        t_pose, np.array(p, dtype=float).reshape(-1, 3), np.array(q, dtype=float).reshape(-1, 4), pose_name, types[pose_name],
        **({} if rows is None else {"field": rows.field, "parent_frame": rows.parent, "child_frame": rows.child}),
        why=rosmsg.pose_why(channels, pose_topic, ref_topic, child_frame), named=pose_topic is not None,
    )
    if ref_name is None:  # a side reference file
        ref = None
        ref_used = used
    else:
        rhdr, rlog, _, _ = streams[ref_name]
        if not rlog:
            raise LogFormatError(str(path), f"reference topic {ref_name!r} has no messages")
        sp = setpoint.extract(str(path), ref_name, types[ref_name], ref_msgs, ref_field=ref_field,
                              velocity_field=ref_velocity_field, acceleration_field=ref_acceleration_field)
        t_ref, ref_used = rosmsg.stamp_or_logtime(np.array(rhdr, dtype=np.int64), np.array(rlog, dtype=np.int64), used)
        warnings += list(sp.warnings)
        ref = ReferenceStream(t_ref, sp.position, ref_name, types[ref_name], velocity=sp.velocity,
                               acceleration=sp.acceleration, frame=sp.frame)
        if salvaged:  # a reference value that is not a number is damage too
            ref, dropped = _finite_reference(ref, np.asarray(rlog, dtype=np.int64))
            undecodable += dropped
    if salvaged:
        warnings += _salvage_warnings(reader, path, undecodable)
    if used != time_source:
        warnings.append(f"pose topic {pose_name!r} has zero header stamps; using log times for pose and reference")
    if ref_used != used:
        warnings.append(f"reference topic {ref_name!r} is timed by {ref_used} time, the pose by {used} time")
    return Decoded(str(path), lambda: sha256_path(path), pose, ref, FRAME, used, warnings, SideFile(check_unit="ns"))
