"""rosbag2 bags of the HEV node graph: writing, reading, recovering (ROS-free; rosbags only).

Writing (:class:`BagWriterSession`) wraps ``rosbags.rosbag2.Writer(path, version=9,
storage_plugin=...)`` with the type store pinned to ``get_typestore(Stores.ROS2_JAZZY)``, so
``metadata.yaml`` (and the storage file) carry the Jazzy type names and type hashes
(``RIHS01_...``) that ``ros2 bag`` on Jazzy expects. Messages are raw CDR bytes (what an rclpy
``raw=True`` subscription hands over), time stamps are in ns::

    with BagWriterSession('out/bags/run_1', storage='mcap') as bag:
        bag.add_topic('/hev/state', 'std_msgs/msg/Float64MultiArray')
        bag.write('/hev/state', record_cdr(state), timestamp_ns)
        bag.flush()                       # bound what a crash can lose (see below)

Reading (:func:`read_bag`) returns a :class:`BagRun`: per topic the time stamps, the decoded
records (via :mod:`hev_msgs_py`) and the values as numpy arrays, the message counts and the
time range. Every failure is a :class:`BagReadError` (a ``ValueError``) with a one-line
message: path missing, not a bag, empty bag, truncated or corrupt storage, missing topic, a
topic carrying another schema label (except ``command``: a controller's undecodable messages,
which the plant rejected and counted, are left out and counted in
:attr:`TopicRun.undecodable`). Bags from any machine work (``ros2 bag record`` on
Jazzy, mcap or sqlite3 storage, chunk compression); :func:`iter_messages` and
:func:`bag_info` give the raw messages and the summary (the replay node uses them).

Flushing and crash recovery (what rosbags 0.11.9 does, and what :meth:`BagWriterSession.flush`
adds):

* sqlite3: rosbags' ``Sqlite3Writer`` uses Python's ``sqlite3`` with its implicit
  transactions: the first INSERT opens a transaction that stays open until ``close()``
  commits it. A writer killed before ``close()`` therefore loses *every* message (the journal
  rolls the transaction back). ``flush()`` commits the open transaction (rollback journal,
  ``synchronous=FULL``: the commit is on disk when it returns), so a killed writer loses
  only what was written since the last flush. ``metadata.yaml`` is still missing after a
  kill (rosbags writes it in ``close()``); :func:`recover_bag` rebuilds a complete bag
  (``ros2 bag reindex`` would do the same on a machine with rosbag2).
* mcap: rosbags' ``McapWriter`` keeps the current chunk in memory until it exceeds 1 MiB and
  writes the summary, the statistics and the footer only in ``close()``. A writer killed
  before ``close()`` leaves a file without footer (no reader opens it, rosbags says "File end
  magic is invalid") and loses the pending chunk. ``flush()`` closes the pending chunk
  (``McapWriter.close_chunk()``), flushes the file and ``fsync``\\ s it, so the file holds
  every message up to the last flush as complete chunks. To read such a bag, run
  :func:`recover_bag` (``python -m hev_sim_node.bagio recover <bag> <new bag>``), which
  scans the records up to the first incomplete one and writes a complete bag; with the
  upstream tools: ``mcap recover in.mcap -o out.mcap`` then ``ros2 bag reindex``.
"""

from __future__ import annotations

import argparse
import io
import os
import shutil
import sqlite3
import sys
import tempfile
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from enum import Enum
from functools import lru_cache
from pathlib import Path
from types import MappingProxyType, TracebackType
from typing import Any, Literal, NamedTuple

import numpy as np
import numpy.typing as npt
from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.storage_mcap import decompress as _mcap_decompress
from rosbags.rosbag2.storage_mcap import get_qos as _mcap_qos
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from hev_msgs_py.errors import SchemaError
from hev_msgs_py.schemas import (
    PLANNED_TRAJECTORY,
    PLANT_STATE,
    POWERTRAIN_COMMAND,
    SCHEMAS,
    PlannedTrajectory,
    Record,
    Schema,
    from_multiarray,
    parse_label,
    to_wire,
)
from hev_msgs_py.topics import TABLE, join_topic

from .errors import HevModelError

__all__ = [
    'FLOAT64_MULTI_ARRAY',
    'FLOAT64',
    'BOOL',
    'CLOCK',
    'NAMESPACE_KEY',
    'BAG_VERSION',
    'Storage',
    'BagWriteError',
    'BagReadError',
    'BagWriterSession',
    'RawMessage',
    'TopicInfo',
    'BagInfo',
    'TopicRun',
    'BagRun',
    'LENIENT_TOPICS',
    'jazzy_typestore',
    'record_cdr',
    'value_cdr',
    'bag_info',
    'iter_messages',
    'read_bag',
    'recover_bag',
    'main',
]

FLOAT64_MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'
FLOAT64 = 'std_msgs/msg/Float64'
BOOL = 'std_msgs/msg/Bool'
CLOCK = 'rosgraph_msgs/msg/Clock'

NAMESPACE_KEY = 'hev_namespace'
"""``custom_data`` key under which the recorder stores the recorded namespace."""

BAG_VERSION: Literal[9] = 9
"""rosbag2 metadata version written (Jazzy writes 9)."""

_SCHEMA_OF_TOPIC: Mapping[str, Schema[Any]] = MappingProxyType(
    {'state': PLANT_STATE, 'command': POWERTRAIN_COMMAND, 'plan': PLANNED_TRAJECTORY}
)
"""Schema carried by the Float64MultiArray topics of :data:`hev_msgs_py.topics.TABLE`,
by the last token of the topic name."""

_BAG_FILE_SUFFIXES = ('.mcap', '.db3')
_BAG_DIR_EXTRAS = ('-journal', '-wal', '-shm', '.zstd')
_BAG_DIR_NAMES = ('metadata.yaml', 'metadata.yaml.tmp', 'recorder_counts.json')


