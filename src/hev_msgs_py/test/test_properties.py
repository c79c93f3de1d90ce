"""Property tests: decoding arbitrary input yields a valid record or a SchemaError, never else."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hev_msgs_py.convert import from_msg, to_msg
from hev_msgs_py.errors import SchemaError
from hev_msgs_py.schemas import (
    CLUTCHES_OF_MODE,
    PLAN_POINT,
    SCHEMAS,
    Field,
    Mode,
    PlannedTrajectory,
    PlantState,
    PowertrainCommand,
    Record,
    Schema,
    decode,
    encode,
    from_multiarray,
)

SETTINGS = settings(
    max_examples=150, deadline=None, database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
LABELS = [s.label for s in SCHEMAS.values()]
SPECIAL = [0.0, 1.0, 2.0, 3.0, -1.0, 0.5, -0.0, 1.0 - 1e-16, 2.0**53, 2.0**54, math.nan,
           math.inf, -math.inf, 1e308]


# ---------------------------------------------------------------- valid records


def _value(f: Field) -> st.SearchStrategy[float]:
    if f.allowed is not None:
        return st.sampled_from([float(a) for a in f.allowed])
    if f.integer:
        return st.integers(int(max(f.minimum or 0, 0)), 10**9).map(float)
    lo = f.minimum if f.minimum is not None else -1e9
    hi = f.maximum if f.maximum is not None else 1e9
    if f.exclusive_minimum is not None:
        return st.floats(f.exclusive_minimum, 1e6, exclude_min=True)
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def flat_values(draw: st.DrawFn, schema: Schema[Any]) -> dict[str, Any]:
    values: dict[str, Any] = {f.name: draw(_value(f)) for f in schema.fields}
    if 'u_c1' in values:
        mode = draw(st.sampled_from(list(Mode)))
        values['u_c1'], values['u_c2'] = map(float, CLUTCHES_OF_MODE[mode])
        if 'mode' in values:
            values['mode'] = float(mode)
    return values


@st.composite
def records(draw: st.DrawFn) -> Record:
    kind = draw(st.sampled_from(['state', 'command', 'point', 'plan']))
    if kind == 'state':
        return PlantState(**draw(flat_values(PlantState.SCHEMA)))
    if kind == 'command':
        return PowertrainCommand(**draw(flat_values(PowertrainCommand.SCHEMA)))
    if kind == 'point':
        return PLAN_POINT.record_type(**draw(flat_values(PLAN_POINT)))
    n = draw(st.integers(1, 8))
    rows = [draw(flat_values(PLAN_POINT)) for _ in range(n)]
    head = draw(flat_values(PlannedTrajectory.SCHEMA))
    head['n_steps'] = float(n)
    points = np.asarray([[r[c] for c in PLAN_POINT.field_names] for r in rows])
    return PlannedTrajectory(**head, points=points)


@SETTINGS
@given(records())
def test_valid_records_round_trip(record: Record) -> None:
    label, data = encode(record)
    assert decode(label, data) == record
    assert from_msg(to_msg(record), type(record)) == record


# ---------------------------------------------------------------- arbitrary input

def _mutate_label(label: str) -> st.SearchStrategy[str]:
    name, version = label.split('@')
    return st.sampled_from([
        label, name, f'{name}@{int(version) + 1}', f'{name}@0', label + ' ', label.lower(),
        label.replace('hev_msgs_py', 'other'), f'{name}@{version}@{version}',
    ])


labels = st.one_of(
    st.sampled_from(LABELS),
    st.sampled_from(LABELS).flatmap(_mutate_label),
    st.text(max_size=40),
    st.none(), st.integers(), st.floats(),
)
floats = st.one_of(st.sampled_from(SPECIAL), st.floats(), st.integers(-5, 5).map(float))


@st.composite
def data_lists(draw: st.DrawFn) -> list[float]:
    n = draw(st.sampled_from([0, 1, 6, 7, 8, 9, 10, 16, 24, 25, 26, 36])
             | st.integers(0, 60))
    data = draw(st.lists(floats, min_size=n, max_size=n))
    if len(data) >= 6 and draw(st.booleans()):  # a plausible plan header
        data[0] = float(max(1, (len(data) - 6) // 10))
    return data


def _check(label: object, data: Any, schema: Any) -> None:
    try:
        rec = decode(label, data, schema) if schema is not None else decode(label, data)
    except SchemaError as exc:
        assert str(exc)
        return
    assert isinstance(rec, Record)
    l2, d2 = encode(rec)
    assert l2 == label
    np.testing.assert_array_equal(np.asarray(d2), np.asarray(data, dtype=float))


@SETTINGS
@given(labels, data_lists(), st.sampled_from([None, PlantState, PowertrainCommand,
                                               PlannedTrajectory, PLAN_POINT]))
def test_arbitrary_label_and_data(label: object, data: list[float], schema: Any) -> None:
    _check(label, data, schema)


@SETTINGS
@given(st.sampled_from(list(SCHEMAS.values())), st.data())
def test_right_label_arbitrary_values(schema: Schema[Any], data: st.DataObject) -> None:
    """Right label and length, values drawn from the tricky set: decode or SchemaError."""
    n = schema.n_fields
    if schema.row_schema is not None:
        rows = data.draw(st.integers(1, 4))
        values = data.draw(st.lists(floats, min_size=n + 10 * rows, max_size=n + 10 * rows))
        values[0] = float(rows) if data.draw(st.booleans()) else values[0]
    else:
        values = data.draw(st.lists(floats, min_size=n, max_size=n))
    _check(schema.label, values, schema)


dims = st.builds(
    SimpleNamespace,
    label=labels,
    size=st.one_of(st.integers(-2, 40), st.floats(0, 40), st.none()),
    stride=st.one_of(st.integers(-2, 400), st.none()),
)


@SETTINGS
@given(
    st.lists(dims, max_size=3),
    st.one_of(st.integers(-1, 8), st.none(), st.floats()),
    data_lists(),
    st.sampled_from([PlantState, PowertrainCommand, PlannedTrajectory]),
)
def test_arbitrary_multiarray_layouts(dim_list: list[Any], offset: Any, data: list[float],
                                      schema: Any) -> None:
    msg = SimpleNamespace(layout=SimpleNamespace(dim=dim_list, data_offset=offset), data=data)
    try:
        rec = from_multiarray(msg, schema)
    except SchemaError:
        return
    assert isinstance(rec, schema)


@SETTINGS
@given(records(), st.data())
def test_one_corrupted_value_is_named(record: Record, data: st.DataObject) -> None:
    """A valid message with one value replaced decodes, or the error names that field."""
    label, values = encode(record)
    i = data.draw(st.integers(0, len(values) - 1))
    values[i] = data.draw(floats)
    schema = record.SCHEMA
    try:
        rec = decode(label, values, type(record))
    except SchemaError as exc:
        n = schema.n_fields
        if i < n:
            name = schema.fields[i].name
        else:
            name = PLAN_POINT.fields[(i - n) % PLAN_POINT.n_fields].name
            if exc.row is not None:
                assert exc.row == (i - n) // PLAN_POINT.n_fields
        if i == 0 and schema.row_schema is not None and exc.field == 'data':
            return  # n_steps changed: WrongLength naming the header's n_steps
        assert name in exc.field.split(','), (name, str(exc))
        assert name in str(exc)
        return
    np.testing.assert_array_equal(np.asarray(encode(rec)[1]), np.asarray(values))


# ---------------------------------------------------------------- the vectorised fast check
def _field_ok(f: Field, x: float) -> bool:
    """One field's rules written out, value by value (the reference of _rows_ok)."""
    if not math.isfinite(x):
        return False
    if f.integer and x != math.floor(x):
        return False
    if f.allowed is not None and x not in [float(a) for a in f.allowed]:
        return False
    if f.exclusive_minimum is not None and not x > f.exclusive_minimum:
        return False
    if f.minimum is not None and x < f.minimum:
        return False
    return f.maximum is None or x <= f.maximum


