"""Message schemas carried on ``std_msgs/Float64MultiArray`` (ROS-free; numpy only).

Every field that crosses a topic of the HEV node graph is defined here, once. A message is a
``Float64MultiArray`` whose layout names the schema and whose ``data`` holds the fields in the
documented order:

* flat schemas (PlantState, PowertrainCommand, PlanPoint)::

      layout.dim[0] = (label='hev_msgs_py/PlantState@1', size=n_fields, stride=n_fields)
      layout.data_offset = 0
      data = [field_0, field_1, ...]

* the planned trajectory, a proper 2-D array (rows = steps, columns = PlanPoint fields) with a
  header in the front padding that ``data_offset`` provides for::

      layout.dim[0] = (label='hev_msgs_py/PlannedTrajectory@1', size=n_steps, stride=n_steps*10)
      layout.dim[1] = (label='hev_msgs_py/PlanPoint@1',          size=10,      stride=10)
      layout.data_offset = 6
      data = [n_steps, dt_s, case_code, model_code, soc0, total_cost_g,  row_0..., row_1..., ...]

  so that element (k, j) is ``data[6 + 10*k + j]`` as the MultiArrayLayout convention says.

A label is ``<package>/<Name>@<version>``. A decoder accepts only its own name and version;
integers, flags and enums travel as exact float64 values (|n| <= 2**53).

:func:`encode` turns a record into ``(label, list[float])``; :func:`decode` turns a label and a
flat sequence back into a record, raising a :class:`~hev_msgs_py.errors.SchemaError` subclass
(:class:`WrongSchema`, :class:`WrongVersion`, :class:`WrongLength`, :class:`WrongLayout`,
:class:`NonFinite`, :class:`BadValue`) whose message names the schema, the field and the value.
Records validate on construction as well, so a record object is always valid.

The ROS side (std_msgs objects) is in :mod:`hev_msgs_py.convert`; :func:`from_multiarray` here
duck-types any object with ``layout.dim[i].label/size/stride``, ``layout.data_offset`` and
``data`` (a std_msgs message, or a message deserialised by ``rosbags``), so bags decode offline
without ROS installed.
"""

from __future__ import annotations

import numbers
import re
from dataclasses import dataclass
from dataclasses import field as _dc_field
from dataclasses import fields as _dc_fields
from enum import IntEnum
from types import MappingProxyType
from typing import (
    TYPE_CHECKING,
    Any,
    Callable,
    ClassVar,
    Generic,
    Mapping,
    Sequence,
    TypeVar,
    cast,
    overload,
)

import numpy as np
import numpy.typing as npt

from .errors import (
    BadValue,
    NonFinite,
    SchemaError,
    WrongLayout,
    WrongLength,
    WrongSchema,
    WrongVersion,
)

if TYPE_CHECKING:  # pragma: no cover
    from typing import dataclass_transform
else:
    try:
        from typing import dataclass_transform
    except ImportError:  # pragma: no cover - Python < 3.11

        def dataclass_transform(**_kwargs: Any) -> Callable[[Any], Any]:
            return lambda f: f


__all__ = [
    'PACKAGE',
    'MAX_EXACT_INT',
    'Mode',
    'CLUTCHES_OF_MODE',
    'mode_from_clutches',
    'clutches_of',
    'Field',
    'RowCheck',
    'Schema',
    'Record',
    'PlantState',
    'PowertrainCommand',
    'PlanPoint',
    'PlannedTrajectory',
    'PLANT_STATE',
    'POWERTRAIN_COMMAND',
    'PLAN_POINT',
    'PLANNED_TRAJECTORY',
    'PLAN_COLUMNS',
    'PLAN_MODEL_CODES',
    'PLAN_TERMINAL_HALF_WIDTH',
    'SCHEMAS',
    'REJECTION_COUNTERS',
    'rejection_counter',
    'parse_label',
    'schema_of',
    'encode',
    'decode',
    'Dim',
    'Wire',
    'to_wire',
    'from_wire',
    'from_multiarray',
    'check_rows',
    'records_from_rows',
]

PACKAGE = 'hev_msgs_py'
"""Package part of every label."""

MAX_EXACT_INT = 2**53
"""Largest magnitude an integer field may hold: float64 represents every integer up to it."""

R = TypeVar('R', bound='Record')
T = TypeVar('T')

FloatArray = npt.NDArray[np.float64]


# --------------------------------------------------------------------------------------------
# Modes and clutches