class BagWriteError(HevModelError, ValueError):
    """A bag cannot be written: the path exists, a topic is unknown or added twice, ..."""


class BagReadError(HevModelError, ValueError):
    """A bag cannot be read; the one-line message names the path and what is wrong."""


class Storage(Enum):
    """Storage plugin of a bag."""

    MCAP = 'mcap'
    SQLITE3 = 'sqlite3'

    @classmethod
    def parse(cls, value: Storage | str) -> Storage:
        """``value`` as a Storage (``'mcap'`` or ``'sqlite3'``), else :class:`BagWriteError`."""
        if isinstance(value, Storage):
            return value
        try:
            return cls(str(value).lower())
        except ValueError:
            raise BagWriteError(
                f"storage {value!r}: must be 'mcap' or 'sqlite3'"
            ) from None

    @property
    def plugin(self) -> StoragePlugin:
        """The rosbags storage plugin."""
        return StoragePlugin.MCAP if self is Storage.MCAP else StoragePlugin.SQLITE3


@lru_cache(maxsize=1)
def jazzy_typestore() -> Typestore:
    """The rosbags type store of ROS 2 Jazzy (one shared instance; do not register into it)."""
    return get_typestore(Stores.ROS2_JAZZY)


def _one_line(text: object) -> str:
    return ' '.join(str(text).split())


# --------------------------------------------------------------------------------------------
# Serialisation helpers (records -> CDR without rclpy)


def record_cdr(record: Record) -> bytes:
    """CDR bytes of the ``std_msgs/msg/Float64MultiArray`` carrying ``record``.

    Byte-identical to ``rclpy.serialization.serialize_message(convert.to_msg(record))``.
    """
    ts = jazzy_typestore()
    wire = to_wire(record)
    dim_t = ts.types['std_msgs/msg/MultiArrayDimension']
    layout_t = ts.types['std_msgs/msg/MultiArrayLayout']
    msg = ts.types[FLOAT64_MULTI_ARRAY](
        layout=layout_t(
            dim=[dim_t(label=d.label, size=d.size, stride=d.stride) for d in wire.dims],
            data_offset=wire.data_offset,
        ),
        data=np.asarray(wire.data, dtype=np.float64),
    )
    return bytes(ts.serialize_cdr(msg, FLOAT64_MULTI_ARRAY))