def test_fast_row_check_is_every_rule_written_out():
    """_rows_ok folds the exclusive minima, finiteness and runs of allowed whole numbers into
    two bound vectors (issue 12): on rows of boundary values (each bound, the next double
    on either side of it, the special values) it says what the rules say one by one."""
    from hev_msgs_py.schemas.validation import _rows_ok

    rng = np.random.default_rng(12)
    for sch in (PlantState.SCHEMA, PowertrainCommand.SCHEMA, PLAN_POINT):
        fs = sch.fields
        valid = 0
        for _ in range(3000):
            row = np.zeros(len(fs))
            for _ in range(int(rng.integers(1, 4))):
                j = int(rng.integers(len(fs)))
                f = fs[j]
                cands = SPECIAL + [v for v in (f.minimum, f.maximum, f.exclusive_minimum)
                                   if v is not None]
                v = float(cands[int(rng.integers(len(cands)))])
                if rng.random() < 0.4 and math.isfinite(v):
                    v = float(np.nextafter(v, math.inf if rng.random() < 0.5 else -math.inf))
                row[j] = v
            want = all(_field_ok(f, float(x)) for f, x in zip(fs, row))
            if want:
                cols = {f.name: np.array([row[i]]) for i, f in enumerate(fs)}
                want = all(bool(np.all(chk.ok(*(cols[n] for n in chk.fields))))
                           for chk in sch.checks)
            assert _rows_ok(sch, row.reshape(1, -1)) == want, (sch.label, row)
            valid += want
        assert valid > 100, sch.label