class Mode(IntEnum):
    """Operating mode of the two-PG powertrain, set by the clutch pair (u_c1, u_c2)."""

    EV = 0
    """Electric only: (u_c1, u_c2) = (0, 0)."""
    PARALLEL = 1
    """Parallel: (1, 1)."""
    SPLIT = 2
    """Power-split: (0, 1)."""


CLUTCHES_OF_MODE: Mapping[Mode, tuple[int, int]] = MappingProxyType(
    {Mode.EV: (0, 0), Mode.PARALLEL: (1, 1), Mode.SPLIT: (0, 1)}
)
"""Clutch pair (u_c1, u_c2) of each mode; (1, 0) is no mode."""

_MODE_OF_CLUTCHES: Mapping[tuple[int, int], Mode] = MappingProxyType(
    {pair: mode for mode, pair in CLUTCHES_OF_MODE.items()}
)

_CLUTCH_FIX = 'is not a mode; use (0, 0) EV, (1, 1) parallel or (0, 1) power-split'


def _flag(value: object, name: str, where: str) -> int:
    """``value`` as a clutch flag 0/1, or :class:`BadValue` naming ``name``."""
    if isinstance(value, (numbers.Real, np.bool_)):
        x = float(value)
        if x in (0.0, 1.0):
            return int(x)
    raise BadValue(where, name, value, 'must be 0 (open) or 1 (engaged)')


def mode_from_clutches(u_c1: object, u_c2: object) -> Mode:
    """Mode of the clutch pair (u_c1, u_c2) (each 0 open / 1 engaged).

    Raises:
        BadValue: a flag is not 0/1, or the pair is (1, 0), which is no mode.
    """
    c1 = _flag(u_c1, 'u_c1', 'mode_from_clutches')
    c2 = _flag(u_c2, 'u_c2', 'mode_from_clutches')
    try:
        return _MODE_OF_CLUTCHES[(c1, c2)]
    except KeyError:
        raise BadValue('mode_from_clutches', 'u_c1,u_c2', (c1, c2), _CLUTCH_FIX) from None


def clutches_of(mode: object) -> tuple[int, int]:
    """Clutch pair (u_c1, u_c2) of ``mode`` (a :class:`Mode` or its integer 0/1/2).

    Raises:
        BadValue: ``mode`` is not 0, 1 or 2.
    """
    if isinstance(mode, numbers.Real) and float(mode) in (0.0, 1.0, 2.0):
        return CLUTCHES_OF_MODE[Mode(int(float(mode)))]
    raise BadValue('clutches_of', 'mode', mode, 'must be 0 (EV), 1 (PARALLEL) or 2 (SPLIT)')


# --------------------------------------------------------------------------------------------
# Schema description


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


# --------------------------------------------------------------------------------------------
# Validation (vectorised; one function for records, decoded data and plan rows)


def _show(x: float, integer: bool) -> float | int:
    return int(x) if integer and float(x).is_integer() else float(x)


_BOUNDS_CACHE: dict[int, tuple[Any, ...]] = {}


def _bounds(schema: Schema[Any]) -> tuple[Any, ...]:
    """Per-field bound vectors of a schema, built once (for the vectorised fast check)."""
    key = id(schema)
    cached = _BOUNDS_CACHE.get(key)
    if cached is None or cached[0] is not schema:
        fs = schema.fields
        lo = np.array([-np.inf if f.minimum is None else f.minimum for f in fs])
        hi = np.array([np.inf if f.maximum is None else f.maximum for f in fs])
        ex = np.array([-np.inf if f.exclusive_minimum is None else f.exclusive_minimum
                       for f in fs])
        integer = np.array([bool(f.integer) for f in fs])
        allowed = [(j, np.asarray(f.allowed, dtype=np.float64)) for j, f in enumerate(fs)
                   if f.allowed is not None]
        checks = [(chk, [schema.index(n) for n in chk.fields]) for chk in schema.checks]
        cached = (schema, lo, hi, ex, integer, allowed, checks)
        _BOUNDS_CACHE[key] = cached
    return cached


def _rows_ok(schema: Schema[Any], arr: FloatArray) -> bool:
    """True when ``arr`` violates nothing (a few whole-array comparisons, no messages)."""
    _, lo, hi, ex, integer, allowed, checks = _bounds(schema)
    # NaN fails every comparison, so the bounds also reject non-finite values
    if not ((arr >= lo).all() and (arr <= hi).all() and (arr > ex).all()
            and np.isfinite(arr).all()):
        return False
    ints = arr[:, integer]
    if not (ints == np.floor(ints)).all():
        return False
    for j, values in allowed:
        if not (arr[:, j, None] == values).any(axis=1).all():
            return False
    for chk, idx in checks:
        if not np.asarray(chk.ok(*(arr[:, i] for i in idx)), dtype=bool).all():
            return False
    return True