def value_cdr(msgtype: str, value: float | bool | int) -> bytes:
    """CDR bytes of a plain message: ``std_msgs/msg/Float64`` (a float), ``std_msgs/msg/Bool``
    (a flag) or ``rosgraph_msgs/msg/Clock`` (``value`` = time in ns)."""
    ts = jazzy_typestore()
    if msgtype == FLOAT64:
        msg: object = ts.types[FLOAT64](data=float(value))
    elif msgtype == BOOL:
        msg = ts.types[BOOL](data=bool(value))
    elif msgtype == CLOCK:
        ns = int(value)
        stamp = ts.types['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9)
        msg = ts.types[CLOCK](clock=stamp)
    else:
        raise BagWriteError(f'msgtype {msgtype!r}: value_cdr takes {FLOAT64}, {BOOL} or {CLOCK}')
    return bytes(ts.serialize_cdr(msg, msgtype))


# --------------------------------------------------------------------------------------------
# Writing


def _is_bag_entry(p: Path) -> bool:
    name = p.name
    if not p.is_file():
        return False
    if name in _BAG_DIR_NAMES or p.suffix in _BAG_FILE_SUFFIXES:
        return True
    return any(name.endswith(s + x) for s in _BAG_FILE_SUFFIXES for x in _BAG_DIR_EXTRAS)


def _remove_bag(path: Path) -> None:
    """Delete the bag folder ``path``; refuse when it holds anything but bag files."""
    if not path.is_dir():
        raise BagWriteError(
            f'output {str(path)!r} exists and is not a bag folder; not overwriting it even '
            'with overwrite=True: choose another output path'
        )
    entries = list(path.iterdir())
    foreign = sorted(p.name for p in entries if not _is_bag_entry(p))
    if foreign:
        raise BagWriteError(
            f'output {str(path)!r} exists and holds files that are not part of a bag '
            f'({", ".join(foreign[:5])}); not overwriting it even with overwrite=True: '
            'choose another output path'
        )
    for p in entries:
        p.unlink()
    path.rmdir()


def _flush_storage(writer: Writer) -> None:
    """Make every message written so far durable (see the module docstring)."""
    storage: Any = writer.storage
    if storage is None:
        return
    conn = getattr(storage, 'conn', None)
    if isinstance(conn, sqlite3.Connection):  # Sqlite3Writer: commit the implicit transaction
        conn.commit()
        return
    chunk = getattr(storage, 'chunk', None)
    bio = getattr(storage, 'bio', None)
    if chunk is not None and bio is not None:  # McapWriter: write the pending chunk out
        if chunk.msgs:
            storage.close_chunk()
        bio.flush()
        os.fsync(bio.fileno())


class BagWriterSession:
    """One bag being written: rosbags ``Writer`` (version 9, Jazzy types), counts per topic.

    Use it as a context manager (or call :meth:`open` and :meth:`close` in ``try/finally``).
    Leaving the ``with`` block closes the bag (summary and ``metadata.yaml`` written) also
    when an exception leaves it: a recorder keeps what it recorded. Only if closing fails is
    the bag aborted (as rosbags' own context manager does) and the error raised.

    Parameters
    ----------
    path : str or Path
        Bag folder to create. Its parent folders are created; nothing is written outside it.
    storage : {'mcap', 'sqlite3'} or Storage, default 'mcap'
        Storage plugin.
    overwrite : bool, default False
        Replace an existing bag folder at ``path``. Without it an existing ``path`` is a
        :class:`BagWriteError`. Even with it, a folder holding anything but bag files
        (``metadata.yaml``, ``*.mcap``, ``*.db3`` and their journals,
        ``recorder_counts.json``) is never deleted.
    custom_data : mapping of str to str, optional
        Written to ``custom_data`` of ``metadata.yaml`` (e.g. :data:`NAMESPACE_KEY`).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        storage: Storage | str = Storage.MCAP,
        overwrite: bool = False,
        custom_data: Mapping[str, str] | None = None,
    ) -> None:
        self.path = Path(path)
        self.storage = Storage.parse(storage)
        self.overwrite = bool(overwrite)
        self._custom = dict(custom_data or {})
        self._writer: Writer | None = None
        self._conns: dict[str, Connection] = {}
        self._counts: dict[str, int] = {}
        self._closed = False

    # lifecycle ---------------------------------------------------------------------------

    @property
    def is_open(self) -> bool:
        """The bag is open for writing."""
        return self._writer is not None

    def open(self) -> BagWriterSession:
        """Create the bag folder and its storage file.

        Raises:
            BagWriteError: ``path`` exists (and ``overwrite`` is False, or it is no bag
                folder), or the bag was opened before.
        """
        if self._writer is not None or self._closed:
            raise BagWriteError(f'bag {str(self.path)!r}: a session opens its bag only once')
        if self.path.exists() or self.path.is_symlink():
            if not self.overwrite:
                raise BagWriteError(
                    f'bag {str(self.path)!r} exists already; not overwriting it: choose '
                    'another output path or set overwrite=True'
                )
            _remove_bag(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        writer = Writer(self.path, version=BAG_VERSION, storage_plugin=self.storage.plugin)
        for key, value in self._custom.items():
            writer.set_custom_data(str(key), str(value))
        try:
            writer.open()
        except WriterError as exc:
            raise BagWriteError(f'bag {str(self.path)!r}: {_one_line(exc)}') from None
        self._writer = writer
        return self

    def close(self) -> dict[str, int]:
        """Write the summary and ``metadata.yaml``; return the counts per topic. Idempotent."""
        writer, self._writer = self._writer, None
        if writer is not None:
            self._closed = True
            try:
                writer.close()
            except BaseException:
                writer.abort()
                raise
        return self.counts

    def abort(self) -> None:
        """Close the storage without summary and ``metadata.yaml`` (data may be lost)."""
        writer, self._writer = self._writer, None
        if writer is not None:
            self._closed = True
            writer.abort()

    def __enter__(self) -> BagWriterSession:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # writing -----------------------------------------------------------------------------

    def _require_open(self) -> Writer:
        if self._writer is None:
            raise BagWriteError(f'bag {str(self.path)!r} is not open; call open() first')
        return self._writer

    def has_topic(self, topic: str) -> bool:
        """``topic`` has been added."""
        return topic in self._conns

    def add_topic(
        self,
        topic: str,
        msgtype: str,
        *,
        offered_qos: Sequence[Qos] = (),
        msgdef: str | None = None,
        rihs01: str | None = None,
    ) -> None:
        """Add ``topic`` of ``msgtype`` (``'pkg/msg/Type'``); a second call with the same
        type does nothing.

        The message definition and the RIHS01 hash come from the Jazzy type store unless
        both ``msgdef`` and ``rihs01`` are given (types that store does not know).

        Raises:
            BagWriteError: the bag is not open, the type is unknown to the Jazzy store (and
                no msgdef/rihs01 given), or ``topic`` was added with another type.
        """
        writer = self._require_open()
        old = self._conns.get(topic)
        if old is not None:
            if old.msgtype != msgtype:
                raise BagWriteError(
                    f'topic {topic!r} is in the bag as {old.msgtype!r}; cannot add it again '
                    f'as {msgtype!r}'
                )
            return
        ts = jazzy_typestore()
        if msgdef is None or rihs01 is None:
            if msgtype not in ts.types:
                raise BagWriteError(
                    f'topic {topic!r}: type {msgtype!r} is not in the ROS 2 Jazzy type store; '
                    'give msgdef and rihs01, or do not record this topic'
                )
            conn = writer.add_connection(
                topic, msgtype, typestore=ts, offered_qos_profiles=list(offered_qos)
            )
        else:
            conn = writer.add_connection(
                topic, msgtype, msgdef=msgdef, rihs01=rihs01,
                offered_qos_profiles=list(offered_qos),
            )
        self._conns[topic] = conn
        self._counts[topic] = 0

    def write(self, topic: str, data: bytes | memoryview, timestamp_ns: int) -> None:
        """Append one message (raw CDR ``data``) on ``topic`` at ``timestamp_ns`` (ns).

        Raises:
            BagWriteError: the bag is not open, ``topic`` was not added, or the time stamp is
                negative.
        """
        writer = self._require_open()
        conn = self._conns.get(topic)
        if conn is None:
            raise BagWriteError(
                f'topic {topic!r} is not in bag {str(self.path)!r}; call add_topic() first'
            )
        stamp = int(timestamp_ns)
        if stamp < 0:
            raise BagWriteError(f'topic {topic!r}: timestamp_ns = {stamp}: must be >= 0')
        writer.write(conn, stamp, data)
        self._counts[topic] += 1

    def flush(self) -> None:
        """Make every message written so far durable (see the module docstring)."""
        writer = self._require_open()
        _flush_storage(writer)

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic (a copy)."""
        return dict(self._counts)

    @property
    def message_count(self) -> int:
        """Messages written, all topics."""
        return sum(self._counts.values())

    @property
    def storage_file(self) -> Path:
        """The storage file inside the bag folder."""
        suffix = '.mcap' if self.storage is Storage.MCAP else '.db3'
        return self.path / f'{self.path.name}{suffix}'


# --------------------------------------------------------------------------------------------
# Reading: raw


class RawMessage(NamedTuple):
    """One message of a bag as stored: topic, type, time stamp (ns), CDR bytes."""

    topic: str
    msgtype: str
    timestamp_ns: int
    data: bytes


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a bag.

    Attributes:
        name: topic name.
        msgtype: ``'pkg/msg/Type'``.
        count: messages, as the bag's index/metadata says.
        type_hash: ``'RIHS01_...'`` from the bag, ``''`` when the bag has none.
        offered_qos: QoS profiles offered by the recorded publishers (rosbags ``Qos``).
    """

    name: str
    msgtype: str
    count: int
    type_hash: str
    offered_qos: tuple[Qos, ...] = ()


@dataclass(frozen=True)
class BagInfo:
    """Summary of a bag.

    Attributes:
        path: the bag folder (or storage file) read.
        storage: ``'mcap'`` or ``'sqlite3'``.
        topics: :class:`TopicInfo` by topic name.
        message_count: messages, all topics.
        start_ns: time stamp of the first message (ns), ``None`` for an empty bag.
        end_ns: time stamp of the last message (ns, inclusive), ``None`` for an empty bag.
        ros_distro: the writer's distro (``'jazzy'``, ``'rosbags'``), or ``''``.
        custom_data: ``custom_data`` of the metadata.
        namespace: the recorded namespace (``custom_data[NAMESPACE_KEY]``, else the parent of
            the ``.../state`` topic, else ``''``).
    """

    path: Path
    storage: str
    topics: Mapping[str, TopicInfo]
    message_count: int
    start_ns: int | None
    end_ns: int | None
    ros_distro: str = ''
    custom_data: Mapping[str, str] = field(default_factory=dict)
    namespace: str = ''

    @property
    def counts(self) -> dict[str, int]:
        """Messages per topic."""
        return {name: t.count for name, t in self.topics.items()}


def _storage_files(path: Path) -> list[Path]:
    return sorted(p for p in path.iterdir() if p.is_file() and p.suffix in _BAG_FILE_SUFFIXES)


def _reader_path(path: Path) -> Path:
    """The path to hand to rosbags' Reader, or BagReadError for what is no bag."""
    if not path.exists():
        raise BagReadError(f'bag {str(path)!r}: no such file or directory')
    if path.is_file() and path.name == 'metadata.yaml':
        path = path.parent
    if path.is_dir():
        if (path / 'metadata.yaml').is_file():
            return path
        files = _storage_files(path)
        if files:
            raise BagReadError(
                f'bag {str(path)!r} has no metadata.yaml next to {files[0].name} (was the '
                f"writer killed?): recover it with hev_sim_node.bagio.recover_bag('{path}', "
                "'<new bag>') or read the storage file itself"
            )
        raise BagReadError(
            f'{str(path)!r} is not a rosbag2 bag: no metadata.yaml and no .mcap/.db3 file'
        )
    if path.suffix not in _BAG_FILE_SUFFIXES:
        raise BagReadError(
            f'{str(path)!r} is not a rosbag2 bag: give a bag folder or a .mcap/.db3 file'
        )
    return path


def _storage_name(path: Path) -> str:
    """Storage file (for messages) inside a bag folder, or the file itself."""
    if path.is_dir():
        files = _storage_files(path)
        return files[0].name if len(files) == 1 else str(path)
    return path.name


def _corrupt(path: Path, exc: BaseException) -> BagReadError:
    return BagReadError(
        f'bag {str(path)!r}: storage file {_storage_name(path)} is truncated or corrupt: '
        f'{type(exc).__name__}: {_one_line(exc)}'
    )


@contextmanager
def _open_reader(path: str | os.PathLike[str]) -> Iterator[tuple[Path, Reader]]:
    rpath = _reader_path(Path(path))
    try:
        reader = Reader(rpath)
        reader.open()
    except BagReadError:
        raise
    except ReaderError as exc:
        text = _one_line(exc)
        if 'metadata' in text.lower() or 'yaml' in text.lower():
            raise BagReadError(f'bag {str(rpath)!r}: bad metadata.yaml: {text}') from None
        raise _corrupt(rpath, exc) from None
    except Exception as exc:  # noqa: BLE001 - apsw, struct, OSError, ... from a broken file
        raise _corrupt(rpath, exc) from None
    try:
        yield rpath, reader
    finally:
        try:
            reader.close()
        except Exception:  # noqa: BLE001, S110 - closing a broken storage; the error is raised
            pass


def _infer_namespace(custom: Mapping[str, str], topics: Mapping[str, TopicInfo]) -> str:
    ns = custom.get(NAMESPACE_KEY, '')
    if ns:
        return ns
    parents = {
        name.rsplit('/', 1)[0] or '/'
        for name, t in topics.items()
        if name.rsplit('/', 1)[-1] in _SCHEMA_OF_TOPIC and t.msgtype == FLOAT64_MULTI_ARRAY
    }
    return parents.pop() if len(parents) == 1 else ''


def _info(rpath: Path, reader: Reader) -> BagInfo:
    topics: dict[str, TopicInfo] = {}
    for conn in reader.connections:
        old = topics.get(conn.topic)
        qos = tuple(getattr(conn.ext, 'offered_qos_profiles', ()) or ())
        if old is None:
            topics[conn.topic] = TopicInfo(conn.topic, conn.msgtype, conn.msgcount,
                                           conn.digest or '', qos)
        else:  # several connections of one topic (other publishers' QoS): sum them
            topics[conn.topic] = TopicInfo(conn.topic, old.msgtype, old.count + conn.msgcount,
                                           old.type_hash or conn.digest or '',
                                           old.offered_qos + qos)
    count = reader.message_count
    custom = dict(getattr(reader.storage.metadata, 'custom', None) or {})
    if rpath.is_dir():
        storage = 'mcap' if any(p.suffix == '.mcap' for p in _storage_files(rpath)) else 'sqlite3'
    else:
        storage = 'mcap' if rpath.suffix == '.mcap' else 'sqlite3'
    return BagInfo(
        path=rpath,
        storage=storage,
        topics=MappingProxyType(topics),
        message_count=count,
        start_ns=reader.start_time if count else None,
        end_ns=reader.end_time - 1 if count else None,
        ros_distro=reader.ros_distro or '',
        custom_data=MappingProxyType(custom),
        namespace=_infer_namespace(custom, topics),
    )


def bag_info(path: str | os.PathLike[str]) -> BagInfo:
    """Summary of the bag at ``path`` (folder, ``metadata.yaml`` or storage file).

    An empty bag is no error here (``message_count == 0``).

    Raises:
        BagReadError: path missing, not a bag, unreadable metadata or storage.
    """
    with _open_reader(path) as (rpath, reader):
        return _info(rpath, reader)


def _select(info: BagInfo, topics: Iterable[str] | None) -> list[str]:
    """Topic names of ``info`` selected by ``topics`` (names or table keys)."""
    if topics is None:
        return list(info.topics)
    keys = {row.key: row.topic for row in TABLE}
    out: list[str] = []
    for t in topics:
        name = t
        if t not in info.topics and t in keys:
            name = join_topic(info.namespace, keys[t])
        if name not in info.topics:
            have = ', '.join(sorted(info.topics)) or 'none'
            raise BagReadError(f'bag {str(info.path)!r} has no topic {t!r}; topics: {have}')
        if name not in out:
            out.append(name)
    return out


def _iter(
    rpath: Path, reader: Reader, names: Sequence[str]
) -> Iterator[RawMessage]:
    conns = [c for c in reader.connections if c.topic in names]
    if not conns:
        return
    try:
        for conn, stamp, data in reader.messages(connections=conns):
            yield RawMessage(conn.topic, conn.msgtype, int(stamp), bytes(data))
    except BagReadError:
        raise
    except Exception as exc:  # noqa: BLE001 - anything a broken storage raises
        raise _corrupt(rpath, exc) from None


def iter_messages(
    path: str | os.PathLike[str], topics: Iterable[str] | None = None
) -> Iterator[RawMessage]:
    """The raw messages of the bag in time-stamp order (all topics, or ``topics``: names or
    table keys such as ``'state'``).

    Raises:
        BagReadError: as :func:`bag_info`; a topic of ``topics`` not in the bag; storage
            found truncated or corrupt while reading.
    """
    with _open_reader(path) as (rpath, reader):
        info = _info(rpath, reader)
        names = _select(info, topics)
        yield from _iter(rpath, reader, names)


# --------------------------------------------------------------------------------------------
# Reading: decoded


@dataclass(frozen=True, eq=False)
class TopicRun:
    """The messages of one topic, decoded.

    Attributes:
        name: topic name.
        msgtype: ``'pkg/msg/Type'``.
        schema: the schema label for Float64MultiArray topics, ``''`` otherwise.
        type_hash: ``'RIHS01_...'`` from the bag (``''`` when none).
        stamps_ns: int64 array (n,), receive time stamps in ns, ascending.
        records: the decoded messages: a :class:`~hev_msgs_py.schemas.Record` per message
            for schema topics, ``float`` for Float64, ``bool`` for Bool, ``int`` (ns) for
            Clock, the rosbags message for other Jazzy types, ``()`` for unknown types.
        values: numpy array: (n, n_fields) float64 for flat schemas (columns
            :attr:`columns`); (n, 6 + 10 * n_steps) float64 for PlannedTrajectory (the
            message data; ``records[i].points`` are the rows) when every plan has the same
            length, else an object array of 1-D arrays; (n,) float64 for Float64; (n,) bool for
            Bool; (n,) int64 ns for Clock; ``None`` otherwise.
        columns: column names of ``values`` for flat schemas, ``()`` otherwise.
        undecodable: messages left out because they do not decode to the topic's schema;
            only on the command topic (:data:`LENIENT_TOPICS`), where a faulty controller's
            messages are recorded as they were sent (the plant rejected and counted them).
            On every other topic such a message is a :class:`BagReadError`.
    """

    name: str
    msgtype: str
    schema: str
    type_hash: str
    stamps_ns: npt.NDArray[np.int64]
    records: tuple[Any, ...]
    values: npt.NDArray[Any] | None
    columns: tuple[str, ...] = ()
    undecodable: int = 0

    @property
    def count(self) -> int:
        """Messages on the topic."""
        return int(self.stamps_ns.shape[0])

    def column(self, name: str) -> npt.NDArray[np.float64]:
        """Column ``name`` of :attr:`values` (flat schemas): ``run['state'].column('soc')``."""
        if self.values is None or not self.columns:
            raise KeyError(f'topic {self.name!r} ({self.msgtype}) has no named columns')
        try:
            j = self.columns.index(name)
        except ValueError:
            raise KeyError(
                f'topic {self.name!r} ({self.schema}) has no column {name!r}; '
                f'columns: {", ".join(self.columns)}'
            ) from None
        return np.asarray(self.values[:, j], dtype=np.float64)


@dataclass(frozen=True, eq=False)
class BagRun:
    """A bag read back: :class:`BagInfo` plus a :class:`TopicRun` per topic read."""

    info: BagInfo
    topics: Mapping[str, TopicRun]

    @property
    def path(self) -> Path:
        """The bag read."""
        return self.info.path

    @property
    def storage(self) -> str:
        """``'mcap'`` or ``'sqlite3'``."""
        return self.info.storage

    @property
    def namespace(self) -> str:
        """Recorded namespace (see :class:`BagInfo`)."""
        return self.info.namespace

    @property
    def counts(self) -> dict[str, int]:
        """Messages recorded per topic read (undecodable commands included, see
        :attr:`TopicRun.undecodable`)."""
        return {name: t.count + t.undecodable for name, t in self.topics.items()}

    @property
    def start_ns(self) -> int | None:
        """First time stamp read (ns), ``None`` if no message was read."""
        firsts = [int(t.stamps_ns[0]) for t in self.topics.values() if t.count]
        return min(firsts) if firsts else None

    @property
    def end_ns(self) -> int | None:
        """Last time stamp read (ns, inclusive), ``None`` if no message was read."""
        lasts = [int(t.stamps_ns[-1]) for t in self.topics.values() if t.count]
        return max(lasts) if lasts else None

    @property
    def duration_s(self) -> float:
        """``end_ns - start_ns`` in s (0 for fewer than two stamps)."""
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) * 1e-9

    def topic(self, name: str) -> TopicRun:
        """The topic ``name`` (full name, or a table key like ``'state'``), else BagReadError."""
        if name in self.topics:
            return self.topics[name]
        (full,) = _select(self.info, [name]) if name not in self.info.topics else (name,)
        if full in self.topics:
            return self.topics[full]
        raise BagReadError(
            f'bag {str(self.path)!r}: topic {name!r} was not read; read it with '
            f'read_bag(path, topics=[..., {name!r}])'
        )

    __getitem__ = topic


