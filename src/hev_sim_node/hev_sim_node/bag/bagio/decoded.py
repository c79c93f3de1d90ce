"""Reading a bag decoded: :func:`read_bag` gives a :class:`BagRun`, per topic a
:class:`TopicRun` of records (via :mod:`hev_msgs_py.schemas`) and numpy values."""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import numpy.typing as npt

from hev_msgs_py.errors import SchemaError
from hev_msgs_py.schemas import (
    SCHEMAS,
    PlannedTrajectory,
    Record,
    Schema,
    from_multiarray,
    parse_label,
)

from .common import (
    BOOL,
    CLOCK,
    FLOAT64,
    FLOAT64_MULTI_ARRAY,
    _SCHEMA_OF_TOPIC,
    BagReadError,
    _one_line,
    jazzy_typestore,
)
from .reader import BagInfo, TopicInfo, _info, _iter, _open_reader, _select, _storage_name

__all__ = ['TopicRun', 'BagRun', 'LENIENT_TOPICS', 'read_bag']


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