def _check_rows(schema: Schema[Any], arr: FloatArray, *, label: str, rows: bool) -> None:
    """Raise the first violation of ``schema`` in ``arr`` (shape (m, n_fields)).

    Order: NaN/inf first (first row, then first field), then each field's integer-ness, set and
    bounds (in field order, first bad row), then the cross-field checks. Valid data takes a
    vectorised fast path; the detailed search below runs only to name the violation.
    """
    if _rows_ok(schema, arr):
        return
    finite = np.isfinite(arr)
    if not finite.all():
        r, c = (int(i) for i in np.argwhere(~finite)[0])
        raise NonFinite(
            label,
            schema.fields[c].name,
            float(arr[r, c]),
            'is not finite; NaN and inf never cross a topic, send a finite number',
            row=r if rows else None,
        )
    for j, f in enumerate(schema.fields):
        col = arr[:, j]
        bad: npt.NDArray[np.bool_] | None = None
        reason = ''
        if f.integer:
            bad = col != np.floor(col)
            reason = f'must be an integer ({f.constraint()})'
            if not bad.any() and f.allowed is not None:
                bad = ~np.isin(col, np.asarray(f.allowed, dtype=np.float64))
                reason = f'must be {f.constraint()}'
        if (bad is None or not bad.any()) and f.exclusive_minimum is not None:
            bad = col <= f.exclusive_minimum
            reason = f'must be > {_fmt(f.exclusive_minimum)} ({f.unit})'
        if (bad is None or not bad.any()) and f.minimum is not None:
            bad = col < f.minimum
            reason = f'must be >= {_fmt(f.minimum)}' + _bound_hint(f)
        if (bad is None or not bad.any()) and f.maximum is not None:
            bad = col > f.maximum
            reason = f'must be <= {_fmt(f.maximum)}' + _bound_hint(f)
        if bad is not None and bad.any():
            r = int(np.argmax(bad))
            raise BadValue(
                label, f.name, _show(col[r], f.integer), reason, row=r if rows else None
            )
    for chk in schema.checks:
        idx = [schema.index(n) for n in chk.fields]
        cols = [arr[:, i] for i in idx]
        ok = np.asarray(chk.ok(*cols), dtype=bool)
        if not ok.all():
            r = int(np.argmin(ok))
            value = tuple(_show(arr[r, i], schema.fields[i].integer) for i in idx)
            raise BadValue(label, ','.join(chk.fields), value, chk.reason, row=r if rows else None)


def _bound_hint(f: Field) -> str:
    if f.integer and f.allowed is None and f.unit == 'count':
        return ' (a count)'
    return f' ({f.description})'


def _clutch_pair_ok(c1: FloatArray, c2: FloatArray) -> npt.NDArray[np.bool_]:
    return np.asarray(~((c1 == 1.0) & (c2 == 0.0)), dtype=np.bool_)


def _mode_matches_clutches(
    mode: FloatArray, c1: FloatArray, c2: FloatArray
) -> npt.NDArray[np.bool_]:
    split_or_ev = np.where(c2 == 1.0, float(Mode.SPLIT), float(Mode.EV))
    expected = np.where(c1 == 1.0, float(Mode.PARALLEL), split_or_ev)
    return np.asarray(mode == expected, dtype=np.bool_)


_CLUTCH_CHECK = RowCheck(('u_c1', 'u_c2'), _clutch_pair_ok, _CLUTCH_FIX)
_MODE_CHECK = RowCheck(
    ('mode', 'u_c1', 'u_c2'),
    _mode_matches_clutches,
    'mode must equal mode_from_clutches(u_c1, u_c2): (0, 0) -> 0 EV, (1, 1) -> 1 PARALLEL, '
    '(0, 1) -> 2 SPLIT',
)


# --------------------------------------------------------------------------------------------
# Records

_META = 'hev_msgs_py.field'
_REGISTRY: dict[str, Schema[Any]] = {}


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