LENIENT_TOPICS = frozenset({'command'})
"""Topics (last name component) whose undecodable messages are left out, not an error."""


def _schema_for(topic: str, first: Any) -> Schema[Any]:
    """Schema a Float64MultiArray topic carries: by its name for the table topics, else by
    the label of its first message."""
    token = topic.rsplit('/', 1)[-1]
    if token in _SCHEMA_OF_TOPIC:
        return _SCHEMA_OF_TOPIC[token]
    try:
        label = first.layout.dim[0].label
    except (AttributeError, IndexError):
        label = None
    name, _ = parse_label(label)
    schema = SCHEMAS.get(name)
    if schema is None:
        from hev_msgs_py.errors import WrongSchema

        raise WrongSchema(
            'hev_msgs_py', 'layout.dim[0].label', label,
            f'names no known schema; known: {", ".join(s.label for s in SCHEMAS.values())}',
        )
    return schema


def _decode_topic(
    path: Path, t: TopicInfo, msgs: list[tuple[int, bytes]]
) -> TopicRun:
    ts = jazzy_typestore()
    stamps = np.fromiter((m[0] for m in msgs), dtype=np.int64, count=len(msgs))
    if t.msgtype not in ts.types:
        return TopicRun(t.name, t.msgtype, '', t.type_hash, stamps, (), None)
    decoded: list[Any] = []
    for i, (stamp, data) in enumerate(msgs):
        try:
            decoded.append(ts.deserialize_cdr(data, t.msgtype))
        except Exception as exc:  # noqa: BLE001 - any deserialisation failure
            raise BagReadError(
                f'bag {str(path)!r}: topic {t.name!r} message {i} (t = {stamp} ns) is not a '
                f'valid {t.msgtype}: {type(exc).__name__}: {_one_line(exc)}'
            ) from None
    try:
        if t.msgtype == FLOAT64_MULTI_ARRAY:
            if not decoded:
                token = t.name.rsplit('/', 1)[-1]
                sch = _SCHEMA_OF_TOPIC.get(token)
                label = sch.label if sch else ''
                cols = sch.field_names if sch and sch.row_schema is None else ()
                width = len(cols) if cols else 0
                return TopicRun(t.name, t.msgtype, label, t.type_hash, stamps, (),
                                np.zeros((0, width)), cols)
            schema = _schema_for(t.name, decoded[0])
            lenient = t.name.rsplit('/', 1)[-1] in LENIENT_TOPICS
            records: list[Record] = []
            kept: list[int] = []
            for i, msg in enumerate(decoded):
                try:
                    records.append(from_multiarray(msg, schema))
                    kept.append(i)
                except SchemaError as exc:
                    if lenient:
                        continue
                    raise BagReadError(
                        f'bag {str(path)!r}: topic {t.name!r} message {i} '
                        f'(t = {msgs[i][0]} ns): {_one_line(exc)}'
                    ) from None
            skipped = len(decoded) - len(kept)
            if skipped:
                stamps = stamps[np.asarray(kept, dtype=np.int64)]
            if schema.row_schema is None:
                values = np.asarray([r.values() for r in records], dtype=np.float64)
                if not records:
                    values = np.zeros((0, len(schema.field_names)))
                return TopicRun(t.name, t.msgtype, schema.label, t.type_hash, stamps,
                                tuple(records), values, schema.field_names, skipped)
            flats = [r.flat() for r in records if isinstance(r, PlannedTrajectory)]
            if len({f.shape for f in flats}) == 1:
                values = np.stack(flats)
            else:
                values = np.empty(len(flats), dtype=object)
                values[:] = flats
            return TopicRun(t.name, t.msgtype, schema.label, t.type_hash, stamps,
                            tuple(records), values)
    except SchemaError as exc:  # label of an extra topic unknown / malformed
        raise BagReadError(f'bag {str(path)!r}: topic {t.name!r}: {_one_line(exc)}') from None
    if t.msgtype == FLOAT64:
        vals = np.asarray([float(m.data) for m in decoded], dtype=np.float64)
        return TopicRun(t.name, t.msgtype, '', t.type_hash, stamps,
                        tuple(vals.tolist()), vals)
    if t.msgtype == BOOL:
        flags = np.asarray([bool(m.data) for m in decoded], dtype=bool)
        return TopicRun(t.name, t.msgtype, '', t.type_hash, stamps,
                        tuple(flags.tolist()), flags)
    if t.msgtype == CLOCK:
        ns = np.asarray([int(m.clock.sec) * 10**9 + int(m.clock.nanosec) for m in decoded],
                        dtype=np.int64)
        return TopicRun(t.name, t.msgtype, '', t.type_hash, stamps, tuple(ns.tolist()), ns)
    return TopicRun(t.name, t.msgtype, '', t.type_hash, stamps, tuple(decoded), None)


