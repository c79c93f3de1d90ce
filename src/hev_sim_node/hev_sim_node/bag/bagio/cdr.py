"""Serialisation helpers: records and plain values to CDR bytes, without rclpy."""

from __future__ import annotations

import numpy as np

from hev_msgs_py.schemas import Record, to_wire

from .common import BOOL, CLOCK, FLOAT64, FLOAT64_MULTI_ARRAY, BagWriteError, jazzy_typestore

__all__ = ['record_cdr', 'value_cdr']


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