@_record(
    'PlantState',
    1,
    description='state of the plant after a step, published once per plant step',
    checks=(_CLUTCH_CHECK, _MODE_CHECK),
)
class PlantState(Record):
    """State of the simulated two-PG HEV after ``step_index`` steps (``hev_msgs_py/PlantState@1``).

    Speeds in rad/s, torques in N*m (motoring positive for the machines), power in W (battery
    discharging positive), fuel in g, time in s. Counters are cumulative since the plant start.
    """

    time_s: float = spec('s', 'simulation time of this state (= step_index * dt_s)', minimum=0.0)
    v_m_s: float = spec('m/s', 'vehicle speed')
    omega_e_rad_s: float = spec('rad/s', 'engine speed')
    omega_g_rad_s: float = spec('rad/s', 'generator (MG1) speed')
    omega_m_rad_s: float = spec('rad/s', 'motor (MG2) speed')
    tau_e_nm: float = spec('N*m', 'engine torque applied over the last step')
    tau_g_nm: float = spec('N*m', 'generator torque applied over the last step; > 0 motoring')
    tau_m_nm: float = spec('N*m', 'motor torque applied over the last step; > 0 motoring')
    tau_b_nm: float = spec(
        'N*m', 'friction brake torque at the wheels; a magnitude, >= 0', minimum=0.0
    )
    soc: float = spec(
        '1', 'battery state of charge; a fraction in [0, 1]', minimum=0.0, maximum=1.0
    )
    p_batt_w: float = spec('W', 'battery power over the last step; > 0 discharging')
    fuel_rate_g_s: float = spec('g/s', 'fuel mass flow over the last step', minimum=0.0)
    fuel_g: float = spec('g', 'fuel burned since the start of the route', minimum=0.0)
    mode: Mode = spec(
        '-', 'operating mode = mode_from_clutches(u_c1, u_c2): 0 EV, 1 parallel, 2 power-split',
        enum=Mode,
    )
    u_c1: int = flag('clutch 1 state: 0 open, 1 engaged')
    u_c2: int = flag('clutch 2 state: 0 open, 1 engaged')
    clutch_loss_j: float = spec(
        'J', 'energy dissipated by clutch engagements since the start', minimum=0.0
    )
    step_index: int = count(
        'steps completed; the command for the next step carries this step_index'
    )
    rejected_commands: int = count('commands rejected, all reasons')
    missed_commands: int = count(
        'steps run without a valid command for that step (last one held)'
    )
    rejected_bad_schema: int = count(
        'rejected: wrong label/version/length/layout or a BadValue other than the clutches'
    )
    rejected_nonfinite: int = count('rejected: NaN or inf in a field')
    rejected_bad_clutch: int = count('rejected: clutch flag not 0/1 or the pair (1, 0)')
    rejected_torque_limit: int = count(
        'rejected by the plant: torque or speed outside the component limits'
    )
    rejected_stale_step: int = count(
        'rejected by the plant: step_index below the plant step_index (stale) or '
        'max_lookahead_steps or more ahead of it'
    )


@_record(
    'PowertrainCommand',
    1,
    description='control for one plant step, published by the planner',
    checks=(_CLUTCH_CHECK,),
)
class PowertrainCommand(Record):
    """Control of one plant step (``hev_msgs_py/PowertrainCommand@1``); torques in N*m.

    ``step_index`` k: the command applies over [k*dt_s, (k+1)*dt_s], taking the plant from
    the PlantState with step_index k to k+1.
    """

    step_index: int = count(
        'plant step this command is for (stale if below the plant step_index)'
    )
    u_c1: int = flag('clutch 1: 0 open, 1 engaged')
    u_c2: int = flag('clutch 2: 0 open, 1 engaged; (u_c1, u_c2) in (0,0) (1,1) (0,1)')
    tau_e_nm: float = spec('N*m', 'engine torque request; < 0 asks a fuel cut (the engine is '
                           'then dragged)')
    omega_e_ref_rad_s: float = spec(
        'rad/s', 'engine speed reference (power-split, where engine speed is a free state)'
    )
    tau_g_nm: float = spec('N*m', 'generator (MG1) torque request; > 0 motoring')
    tau_m_nm: float = spec('N*m', 'motor (MG2) torque request; > 0 motoring')
    tau_b_nm: float = spec(
        'N*m', 'friction brake torque at the wheels; a magnitude, >= 0', minimum=0.0
    )

    @property
    def mode(self) -> Mode:
        """Mode of the clutch pair."""
        return mode_from_clutches(self.u_c1, self.u_c2)

    @classmethod
    def for_mode(
        cls,
        mode: Mode | int,
        *,
        step_index: int,
        tau_e_nm: float = 0.0,
        omega_e_ref_rad_s: float = 0.0,
        tau_g_nm: float = 0.0,
        tau_m_nm: float = 0.0,
        tau_b_nm: float = 0.0,
    ) -> PowertrainCommand:
        """Command with the clutch pair of ``mode`` (:func:`clutches_of`)."""
        c1, c2 = clutches_of(mode)
        return cls(
            step_index=step_index,
            u_c1=c1,
            u_c2=c2,
            tau_e_nm=tau_e_nm,
            omega_e_ref_rad_s=omega_e_ref_rad_s,
            tau_g_nm=tau_g_nm,
            tau_m_nm=tau_m_nm,
            tau_b_nm=tau_b_nm,
        )


