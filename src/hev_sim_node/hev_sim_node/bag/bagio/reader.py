"""Reading a bag raw: :func:`bag_info` (the summary) and :func:`iter_messages` (the CDR
messages in time-stamp order), with every failure a one-line :class:`BagReadError`."""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import NamedTuple

from rosbags.interfaces import Qos
from rosbags.rosbag2 import Reader, ReaderError

from hev_msgs_py.topics import TABLE, join_topic

from .common import (
    FLOAT64_MULTI_ARRAY,
    NAMESPACE_KEY,
    _BAG_FILE_SUFFIXES,
    _SCHEMA_OF_TOPIC,
    BagReadError,
    _one_line,
)

__all__ = ['RawMessage', 'TopicInfo', 'BagInfo', 'bag_info', 'iter_messages']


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
                f"writer killed?): recover it with hev_sim_node.bag.bagio.recover_bag('{path}', "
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
