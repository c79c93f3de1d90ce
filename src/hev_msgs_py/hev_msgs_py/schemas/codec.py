"""Labels, :func:`encode` and :func:`decode`: a record to ``(label, values)`` and back."""

from __future__ import annotations

import numbers
import re
from typing import Any, Mapping, overload

import numpy as np

from ..errors import NonFinite, WrongLayout, WrongLength, WrongSchema, WrongVersion
from .description import PACKAGE, FloatArray, R, Schema, _short
from .messages import PLANT_STATE
from .records import _REGISTRY, Record, _trusted_record, schema_of
from .validation import _check_rows

__all__ = ['parse_label', 'encode', 'decode']

_LABEL_RE = re.compile(r'([A-Za-z][A-Za-z0-9_]*/[A-Za-z][A-Za-z0-9_]*)@([1-9][0-9]{0,8})')
_LABEL_FIELD = 'layout.dim[0].label'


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