@_record('PlanPoint', 1, description='one step (row) of the planned trajectory')
class PlanPoint(Record):
    """Step k of the planned trajectory (``hev_msgs_py/PlanPoint@1``, a row of the plan)."""

    time_s: float = spec('s', 'start of step k (= k * dt_s)', minimum=0.0)
    mode: Mode = spec('-', 'planned mode over step k: 0 EV, 1 parallel, 2 power-split', enum=Mode)
    tau_e_nm: float = spec('N*m', 'engine torque over step k')
    omega_e_rad_s: float = spec('rad/s', 'engine speed over step k')
    tau_m_nm: float = spec('N*m', 'motor (MG2) torque over step k; > 0 motoring')
    tau_g_nm: float = spec('N*m', 'generator (MG1) torque over step k; > 0 motoring')
    tau_b_nm: float = spec(
        'N*m', 'friction brake torque at the wheels; a magnitude, >= 0', minimum=0.0
    )
    soc: float = spec(
        '1', 'state of charge at the end of step k; a fraction in [0, 1]', minimum=0.0, maximum=1.0
    )
    cost_g: float = spec('g', 'stage cost of step k, fuel-equivalent grams')
    v_m_s: float = spec('m/s', 'vehicle speed at the start of step k (from the route)')


PLAN_POINT: Schema[PlanPoint] = PlanPoint.SCHEMA
PLAN_COLUMNS: tuple[str, ...] = PLAN_POINT.field_names
"""Column names of :attr:`PlannedTrajectory.points`, in order."""

PLAN_MODEL_CODES: dict[str, int] = {'exact': 0, 'baseline': 1, 'ecms': 2}
"""``PlannedTrajectory.model_code``: the powertrain model the planner used, by name
('ecms': the ECMS node's open-loop forecast, not a DP plan)."""

PLAN_TERMINAL_HALF_WIDTH = 0.005
"""The terminal window of every plan, |SoC(N) - SoC(0)| <= this (problem (38)); a report
measures how far a run ends outside it."""


