"""Property tests of the drive-cycle CSV loader.

Whatever the file holds, :func:`hev_sim_node.model.cycles.load_cycle_csv` either returns a valid
:class:`DriveCycle` or raises :class:`CycleError`; it never lets another exception (IndexError,
UnicodeDecodeError, csv.Error, a numpy warning, ...) escape.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from hev_sim_node.model.cycles import (
    MAX_DURATION_S,
    MAX_SPEED_M_S,
    SPEED_COLUMNS,
    DriveCycle,
    load_cycle_csv,
)
from hev_sim_node.errors import CycleError

SETTINGS = settings(max_examples=200, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope='module')
def csv_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp('cycle_props') / 'route.csv'


def assert_valid(cycle: DriveCycle) -> None:
    t, v = cycle.time_s, cycle.speed_m_s
    assert isinstance(cycle, DriveCycle)
    assert t.dtype == np.float64 and v.dtype == np.float64
    assert t.ndim == 1 and t.shape == v.shape and t.size >= 2
    assert t[0] == 0.0
    assert np.all(np.isfinite(t)) and np.all(np.diff(t) > 0.0)
    assert t[-1] <= MAX_DURATION_S
    assert np.all(np.isfinite(v)) and np.all(v >= 0.0) and np.all(v <= MAX_SPEED_M_S)
    assert math.isfinite(cycle.distance_m) and cycle.distance_m >= 0.0


def load_or_error(path: Path, content: str | bytes) -> DriveCycle | None:
    """Write ``content``, load it; return the cycle, or None after a CycleError."""
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding='utf-8', errors='surrogatepass', newline='')
    try:
        cycle = load_cycle_csv(path)
    except CycleError as exc:
        msg = str(exc)
        assert msg and '\n' not in msg
        assert str(path) in msg
        event('CycleError')
        return None
    event('valid cycle')
    assert_valid(cycle)
    return cycle


# -- arbitrary text and bytes ----------------------------------------------------------------

@SETTINGS
@given(text=st.text(max_size=400))
def test_arbitrary_text(csv_path: Path, text: str) -> None:
    load_or_error(csv_path, text)


@SETTINGS
@given(data=st.binary(max_size=400))
def test_arbitrary_bytes(csv_path: Path, data: bytes) -> None:
    load_or_error(csv_path, data)


# -- CSV-shaped text: plausible headers, rows of odd cells --------------------------------------

HEADER_NAMES = (['time_s', 'Time_S', 'time', 't', 'time_min', 'speed', 'speed_kph', 'v',
                 'distance_m', 'note', '', '"time_s"']
                + list(SPEED_COLUMNS) + [c.upper() for c in SPEED_COLUMNS])

CELLS = st.one_of(
    st.integers(min_value=-10, max_value=100_000).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(min_value=0.0, max_value=200.0).map(lambda x: f'{x:.3f}'),
    st.sampled_from(['', ' ', 'nan', 'NaN', '-inf', 'inf', '1e999', '-0', '1_0', 'abc',
                     '"4"', '"', '5,', '#', '\x00', '１', '0x10', ' 7 ']),
    st.text(max_size=4),
)


@st.composite
def csv_like(draw: st.DrawFn) -> str:
    header = draw(st.lists(st.sampled_from(HEADER_NAMES), min_size=0, max_size=5))
    rows = draw(st.lists(st.lists(CELLS, min_size=0, max_size=6), max_size=12))
    lines = [','.join(header)] + [','.join(r) for r in rows]
    if draw(st.booleans()):
        lines.insert(0, '# comment')
    if draw(st.booleans()) and len(lines) > 2:
        lines.insert(draw(st.integers(1, len(lines) - 1)), draw(st.sampled_from(['', '  ', '#x'])))
    newline = draw(st.sampled_from(['\n', '\r\n', '\r']))
    return newline.join(lines) + draw(st.sampled_from(['', newline]))


@SETTINGS
@given(text=csv_like())
def test_csv_like_text(csv_path: Path, text: str) -> None:
    load_or_error(csv_path, text)


# -- well-formed files, possibly corrupted: the loader must round-trip the valid ones ---------

@st.composite
def cycle_file(draw: st.DrawFn) -> tuple[str, list[float], list[float], float]:
    n = draw(st.integers(min_value=1, max_value=30))
    t0 = draw(st.floats(min_value=-1e4, max_value=1e4, allow_nan=False))
    plausible = draw(st.booleans())  # half the files are valid but for the odd sample count
    step_range = (1e-3, 100.0) if plausible else (-1.0, 5000.0)
    speed_range = (0.0, 30.0) if plausible else (-1.0, 400.0)
    steps = draw(st.lists(st.floats(*step_range, allow_nan=False),
                          min_size=n - 1, max_size=n - 1))
    times = [t0]
    for dt in steps:
        times.append(times[-1] + dt)
    column = draw(st.sampled_from(list(SPEED_COLUMNS)))
    speeds = draw(st.lists(st.floats(*speed_range, allow_nan=False), min_size=n, max_size=n))
    body = '\n'.join(f'{t!r},{v!r}' for t, v in zip(times, speeds))
    return f'time_s,{column}\n{body}\n', times, speeds, SPEED_COLUMNS[column]


@SETTINGS
@given(spec=cycle_file())
def test_generated_cycles_round_trip(csv_path: Path,
                                     spec: tuple[str, list[float], list[float], float]) -> None:
    text, times, speeds, factor = spec
    cycle = load_or_error(csv_path, text)
    if cycle is None:
        return
    np.testing.assert_allclose(cycle.time_s, np.asarray(times) - times[0], rtol=0.0,
                               atol=1e-9 * max(1.0, abs(times[0])))
    np.testing.assert_allclose(cycle.speed_m_s, np.asarray(speeds) * factor, rtol=1e-12)
