"""Validation of field values (vectorised; one function for records, decoded data and plan rows).

:func:`_check_rows` raises the first violation of a schema in an (m, n_fields) array, naming
the field, the value and (for several rows) the row; the cross-field checks of the clutch pair
and the mode are here too.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from ..errors import BadValue, NonFinite
from .description import Field, FloatArray, RowCheck, Schema, _fmt
from .modes import _CLUTCH_FIX, Mode

__all__: list[str] = []


def _show(x: float, integer: bool) -> float | int:
    return int(x) if integer and float(x).is_integer() else float(x)


_BOUNDS_CACHE: dict[int, tuple[Any, ...]] = {}


def _bounds(schema: Schema[Any]) -> tuple[Any, ...]:
    """Per-field bound vectors of a schema, built once (for the vectorised fast check).

    ``lo`` and ``hi`` fold in every rule a comparison can check: the exclusive minimum
    (``x > ex`` is ``x >= nextafter(ex, inf)`` for doubles), finiteness (``-max <= x <= max``;
    NaN fails every comparison) and an allowed set of an integer field that is a run of
    whole numbers (``{0, 1, 2}``: integer and within its ends). The other allowed sets stay
    in ``allowed``."""
    key = id(schema)
    cached = _BOUNDS_CACHE.get(key)
    if cached is None or cached[0] is not schema:
        fs = schema.fields
        big = np.finfo(np.float64).max
        lo = np.array([-np.inf if f.minimum is None else f.minimum for f in fs], dtype=np.float64)
        hi = np.array([np.inf if f.maximum is None else f.maximum for f in fs], dtype=np.float64)
        ex = np.array([-np.inf if f.exclusive_minimum is None else f.exclusive_minimum
                       for f in fs], dtype=np.float64)
        lo = np.maximum(np.maximum(lo, np.nextafter(ex, np.inf)), -big)
        hi = np.minimum(hi, big)
        allowed = []
        for j, f in enumerate(fs):
            if f.allowed is None:
                continue
            values = np.asarray(f.allowed, dtype=np.float64)
            run = np.unique(values)
            if (f.integer and run.size and np.all(np.isfinite(run))
                    and np.array_equal(run, np.arange(run[0], run[0] + run.size))):
                lo[j], hi[j] = max(lo[j], run[0]), min(hi[j], run[-1])
            else:
                allowed.append((j, values))
        checks = [(chk, [schema.index(n) for n in chk.fields]) for chk in schema.checks]
        ints = np.flatnonzero([bool(f.integer) for f in fs])
        cached = (schema, lo, hi, ints if ints.size else None, allowed, checks)
        _BOUNDS_CACHE[key] = cached
    return cached


def _rows_ok(schema: Schema[Any], arr: FloatArray) -> bool:
    """True when ``arr`` violates nothing (a few whole-array comparisons, no messages)."""
    _, lo, hi, ints, allowed, checks = _bounds(schema)
    # the bounds, the exclusive minima, finiteness and the runs of allowed whole numbers
    if not ((arr >= lo) & (arr <= hi)).all():
        return False
    if ints is not None:
        col = arr[:, ints]
        if not (col == np.floor(col)).all():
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
