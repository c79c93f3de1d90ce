"""Exceptions of the interface package :mod:`hev_msgs_py`.

Every exception subclasses :class:`HevMsgsError` and ``ValueError``, so callers can catch
either. A :class:`SchemaError` carries the schema label, the field, the value and (for the
rows of a 2-D schema) the row index as attributes, and its message names all of them and says
what to fix::

    hev_msgs_py/PowertrainCommand@1: field 'tau_b_nm' = -5.0: must be >= 0 (...)

ROS-free: imports nothing beyond the standard library.
"""

from __future__ import annotations

__all__ = [
    'HevMsgsError',
    'SchemaError',
    'WrongSchema',
    'WrongVersion',
    'WrongLength',
    'WrongLayout',
    'NonFinite',
    'BadValue',
    'TopicNameError',
]


class HevMsgsError(Exception):
    """Base class of every error raised by :mod:`hev_msgs_py`."""


class SchemaError(HevMsgsError, ValueError):
    """A message does not match its schema.

    Attributes:
        schema: label of the schema checked against (``'hev_msgs_py/PlantState@1'``), or the
            plain message type (``'std_msgs/Float64'``).
        field: name of the offending field, or of the layout part (``'layout.dim[0].label'``,
            ``'data'``); two fields checked together are joined by a comma (``'u_c1,u_c2'``).
        value: the offending value.
        row: row index for the per-step rows of a 2-D schema (PlannedTrajectory), else ``None``.
        reason: what is wrong and what to do, without the prefix.
    """

    def __init__(
        self,
        schema: str,
        field: str,
        value: object,
        reason: str,
        *,
        row: int | None = None,
    ) -> None:
        where = f'row {row} ' if row is not None else ''
        names = field.split(',')
        if len(names) == 1:
            shown = f"{where}field '{field}' = {value!r}"
        else:
            shown = f"{where}fields ({', '.join(names)}) = {value!r}"
        super().__init__(f'{schema}: {shown}: {reason}')
        self.schema = schema
        self.field = field
        self.value = value
        self.row = row
        self.reason = reason


class WrongSchema(SchemaError):
    """The label is malformed, or names another schema than the one expected."""


class WrongVersion(WrongSchema):
    """The label names the expected schema, but another version of it."""


class WrongLength(SchemaError):
    """``data`` has more or fewer values than the schema's fields (and rows) need."""


class WrongLayout(SchemaError):
    """``layout`` (dims, sizes, strides, data_offset) or the type of ``data`` is wrong."""


class NonFinite(SchemaError):
    """A field holds NaN or +-inf."""


class BadValue(SchemaError):
    """A field is not an integer where it must be, is outside its allowed set or range,
    or a combination of fields (a clutch pair) is not allowed."""


class TopicNameError(HevMsgsError, ValueError):
    """A namespace or topic name breaks the ROS 2 name rules."""
