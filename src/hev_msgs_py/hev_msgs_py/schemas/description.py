"""Schema description: :class:`Field`, :class:`RowCheck` and :class:`Schema` (no records).

What a field may hold (unit, integer, allowed set, enum, bounds) and the ordered fields of a
message; :mod:`.validation` checks values against them, :mod:`.records` builds them from the
record classes.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING, Any, Callable, Generic, TypeVar

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:  # pragma: no cover
    from .records import Record

__all__ = ['PACKAGE', 'MAX_EXACT_INT', 'FloatArray', 'Field', 'RowCheck', 'Schema']

PACKAGE = 'hev_msgs_py'
"""Package part of every label."""

MAX_EXACT_INT = 2**53
"""Largest magnitude an integer field may hold: float64 represents every integer up to it."""

R = TypeVar('R', bound='Record')

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Field:
    """One field of a schema: its name, unit and meaning, and what values it may hold.

    Attributes:
        name: field name, carrying its unit (``tau_e_nm``).
        unit: SI unit (``'N*m'``, ``'rad/s'``; ``'1'`` dimensionless; ``'-'`` enum or flag;
            ``'count'`` counter).
        description: what the value means, sign convention included.
        integer: the value must be an integer (exact in float64).
        allowed: the only values allowed (implies ``integer``), or ``None``.
        enum: the IntEnum the value is decoded to (implies ``allowed``), or ``None``.
        minimum: inclusive lower bound, or ``None``.
        maximum: inclusive upper bound, or ``None``.
        exclusive_minimum: exclusive lower bound, or ``None``.
    """

    name: str
    unit: str
    description: str
    integer: bool = False
    allowed: tuple[int, ...] | None = None
    enum: type[IntEnum] | None = None
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: float | None = None

    def __post_init__(self) -> None:
        if self.enum is not None and self.allowed is None:
            object.__setattr__(self, 'allowed', tuple(int(m) for m in self.enum))
        if self.allowed is not None:
            object.__setattr__(self, 'integer', True)
        if self.integer:
            if self.minimum is None:
                object.__setattr__(self, 'minimum', float(-MAX_EXACT_INT))
            if self.maximum is None:
                object.__setattr__(self, 'maximum', float(MAX_EXACT_INT))

    def constraint(self) -> str:
        """Human-readable allowed values (``'integer in {0, 1}'``, ``'>= 0'``, ``'finite'``)."""
        if self.enum is not None:
            return 'one of ' + ', '.join(f'{int(m)} {m.name}' for m in self.enum)
        if self.allowed is not None:
            return 'one of ' + ', '.join(str(a) for a in self.allowed)
        lo = self.minimum
        hi = self.maximum
        if self.integer:
            lo = None if lo == -MAX_EXACT_INT else lo
            hi = None if hi == MAX_EXACT_INT else hi
        parts = ['integer'] if self.integer else []
        if self.exclusive_minimum is not None:
            parts.append(f'> {_fmt(self.exclusive_minimum)}')
        if lo is not None and hi is not None:
            parts.append(f'in [{_fmt(lo)}, {_fmt(hi)}]')
        elif lo is not None:
            parts.append(f'>= {_fmt(lo)}')
        elif hi is not None:
            parts.append(f'<= {_fmt(hi)}')
        return ' '.join(parts) if parts else 'finite'


def _fmt(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else repr(float(x))


@dataclass(frozen=True)
class RowCheck:
    """A constraint on several fields together (the clutch pair), checked after each field.

    Attributes:
        fields: names of the fields, in the order ``ok`` takes them.
        ok: vectorised predicate: takes one 1-D column per field, returns a bool array.
        reason: message text when it fails (what is wrong and what to do).
    """

    fields: tuple[str, ...]
    ok: Callable[..., npt.NDArray[np.bool_]]
    reason: str


@dataclass(frozen=True, eq=False)
class Schema(Generic[R]):
    """A message schema: name, version and ordered fields, and the record type it decodes to.

    Attributes:
        name: ``'<package>/<Name>'``.
        version: positive integer; bumped on any change of fields, order, units or meaning.
        fields: the fields in wire order (for a 2-D schema: the header fields).
        record_type: the frozen record class.
        description: one line on what the message is.
        checks: constraints across fields.
        row_schema: for a 2-D schema, the schema of each row (the columns), else ``None``.
    """

    name: str
    version: int
    fields: tuple[Field, ...]
    record_type: type[R]
    description: str = ''
    checks: tuple[RowCheck, ...] = ()
    row_schema: Schema[Any] | None = None

    @property
    def label(self) -> str:
        """``'<name>@<version>'``, the text of ``layout.dim[0].label``."""
        return f'{self.name}@{self.version}'

    @property
    def field_names(self) -> tuple[str, ...]:
        """Field names in wire order."""
        names = self.__dict__.get('_field_names')
        if names is None:
            names = tuple(f.name for f in self.fields)
            object.__setattr__(self, '_field_names', names)
        return names

    @property
    def n_fields(self) -> int:
        """Number of fields (header fields for a 2-D schema)."""
        return len(self.fields)

    def index(self, name: str) -> int:
        """Wire position of field ``name`` (KeyError naming the fields when unknown)."""
        try:
            return self.field_names.index(name)
        except ValueError:
            raise KeyError(
                f'{self.label} has no field {name!r}; fields: {self.field_names}'
            ) from None

    def field(self, name: str) -> Field:
        """The :class:`Field` called ``name``."""
        return self.fields[self.index(name)]

    def markdown_table(self) -> str:
        """The fields as a Markdown table: index, field, unit, allowed values, description."""
        lines = [
            f'**`{self.label}`**: {self.description}',
            '',
            '| # | field | unit | allowed | description |',
            '|---|---|---|---|---|',
        ]
        for i, f in enumerate(self.fields):
            lines.append(f'| {i} | `{f.name}` | {f.unit} | {f.constraint()} | {f.description} |')
        return '\n'.join(lines) + '\n'

    def __repr__(self) -> str:
        return f'Schema({self.label}, {self.n_fields} fields)'


def _short(value: object, limit: int = 80) -> object:
    """``value`` itself when short (numbers, short strings), else a clipped repr."""
    if value is None or isinstance(value, (bool, int, float, np.number)):
        return value
    if isinstance(value, str):
        return value if len(value) <= limit else value[: limit - 3] + '...'
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + '...'