def read_bag(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> BagRun:
    """Read and decode the bag at ``path`` (all topics, or ``topics``: names or table keys).

    Float64MultiArray topics are decoded with :func:`hev_msgs_py.schemas.from_multiarray`:
    ``.../state`` as PlantState, ``.../command`` as PowertrainCommand, ``.../plan`` as
    PlannedTrajectory, any other topic by the label of its first message. The counts read
    are checked against the bag's index (``metadata.yaml`` / mcap summary).

    Raises:
        BagReadError: path missing; not a bag; empty bag (no message at all); metadata or
            storage file truncated or corrupt (also: fewer messages in the storage than the
            metadata lists); a topic of ``topics`` missing; a message that does not decode
            (another schema label, bad values).
    """
    with _open_reader(path) as (rpath, reader):
        info = _info(rpath, reader)
        if info.message_count == 0:
            raise BagReadError(
                f'bag {str(rpath)!r} is empty: 0 messages on {len(info.topics)} topic(s)'
            )
        names = _select(info, topics)
        per: dict[str, list[tuple[int, bytes]]] = {n: [] for n in names}
        for m in _iter(rpath, reader, names):
            per[m.topic].append((m.timestamp_ns, m.data))
    short = {n: (len(per[n]), info.topics[n].count) for n in names
             if len(per[n]) != info.topics[n].count}
    if short:
        n, (got, want) = next(iter(short.items()))
        raise BagReadError(
            f'bag {str(rpath)!r}: storage file {_storage_name(rpath)} is truncated or corrupt: '
            f'topic {n!r} has {got} message(s), the bag index lists {want}'
        )
    runs = {n: _decode_topic(rpath, info.topics[n], per[n]) for n in names}
    return BagRun(info=info, topics=MappingProxyType(runs))


# --------------------------------------------------------------------------------------------
# Recovery of a bag whose writer was killed


def _u16(b: memoryview, o: int) -> int:
    return int.from_bytes(b[o:o + 2], 'little')


def _u32(b: memoryview, o: int) -> int:
    return int.from_bytes(b[o:o + 4], 'little')


def _u64(b: memoryview, o: int) -> int:
    return int.from_bytes(b[o:o + 8], 'little')


def _string(b: memoryview, o: int) -> tuple[str, int]:
    n = _u32(b, o)
    if o + 4 + n > len(b):
        raise ValueError('string beyond its record')
    return bytes(b[o + 4:o + 4 + n]).decode(), o + 4 + n


def _records(buf: memoryview, pos: int) -> Iterator[tuple[int, memoryview]]:
    """MCAP records from ``pos`` up to the end or the first incomplete record."""
    end = len(buf)
    while pos + 9 <= end:
        op = buf[pos]
        size = _u64(buf, pos + 1)
        start = pos + 9
        if start + size > end:
            return
        yield op, buf[start:start + size]
        pos = start + size


@dataclass
class _Scan:
    schemas: dict[int, tuple[str, str, str]] = field(default_factory=dict)
    channels: dict[int, tuple[str, int, bytes]] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)