@_record(
    'PlannedTrajectory',
    1,
    description='the planned trajectory, published once (transient-local); rows are PlanPoint',
    row_schema=PLAN_POINT,
    eq=False,
)
class PlannedTrajectory(Record):
    """The DP plan (``hev_msgs_py/PlannedTrajectory@1``): a header and ``n_steps`` rows.

    ``points`` is a read-only float64 array of shape (n_steps, 10) whose columns are
    :data:`PLAN_COLUMNS` (the :class:`PlanPoint` fields; ``mode`` as 0./1./2.).
    """

    n_steps: int = spec('count', 'number of steps (rows)', integer=True, minimum=1.0)
    dt_s: float = spec('s', 'step length', exclusive_minimum=0.0)
    case_code: int = spec(
        '-', 'route (drive-cycle) case code, as defined by the planner', integer=True, minimum=0.0
    )
    model_code: int = spec(
        '-', 'code of the powertrain model the plan was computed with', integer=True, minimum=0.0
    )
    soc0: float = spec(
        '1', 'state of charge at the start of step 0; a fraction in [0, 1]',
        minimum=0.0, maximum=1.0,
    )
    total_cost_g: float = spec('g', 'total cost of the plan, fuel-equivalent grams')
    points: FloatArray = _dc_field(repr=False)

    def __post_init__(self) -> None:
        _init_fields(self)
        label = self.SCHEMA.label
        raw = self.points
        try:
            arr = np.array(raw, copy=True)
        except (ValueError, TypeError, OverflowError) as exc:
            raise WrongLayout(
                label, 'points', _short(raw), f'must be a numeric array (n_steps, 10) ({exc})'
            ) from None
        if arr.dtype.kind not in 'fiub':
            raise WrongLayout(
                label, 'points', _short(raw), 'must be a numeric array (n_steps, 10)'
            )
        arr = arr.astype(np.float64)
        ncol = PLAN_POINT.n_fields
        if arr.shape != (self.n_steps, ncol):
            raise WrongLength(
                label,
                'points',
                f'shape {arr.shape}',
                f'must have shape (n_steps, {ncol}) = ({self.n_steps}, {ncol}); columns '
                f'{", ".join(PLAN_COLUMNS)}',
            )
        _check_rows(PLAN_POINT, arr, label=label, rows=True)
        arr.setflags(write=False)
        object.__setattr__(self, 'points', arr)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PlannedTrajectory):
            return NotImplemented
        same_points = bool(np.array_equal(self.points, other.points))
        return self.as_dict() == other.as_dict() and same_points

    __hash__ = None  # type: ignore[assignment]

    def __len__(self) -> int:
        return self.n_steps

    def values(self) -> tuple[float, ...]:
        """Header then rows, row-major: the ``data`` of the message."""
        return tuple(self.flat().tolist())

    def flat(self) -> FloatArray:
        """Header then rows, row-major, as one float64 array (length 6 + 10 * n_steps)."""
        head = np.asarray(Record.values(self), dtype=np.float64)
        return np.concatenate([head, self.points.ravel()])

    def column(self, name: str) -> FloatArray:
        """Column ``name`` (a :data:`PLAN_COLUMNS` entry) as a read-only view, length n_steps."""
        return self.points[:, PLAN_POINT.index(name)]

    @property
    def modes(self) -> npt.NDArray[np.int64]:
        """Planned mode of each step as integers (compare with :class:`Mode`)."""
        return self.column('mode').astype(np.int64)

    def point(self, k: int) -> PlanPoint:
        """Row ``k`` as a :class:`PlanPoint` record."""
        return PlanPoint(**dict(zip(PLAN_COLUMNS, self.points[k].tolist())))

    @classmethod
    def from_points(
        cls,
        points: npt.ArrayLike | Sequence[PlanPoint],
        *,
        dt_s: float,
        case_code: int,
        model_code: int,
        soc0: float,
        total_cost_g: float,
    ) -> PlannedTrajectory:
        """Plan from rows (an (n, 10) array in :data:`PLAN_COLUMNS` order, or PlanPoints)."""
        if isinstance(points, Sequence) and points and isinstance(points[0], PlanPoint):
            rows = [p.values() for p in cast(Sequence[PlanPoint], points)]
            arr = np.asarray(rows, dtype=np.float64)
        else:
            arr = np.asarray(points)
        n = int(arr.shape[0]) if arr.ndim >= 1 else 0
        return cls(
            n_steps=n,
            dt_s=dt_s,
            case_code=case_code,
            model_code=model_code,
            soc0=soc0,
            total_cost_g=total_cost_g,
            points=arr,
        )

    @classmethod
    def from_columns(
        cls,
        *,
        dt_s: float,
        case_code: int,
        model_code: int,
        soc0: float,
        total_cost_g: float,
        **columns: npt.ArrayLike,
    ) -> PlannedTrajectory:
        """Plan from one 1-D array per :data:`PLAN_COLUMNS` entry (all of them, same length)."""
        label = cls.SCHEMA.label
        missing = [c for c in PLAN_COLUMNS if c not in columns]
        extra = [c for c in columns if c not in PLAN_COLUMNS]
        if missing or extra:
            raise WrongLayout(
                label, 'columns', sorted(columns), f'missing {missing}, unknown {extra}; '
                f'give exactly {", ".join(PLAN_COLUMNS)}'
            )
        try:
            arr = np.column_stack([np.asarray(columns[c], dtype=np.float64) for c in PLAN_COLUMNS])
        except (ValueError, TypeError) as exc:
            raise WrongLayout(
                label, 'columns', sorted(columns),
                f'need 1-D numeric arrays of one length ({exc})',
            ) from None
        return cls.from_points(
            arr, dt_s=dt_s, case_code=case_code, model_code=model_code, soc0=soc0,
            total_cost_g=total_cost_g,
        )


PLANT_STATE: Schema[PlantState] = PlantState.SCHEMA
POWERTRAIN_COMMAND: Schema[PowertrainCommand] = PowertrainCommand.SCHEMA
PLANNED_TRAJECTORY: Schema[PlannedTrajectory] = PlannedTrajectory.SCHEMA

