"""Records <-> ``std_msgs`` message objects (imports ``std_msgs.msg`` only, never rclpy).

``to_msg(record)`` builds the ``std_msgs/Float64MultiArray`` described in
:mod:`hev_msgs_py.schemas`; ``from_msg(msg, schema)`` checks label, data and layout and returns
the record, raising a :class:`~hev_msgs_py.errors.SchemaError` subclass. ``from_msg`` also
takes messages deserialised by ``rosbags`` (same attribute names).
"""

from __future__ import annotations

import array
import math
import numbers
from typing import Any, TypeVar

from std_msgs.msg import Bool, Float64, Float64MultiArray, MultiArrayDimension, MultiArrayLayout

from .errors import BadValue, NonFinite
from .schemas import Record, Schema, check_rows, from_multiarray, schema_of, to_wire

__all__ = [
    'to_msg',
    'rows_to_msgs',
    'from_msg',
    'float64_msg',
    'float64_value',
    'bool_msg',
]

R = TypeVar('R', bound=Record)


def to_msg(record: Record) -> Float64MultiArray:
    """``std_msgs/Float64MultiArray`` carrying ``record`` (label in ``layout.dim[0].label``)."""
    wire = to_wire(record)
    layout = MultiArrayLayout(
        dim=[MultiArrayDimension(label=d.label, size=d.size, stride=d.stride) for d in wire.dims],
        data_offset=wire.data_offset,
    )
    # array.array('d') is taken as is by the generated setter (a list is checked per element)
    return Float64MultiArray(layout=layout, data=array.array('d', wire.data.tobytes()))


def rows_to_msgs(schema: Schema[Any] | type[Any], rows: Any) -> list[Float64MultiArray]:
    """One ``Float64MultiArray`` per row of a flat schema, validated in one vectorised pass.

    Equal to ``[to_msg(record) for record in records]`` for the records of ``rows``, without
    building the records (the plant publishes ten states per control step this way).

    Raises:
        WrongLength, NonFinite, BadValue: see :func:`hev_msgs_py.schemas.check_rows`.
    """
    sch = schema_of(schema)
    arr = check_rows(sch, rows)
    n = sch.n_fields
    layout = MultiArrayLayout(dim=[MultiArrayDimension(label=sch.label, size=n, stride=n)],
                              data_offset=0)
    return [Float64MultiArray(layout=layout, data=array.array('d', row.tobytes()))
            for row in arr]


def from_msg(msg: Float64MultiArray | Any, schema: Schema[R] | type[R]) -> R:
    """The record of type ``schema`` carried by ``msg``.

    Raises:
        WrongSchema, WrongVersion: ``layout.dim[0].label`` is not ``schema``'s label.
        WrongLength, NonFinite, BadValue: the data (see :func:`hev_msgs_py.schemas.decode`).
        WrongLayout: dims, sizes, strides or ``data_offset`` disagree with the record.
    """
    return from_multiarray(msg, schema)


def _finite(value: object, name: str, kind: str) -> float:
    if not isinstance(value, numbers.Real):
        raise BadValue(kind, name, value, f'must be a real number, not {type(value).__name__}')
    try:
        x = float(value)
    except OverflowError:
        raise NonFinite(kind, name, value, 'does not fit a float64') from None
    if not math.isfinite(x):
        raise NonFinite(kind, name, x, 'is not finite; NaN and inf never cross a topic')
    return x


def float64_msg(value: float, *, name: str = 'data') -> Float64:
    """``std_msgs/Float64`` with ``data = value`` (finite; ``name`` names it in errors).

    Raises:
        NonFinite: ``value`` is NaN or inf.
        BadValue: ``value`` is not a real number.
    """
    return Float64(data=_finite(value, name, 'std_msgs/Float64'))


def float64_value(msg: Float64 | Any, *, name: str = 'data') -> float:
    """``msg.data`` of a ``std_msgs/Float64`` (or rosbags equivalent), checked finite."""
    return _finite(getattr(msg, 'data', None), name, 'std_msgs/Float64')


def bool_msg(flag: bool) -> Bool:
    """``std_msgs/Bool`` with ``data = bool(flag)``."""
    return Bool(data=bool(flag))