def _scan_records(records: Iterator[tuple[int, memoryview]], scan: _Scan, top: bool) -> None:
    for op, body in records:
        try:
            if op == 0x03:
                sid = _u16(body, 0)
                name, o = _string(body, 2)
                enc, o = _string(body, o)
                n = _u32(body, o)
                scan.schemas[sid] = (name, enc, bytes(body[o + 4:o + 4 + n]).decode())
            elif op == 0x04:
                cid = _u16(body, 0)
                sid = _u16(body, 2)
                topic, o = _string(body, 4)
                _enc, o = _string(body, o)
                n = _u32(body, o)
                scan.channels[cid] = (topic, sid, bytes(body[o + 4:o + 4 + n]))
            elif op == 0x05:
                scan.messages.append((_u16(body, 0), _u64(body, 6), bytes(body[22:])))
            elif op == 0x06 and top:
                o = 24
                usize = _u64(body, 16)
                crc = _u32(body, o)
                compression, o = _string(body, o + 4)
                csize = _u64(body, o)
                data = bytes(body[o + 8:o + 8 + csize])
                if len(data) != csize:
                    return
                raw = _mcap_decompress(data, compression, usize, crc)
                _scan_records(_records(memoryview(raw), 0), scan, top=False)
            elif op == 0x02:
                return
        except (ValueError, ReaderError, UnicodeDecodeError):
            return  # a damaged record: keep what came before