SCHEMAS: Mapping[str, Schema[Any]] = MappingProxyType(_REGISTRY)
"""Every schema by name (``'hev_msgs_py/PlantState'``)."""


# --------------------------------------------------------------------------------------------
# Rejection reasons (keyed to the PlantState counters)

REJECTION_COUNTERS: tuple[str, ...] = tuple(
    n for n in PLANT_STATE.field_names if n.startswith('rejected_') and n != 'rejected_commands'
)
"""PlantState per-reason rejection counters; they add up to ``rejected_commands``."""


def rejection_counter(error: SchemaError) -> str:
    """The PlantState counter a command that failed to decode with ``error`` counts in.

    ``rejected_nonfinite`` for :class:`NonFinite`; ``rejected_bad_clutch`` for a BadValue on
    ``u_c1``/``u_c2``; ``rejected_bad_schema`` for every other SchemaError. The plant's own
    checks count in ``rejected_torque_limit`` and ``rejected_stale_step``.
    """
    if isinstance(error, NonFinite):
        return 'rejected_nonfinite'
    if isinstance(error, BadValue) and set(error.field.split(',')) & {'u_c1', 'u_c2'}:
        return 'rejected_bad_clutch'
    return 'rejected_bad_schema'


# --------------------------------------------------------------------------------------------
# Labels, encode, decode

_LABEL_RE = re.compile(r'([A-Za-z][A-Za-z0-9_]*/[A-Za-z][A-Za-z0-9_]*)@([1-9][0-9]{0,8})')
_LABEL_FIELD = 'layout.dim[0].label'


def _short(value: object, limit: int = 80) -> object:
    """``value`` itself when short (numbers, short strings), else a clipped repr."""
    if value is None or isinstance(value, (bool, int, float, np.number)):
        return value
    if isinstance(value, str):
        return value if len(value) <= limit else value[: limit - 3] + '...'
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + '...'


def parse_label(label: object, *, expected: str = PACKAGE) -> tuple[str, int]:
    """``'hev_msgs_py/PlantState@1'`` -> ``('hev_msgs_py/PlantState', 1)``.

    Raises:
        WrongSchema: ``label`` is not a string of the form ``<package>/<Name>@<version>``.
            ``expected`` only names the schema in the error message.
    """
    if not isinstance(label, str):
        raise WrongSchema(
            expected, _LABEL_FIELD, _short(label),
            f'must be a string label like {PLANT_STATE.label!r}, not {type(label).__name__}',
        )
    m = _LABEL_RE.fullmatch(label)
    if m is None:
        raise WrongSchema(
            expected, _LABEL_FIELD, _short(label),
            f"is not a schema label '<package>/<Name>@<version>' (e.g. {PLANT_STATE.label!r})",
        )
    return m.group(1), int(m.group(2))


def schema_of(obj: Schema[R] | type[R] | R) -> Schema[R]:
    """The schema of a Schema, a record type or a record (TypeError otherwise)."""
    if isinstance(obj, Schema):
        return obj
    if isinstance(obj, type) and issubclass(obj, Record) and hasattr(obj, 'SCHEMA'):
        return obj.SCHEMA
    if isinstance(obj, Record):
        return type(obj).SCHEMA
    raise TypeError(f'expected a Schema, a record type or a record, got {type(obj).__name__}')


def _resolve(label: object, schema: Schema[Any] | None) -> Schema[Any]:
    expected = schema.label if schema is not None else PACKAGE
    name, version = parse_label(label, expected=expected)
    if schema is None:
        found = _REGISTRY.get(name)
        if found is None:
            raise WrongSchema(
                PACKAGE, _LABEL_FIELD, _short(label),
                f'names no known schema; known: {", ".join(s.label for s in _REGISTRY.values())}',
            )
        schema = found
    elif name != schema.name:
        raise WrongSchema(
            schema.label, _LABEL_FIELD, _short(label),
            f'names another schema; this topic carries {schema.label!r}',
        )
    if version != schema.version:
        raise WrongVersion(
            schema.label, _LABEL_FIELD, _short(label),
            f'is version {version}, this decoder reads version {schema.version} only; '
            'rebuild the sender and the receiver from the same hev_msgs_py',
        )
    return schema


