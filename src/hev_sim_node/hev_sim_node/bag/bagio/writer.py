"""Writing a bag: :class:`BagWriterSession` (rosbags ``Writer``, version 9, Jazzy types), and
:meth:`~BagWriterSession.flush`, which bounds what a killed writer loses (see
:mod:`hev_sim_node.bag.bagio`)."""

from __future__ import annotations

import os
import sqlite3
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import Writer, WriterError

from .common import (
    BAG_VERSION,
    _BAG_DIR_EXTRAS,
    _BAG_DIR_NAMES,
    _BAG_FILE_SUFFIXES,
    BagWriteError,
    Storage,
    _one_line,
    jazzy_typestore,
)

__all__ = ['BagWriterSession']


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