def _recover_mcap(file: Path) -> tuple[list[tuple[str, str, str, tuple[Qos, ...]]],
                                        list[tuple[str, int, bytes]]]:
    buf = memoryview(file.read_bytes())
    if bytes(buf[:8]) != b'\x89MCAP0\r\n':
        what = 'is empty' if not len(buf) else 'does not start with the MCAP magic'
        raise BagReadError(
            f'{str(file)!r} {what}: nothing to recover (was the writer killed before its '
            'first flush?)'
        )
    scan = _Scan()
    _scan_records(_records(buf, 8), scan, top=True)
    topics = []
    topic_of: dict[int, str] = {}
    for cid, (topic, sid, meta) in sorted(scan.channels.items()):
        name, enc, data = scan.schemas.get(sid, ('', '', ''))
        try:
            qos = tuple(_mcap_qos(meta))
        except Exception:  # noqa: BLE001 - QoS metadata is optional
            qos = ()
        topics.append((topic, name, data if enc == 'ros2msg' else '', qos))
        topic_of[cid] = topic
    msgs = [(topic_of[cid], stamp, data) for cid, stamp, data in scan.messages if cid in topic_of]
    return topics, msgs


def _recover_db3(file: Path) -> tuple[list[tuple[str, str, str, tuple[Qos, ...]]],
                                       list[tuple[str, int, bytes]]]:
    with tempfile.TemporaryDirectory(prefix='hev_recover_') as tmp:
        copy = Path(tmp) / file.name
        for p in file.parent.iterdir():  # the db3 and its journal (rolled back on open)
            if p.name == file.name or p.name.startswith(file.name + '-'):
                shutil.copy2(p, Path(tmp) / p.name)
        con = sqlite3.connect(copy)
        try:
            con.execute('SELECT count(*) FROM messages').fetchone()
        except sqlite3.Error as exc:
            raise BagReadError(f'{str(file)!r}: cannot recover: {_one_line(exc)}') from None
        finally:
            con.close()
        try:
            with Reader(copy) as reader:
                topics = [
                    (c.topic, c.msgtype, '', tuple(getattr(c.ext, 'offered_qos_profiles', ())))
                    for c in reader.connections
                ]
                msgs = [(c.topic, int(s), bytes(d)) for c, s, d in reader.messages()]
        except Exception as exc:  # noqa: BLE001
            raise BagReadError(f'{str(file)!r}: cannot recover: {_one_line(exc)}') from None
    return topics, msgs