def _as_array(data: object, label: str) -> FloatArray:
    """``data`` as a 1-D float64 array (no copy when already one), or WrongLayout/NonFinite."""
    if isinstance(data, np.ndarray):
        arr = data
    elif isinstance(data, (str, bytes, bytearray, Mapping)):
        raise WrongLayout(label, 'data', _short(data), 'must be a flat sequence of float64 values')
    else:
        try:
            arr = np.asarray(data)
        except (ValueError, TypeError, OverflowError) as exc:
            raise WrongLayout(
                label, 'data', _short(data), f'is not a flat sequence of numbers ({exc})'
            ) from None
    if arr.ndim != 1:
        raise WrongLayout(
            label, 'data', _short(data), f'must be 1-D (flat), got {arr.ndim} dimension(s)'
        )
    if arr.dtype.kind == 'O':
        if not all(isinstance(x, numbers.Real) for x in arr):
            raise WrongLayout(label, 'data', _short(data), 'must hold only real numbers')
        try:
            arr = arr.astype(np.float64)
        except OverflowError:
            raise NonFinite(label, 'data', _short(data), 'holds a number beyond float64') from None
    if arr.dtype.kind not in 'fiub':
        raise WrongLayout(
            label, 'data', _short(data), f'must hold real numbers, got dtype {arr.dtype}'
        )
    return arr.astype(np.float64, copy=False)


def _length_reason(schema: Schema[Any], n: int) -> str:
    names = schema.field_names
    want = len(names)
    if n < want:
        tail = f'missing {", ".join(names[n:])}'
    else:
        tail = f'{n - want} extra value(s) after {names[-1]}'
    return f'has {n} values, {schema.label} has {want} fields ({names[0]} .. {names[-1]}); {tail}'


def _decode_array(schema: Schema[R], arr: FloatArray) -> R:
    label = schema.label
    n = schema.n_fields
    rows = schema.row_schema
    if rows is None:
        if arr.size != n:
            raise WrongLength(label, 'data', arr.size, _length_reason(schema, arr.size))
        _check_rows(schema, arr.reshape(1, n), label=label, rows=False)
        return _trusted_record(schema, arr.tolist())
    if arr.size < n:
        raise WrongLength(label, 'data', arr.size, _length_reason(schema, arr.size))
    head = arr[:n]
    _check_rows(schema, head.reshape(1, n), label=label, rows=False)
    n_steps = int(head[0])
    m = rows.n_fields
    want = n + n_steps * m
    if arr.size != want:
        raise WrongLength(
            label, 'data', arr.size,
            f'has {arr.size} values; header n_steps = {n_steps} needs {want} values '
            f'({n} header + {n_steps} rows x {m} columns)',
        )
    kwargs: dict[str, Any] = dict(zip(schema.field_names, head.tolist()))
    kwargs['points'] = arr[n:].reshape(n_steps, m)
    return schema.record_type(**kwargs)


def encode(record: Record) -> tuple[str, list[float]]:
    """``(label, data)`` of ``record``: the text of ``layout.dim[0].label`` and the values.

    The record validated itself when it was built, so this cannot fail for a record.
    """
    if not isinstance(record, Record):
        raise TypeError(f'encode() takes a hev_msgs_py record, got {type(record).__name__}')
    return record.SCHEMA.label, list(record.values())


@overload
def decode(label: object, data: object, schema: Schema[R] | type[R]) -> R: ...
@overload
def decode(label: object, data: object, schema: None = None) -> Record: ...


def decode(label: object, data: object, schema: Schema[Any] | type[Any] | None = None) -> Any:
    """Record from ``label`` and the flat ``data`` (list, tuple, array.array, numpy array).

    With ``schema`` (a Schema or record type) only that schema is accepted; without it the
    label picks one from :data:`SCHEMAS`.

    Raises:
        WrongSchema: label malformed, unknown, or another schema than ``schema``.
        WrongVersion: the right schema, another version.
        WrongLength: too few or too many values (for the plan: not 6 + 10 * n_steps).
        WrongLayout: ``data`` is not a flat sequence of real numbers.
        NonFinite: NaN or inf in a field.
        BadValue: a non-integer or out-of-set value of an integer/flag/enum field, a value out
            of its range (negative brake torque, SOC outside [0, 1]), or a bad clutch pair.
    """
    sch = _resolve(label, schema_of(schema) if schema is not None else None)
    return _decode_array(sch, _as_array(data, sch.label))


# --------------------------------------------------------------------------------------------
# Layout (Float64MultiArray without std_msgs)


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
    """Layout and data of ``record`` as the module docstring describes."""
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
