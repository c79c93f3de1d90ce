"""Layout: a record as a Float64MultiArray's ``layout`` and ``data``, without std_msgs.

:func:`from_multiarray` duck-types any object with ``layout.dim[i].label/size/stride``,
``layout.data_offset`` and ``data`` (a std_msgs message, or one deserialised by ``rosbags``).
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from ..errors import WrongLayout, WrongSchema
from .codec import decode, encode
from .description import FloatArray, R, Schema, _short
from .plan import PLAN_POINT, PlannedTrajectory
from .records import Record, schema_of

__all__ = ['Dim', 'Wire', 'to_wire', 'from_wire', 'from_multiarray']


@dataclass(frozen=True)
class Dim:
    """One ``std_msgs/MultiArrayDimension``: label, size, stride."""

    label: str
    size: int
    stride: int


@dataclass(frozen=True, eq=False)
class Wire:
    """A Float64MultiArray's content: ``layout.dim``, ``layout.data_offset`` and ``data``."""

    dims: tuple[Dim, ...]
    data_offset: int
    data: FloatArray


def to_wire(record: Record) -> Wire:
    """Layout and data of ``record`` as the :mod:`hev_msgs_py.schemas` docstring describes."""
    label, _ = encode(record)
    schema = record.SCHEMA
    if isinstance(record, PlannedTrajectory):
        n, m = record.n_steps, PLAN_POINT.n_fields
        return Wire(
            dims=(Dim(label, n, n * m), Dim(PLAN_POINT.label, m, m)),
            data_offset=schema.n_fields,
            data=record.flat(),
        )
    n = schema.n_fields
    return Wire(dims=(Dim(label, n, n),), data_offset=0, data=np.asarray(record.values()))


def _expected_dims(record: Record) -> tuple[tuple[Dim, ...], int]:
    schema = record.SCHEMA
    if schema.row_schema is None:
        n = schema.n_fields
        return (Dim(schema.label, n, n),), 0
    wire = to_wire(record)
    return wire.dims, wire.data_offset


def from_wire(
    dims: Sequence[Any], data_offset: object, data: object, schema: Schema[R] | type[R]
) -> R:
    """Record from a layout (items with ``label``, ``size``, ``stride``) and data.

    The label of ``dims[0]`` is checked first (WrongSchema/WrongVersion), then the data
    (:func:`decode`), then that every dim and ``data_offset`` agree with the record
    (WrongLayout).
    """
    sch = schema_of(schema)
    label = sch.label
    try:
        dim_list = list(dims)
        got = [(d.label, d.size, d.stride) for d in dim_list]
    except (AttributeError, TypeError) as exc:
        raise WrongLayout(
            label, 'layout.dim', _short(dims), f'must be MultiArrayDimensions ({exc})'
        ) from None
    if not got:
        raise WrongSchema(label, 'layout.dim', [], f'is empty; dim[0].label must be {label!r}')
    record = decode(got[0][0], data, sch)
    want_dims, want_offset = _expected_dims(record)
    if len(got) != len(want_dims):
        raise WrongLayout(
            label, 'layout.dim', [g[0] for g in got],
            f'has {len(got)} dim(s), {label} has {len(want_dims)}: '
            + ', '.join(f'({d.label!r}, {d.size}, {d.stride})' for d in want_dims),
        )
    for i, (g, w) in enumerate(zip(got, want_dims)):
        if g[0] != w.label:
            raise WrongLayout(label, f'layout.dim[{i}].label', g[0], f'must be {w.label!r}')
        for part, gv, wv in (('size', g[1], w.size), ('stride', g[2], w.stride)):
            if not isinstance(gv, numbers.Integral) or int(gv) != wv:
                raise WrongLayout(label, f'layout.dim[{i}].{part}', gv, f'must be {wv}')
    if not isinstance(data_offset, numbers.Integral) or int(data_offset) != want_offset:
        raise WrongLayout(label, 'layout.data_offset', data_offset, f'must be {want_offset}')
    return record


def from_multiarray(msg: Any, schema: Schema[R] | type[R]) -> R:
    """Record from any Float64MultiArray-like object (std_msgs, rosbags), see :func:`from_wire`."""
    label = schema_of(schema).label
    try:
        layout = msg.layout
        dims = layout.dim
        offset = layout.data_offset
        data = msg.data
    except AttributeError as exc:
        raise WrongLayout(
            label, 'layout', type(msg).__name__, f'is not a Float64MultiArray ({exc})'
        ) from None
    return from_wire(dims, offset, data, schema)