def recover_bag(
    src: str | os.PathLike[str], dst: str | os.PathLike[str], *, overwrite: bool = False
) -> dict[str, int]:
    """Write a complete bag at ``dst`` from what the storage file of ``src`` holds.

    For a bag whose writer was killed (no ``metadata.yaml``; mcap without footer; sqlite3
    with a hot journal). ``src`` is left untouched. MCAP: every complete record up to the
    first incomplete one is kept. sqlite3: every committed message (a copy of the file is
    opened, which rolls an open transaction back). Topics whose type is not in the Jazzy
    type store are left out. Returns the counts per topic written to ``dst``.

    Raises:
        BagReadError: ``src`` missing, no single .mcap/.db3 file in it, or no complete
            message in it (``dst`` is then not created).
        BagWriteError: ``dst`` exists (and ``overwrite`` is False).
    """
    path = Path(src)
    if not path.exists():
        raise BagReadError(f'bag {str(path)!r}: no such file or directory')
    if path.is_dir():
        files = _storage_files(path)
        if len(files) != 1:
            raise BagReadError(
                f'{str(path)!r}: expected one .mcap or .db3 file, found '
                f'{", ".join(f.name for f in files) or "none"}'
            )
        file = files[0]
    else:
        file = path
    if file.suffix == '.mcap':
        topics, msgs = _recover_mcap(file)
        storage = Storage.MCAP
    elif file.suffix == '.db3':
        topics, msgs = _recover_db3(file)
        storage = Storage.SQLITE3
    else:
        raise BagReadError(f'{str(file)!r} is not a .mcap or .db3 file')
    ts = jazzy_typestore()
    names = [t for t in topics if t[1] in ts.types]
    known = {t[0] for t in names}
    if not any(m[0] in known for m in msgs):
        raise BagReadError(
            f'{str(file)!r} holds no complete message: nothing to recover (was the writer '
            'killed before its first flush?)'
        )
    ns = _infer_namespace({}, {t[0]: TopicInfo(t[0], t[1], 0, '') for t in names})
    custom = {NAMESPACE_KEY: ns} if ns else {}
    with BagWriterSession(dst, storage=storage, overwrite=overwrite, custom_data=custom) as out:
        for topic, msgtype, _msgdef, qos in names:
            out.add_topic(topic, msgtype, offered_qos=qos)
        for topic, stamp, data in sorted(msgs, key=lambda m: m[1]):
            if out.has_topic(topic):
                out.write(topic, data, stamp)
    return out.counts


# --------------------------------------------------------------------------------------------
# Command line: python -m hev_sim_node.bagio {info,recover}


def main(argv: Sequence[str] | None = None) -> int:
    """``info <bag>``: counts, time range, types; ``recover <bag> <new bag>``."""
    parser = argparse.ArgumentParser(prog='python -m hev_sim_node.bagio', description=__doc__
                                     and __doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='cmd', required=True)
    p_info = sub.add_parser('info', help='topics, types, hashes, counts and time range')
    p_info.add_argument('bag')
    p_rec = sub.add_parser('recover', help='rebuild a complete bag from a killed writer')
    p_rec.add_argument('bag')
    p_rec.add_argument('out')
    p_rec.add_argument('--overwrite', action='store_true')
    ns = parser.parse_args(argv)
    out = io.StringIO()
    try:
        if ns.cmd == 'info':
            info = bag_info(ns.bag)
            out.write(f'bag {info.path} ({info.storage}, {info.ros_distro or "?"}), '
                      f'namespace {info.namespace or "?"}: {info.message_count} messages')
            if info.start_ns is not None and info.end_ns is not None:
                out.write(f', {info.start_ns} .. {info.end_ns} ns '
                          f'({(info.end_ns - info.start_ns) * 1e-9:.3f} s)')
            out.write('\n')
            for t in info.topics.values():
                out.write(f'  {t.name}: {t.count} x {t.msgtype} {t.type_hash}\n')
        else:
            counts = recover_bag(ns.bag, ns.out, overwrite=ns.overwrite)
            out.write(f'recovered {sum(counts.values())} messages into {ns.out}\n')
            for name, n in counts.items():
                out.write(f'  {name}: {n}\n')
    except (BagReadError, BagWriteError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    sys.stdout.write(out.getvalue())
    return 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
