"""Records: the frozen dataclasses that carry a message, and how they are declared.

:class:`Record` is the base of the message classes; :func:`spec`, :func:`count` and
:func:`flag` declare their fields and ``_record`` builds, attaches and registers each
record's :class:`~.description.Schema`. :func:`check_rows` and :func:`records_from_rows`
validate many rows of a flat schema at once.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from dataclasses import field as _dc_field
from dataclasses import fields as _dc_fields
from enum import IntEnum
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Callable, ClassVar, Mapping, Sequence, TypeVar, cast

import numpy as np
import numpy.typing as npt

from ..errors import BadValue, NonFinite, WrongLength
from .description import PACKAGE, Field, FloatArray, R, RowCheck, Schema
from .validation import _check_rows

if TYPE_CHECKING:  # pragma: no cover
    from typing import dataclass_transform
else:
    try:
        from typing import dataclass_transform
    except ImportError:  # pragma: no cover - Python < 3.11

        def dataclass_transform(**_kwargs: Any) -> Callable[[Any], Any]:
            return lambda f: f


__all__ = ['Record', 'SCHEMAS', 'spec', 'count', 'flag', 'schema_of', 'check_rows',
           'records_from_rows']

T = TypeVar('T')

_META = 'hev_msgs_py.field'
_REGISTRY: dict[str, Schema[Any]] = {}

SCHEMAS: Mapping[str, Schema[Any]] = MappingProxyType(_REGISTRY)
"""Every schema by name (``'hev_msgs_py/PlantState'``), filled as the records register."""


def spec(
    unit: str,
    description: str,
    *,
    integer: bool = False,
    allowed: tuple[int, ...] | None = None,
    enum: type[IntEnum] | None = None,
    minimum: float | None = None,
    maximum: float | None = None,
    exclusive_minimum: float | None = None,
) -> Any:
    """Declare a record field (no default: every field is required); see :class:`Field`."""
    meta = dict(
        unit=unit,
        description=description,
        integer=integer,
        allowed=allowed,
        enum=enum,
        minimum=minimum,
        maximum=maximum,
        exclusive_minimum=exclusive_minimum,
    )
    return _dc_field(metadata={_META: meta})


def count(description: str) -> Any:
    """Declare a counter field: unit ``'count'``, integer >= 0."""
    return spec('count', description, integer=True, minimum=0.0)


def flag(description: str) -> Any:
    """Declare a 0/1 flag field (unit ``'-'``)."""
    return spec('-', description, allowed=(0, 1))


class Record:
    """Base of the generated frozen records. ``SCHEMA`` is the record's :class:`Schema`.

    Construction validates every field (raising a :class:`SchemaError` subclass) and coerces
    integer fields to ``int`` and enum fields to their IntEnum.
    """

    SCHEMA: ClassVar[Schema[Any]]

    def __post_init__(self) -> None:
        _init_fields(self)

    def values(self) -> tuple[float, ...]:
        """The fields as float64 values in wire order (for a 2-D schema: header then rows)."""
        return tuple(float(getattr(self, f.name)) for f in self.SCHEMA.fields)

    def as_dict(self) -> dict[str, Any]:
        """The schema fields by name (header fields only for a 2-D schema)."""
        return {f.name: getattr(self, f.name) for f in self.SCHEMA.fields}


def _init_fields(rec: Record) -> None:
    schema = type(rec).SCHEMA
    label = schema.label
    vals: list[float] = []
    for f in schema.fields:
        v = getattr(rec, f.name)
        if not isinstance(v, (numbers.Real, np.bool_)):
            raise BadValue(
                label, f.name, v, f'must be a real number ({f.unit}), not {type(v).__name__}'
            )
        try:
            vals.append(float(v))
        except OverflowError:
            raise NonFinite(
                label, f.name, v, 'does not fit a float64; send a finite number'
            ) from None
    _check_rows(schema, np.asarray(vals, dtype=np.float64).reshape(1, -1), label=label, rows=False)
    for f, x in zip(schema.fields, vals):
        value: Any = x
        if f.enum is not None:
            value = f.enum(int(x))
        elif f.integer:
            value = int(x)
        object.__setattr__(rec, f.name, value)


def _converters(schema: Schema[Any]) -> tuple[tuple[str, Any], ...]:
    """(field name, converter) per field: ``float``, ``int`` or the field's IntEnum (cached
    on the schema, like :attr:`Schema.field_names`)."""
    conv = schema.__dict__.get('_converters')
    if conv is None:
        conv = tuple((f.name, f.enum if f.enum is not None else int if f.integer else float)
                     for f in schema.fields)
        object.__setattr__(schema, '_converters', conv)
    return cast(tuple[tuple[str, Any], ...], conv)


def _trusted_record(schema: Schema[R], values: Sequence[float]) -> R:
    """The record of a flat schema from values that :func:`_check_rows` has just accepted.

    Skips the second validation of the constructor (same coercions: int fields to ``int``,
    enum fields to their IntEnum); only for values already checked against ``schema``.
    """
    rec = object.__new__(schema.record_type)
    for (name, conv), x in zip(_converters(schema), values):
        object.__setattr__(rec, name, conv(x))
    return rec


def check_rows(schema: Schema[Any] | type[Any], rows: npt.ArrayLike) -> FloatArray:
    """Validate rows of a flat schema at once: a (m, n_fields) float64 array, or the error.

    For publishers of many messages (the plant's sub-step states): one vectorised check
    instead of one record per row. The error names the row, the field and the value.

    Raises:
        WrongLength: rows is not (m, n_fields).
        NonFinite, BadValue: as the record constructor would for that row.
    """
    sch = schema_of(schema)
    if sch.row_schema is not None:
        raise TypeError(f'check_rows() takes a flat schema, not {sch.label}')
    arr = np.asarray(rows, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != sch.n_fields:
        raise WrongLength(sch.label, 'rows', arr.shape,
                          f'must be (m, {sch.n_fields}): one row of {sch.n_fields} fields '
                          'per message')
    _check_rows(sch, arr, label=sch.label, rows=True)
    return arr


def records_from_rows(schema: Schema[R] | type[R], rows: npt.ArrayLike) -> list[R]:
    """The records of validated rows (:func:`check_rows`), one per row."""
    sch = schema_of(schema)
    arr = check_rows(sch, rows)
    return [_trusted_record(sch, row) for row in arr.tolist()]


def schema_of(obj: Schema[R] | type[R] | R) -> Schema[R]:
    """The schema of a Schema, a record type or a record (TypeError otherwise)."""
    if isinstance(obj, Schema):
        return obj
    if isinstance(obj, type) and issubclass(obj, Record) and hasattr(obj, 'SCHEMA'):
        return obj.SCHEMA
    if isinstance(obj, Record):
        return type(obj).SCHEMA
    raise TypeError(f'expected a Schema, a record type or a record, got {type(obj).__name__}')


_ANNOTATIONS_INT = {'int'}
_ANNOTATIONS_FLOAT = {'float'}


@dataclass_transform(frozen_default=True, field_specifiers=(spec, count, flag))
def _record(
    name: str,
    version: int,
    *,
    description: str,
    checks: tuple[RowCheck, ...] = (),
    row_schema: Schema[Any] | None = None,
    eq: bool = True,
) -> Callable[[type[T]], type[T]]:
    """Make ``cls`` a frozen dataclass and build, attach and register its :class:`Schema`.

    Checks at import that each field's annotation matches its spec (``int`` or an IntEnum for
    integer fields, ``float`` otherwise), so the typed record and the schema cannot drift.
    """

    def wrap(cls: type[T]) -> type[T]:
        dc = dataclass(frozen=True, eq=eq)(cls)
        flds = []
        for f in _dc_fields(cast(Any, dc)):
            if _META not in f.metadata:
                continue
            fld = Field(name=f.name, **f.metadata[_META])
            ann = f.type if isinstance(f.type, str) else getattr(f.type, '__name__', '')
            want = (
                {fld.enum.__name__} if fld.enum is not None
                else _ANNOTATIONS_INT if fld.integer else _ANNOTATIONS_FLOAT
            )
            if ann not in want:  # pragma: no cover - a programming error caught at import
                raise TypeError(f'{cls.__name__}.{f.name}: annotation {ann!r}, spec wants {want}')
            flds.append(fld)
        schema: Schema[Any] = Schema(
            name=f'{PACKAGE}/{name}',
            version=version,
            fields=tuple(flds),
            record_type=dc,
            description=description,
            checks=checks,
            row_schema=row_schema,
        )
        for chk in checks:
            for n in chk.fields:
                schema.index(n)
        dc.SCHEMA = schema  # type: ignore[attr-defined]
        _REGISTRY[schema.name] = schema
        return dc

    return wrap
