"""Tests of hev_sim_node.model.cycles: DriveCycle, the CSV loader, the built-in modal cycles.

The 1 Hz reference traces in shared/data/cycles (third-party: ADVISOR, FASTSim) are read
here for comparison only; nothing of them is copied into the package.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hev_sim_node.model import cycles
from hev_sim_node.model.cycles import (
    BUILTIN_CYCLES,
    ECE15_OPERATIONS,
    EUDC_OPERATIONS,
    JAPAN_10_MODE_OPERATIONS,
    JAPAN_15_MODE_OPERATIONS,
    MAX_SPEED_M_S,
    DriveCycle,
    ModalOperation,
    builtin_cycle,
    ece15_urban,
    eudc,
    get_cycle,
    japan_10_15,
    japan_10_mode,
    japan_15_mode,
    load_cycle_csv,
    modal_cycle,
    nedc,
    parse_cycle_csv,
)
from hev_sim_node.errors import CycleError, CycleFileError
from hev_sim_node.model.reference_data import find_shared_data

KMH = 1.0 / 3.6


@pytest.fixture(scope='module')
def shared_cycles() -> Path:
    data = find_shared_data(required=False)
    if data is None:
        pytest.skip('shared/data not found (set HEV_SHARED_DATA)')
    return data / 'cycles'


def write(tmp_path: Path, text: str | bytes, name: str = 'route.csv') -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding='utf-8', newline='')
    return path


# --------------------------------------------------------------------------------------------
# built-in cycles against the reference traces
# --------------------------------------------------------------------------------------------

# distance tolerance of a built-in against the reference file. The 10-15 mode matches to
# < 0.01 %. The NEDC reference (ADVISOR's CYC_ECE) drops the urban cycle's gear-change
# plateaus and the 10 km/h clutch-disengaged breakpoints, so its urban part is 2 % (82 m
# over 4 cycles, 0.75 % of the route) shorter than the regulation's operation table; the
# EUDC parts agree (checked separately below). 1 % covers that known difference.
REFERENCE_DISTANCE_TOL = {'nedc': 0.010, 'japan_10_15': 0.005}


@pytest.mark.parametrize('name', BUILTIN_CYCLES)
def test_builtin_matches_reference_csv(name: str, shared_cycles: Path) -> None:
    mine = builtin_cycle(name)
    ref = load_cycle_csv(shared_cycles / f'cycle_{name}.csv')
    rel = mine.distance_m / ref.distance_m - 1.0
    print(f'\n{name}: built-in {mine.n_samples} samples, {mine.duration_s:g} s, '
          f'{mine.distance_m:.1f} m, top {mine.max_speed_m_s * 3.6:.2f} km/h | reference '
          f'{ref.n_samples} samples, {ref.duration_s:g} s, {ref.distance_m:.1f} m, top '
          f'{ref.max_speed_m_s * 3.6:.2f} km/h | distance {100 * rel:+.3f} %')
    assert mine.n_samples == ref.n_samples
    assert mine.duration_s == ref.duration_s
    np.testing.assert_array_equal(mine.time_s, ref.time_s)
    assert abs(mine.max_speed_m_s - ref.max_speed_m_s) * 3.6 <= 0.5
    assert abs(rel) <= REFERENCE_DISTANCE_TOL[name]


def test_japan_10_15_trace_matches_reference(shared_cycles: Path) -> None:
    ref = load_cycle_csv(shared_cycles / 'cycle_japan_10_15.csv')
    diff_kmh = np.max(np.abs(japan_10_15().speed_m_s - ref.speed_m_s)) * 3.6
    print(f'\njapan_10_15: max |v - v_ref| = {diff_kmh:.4f} km/h')
    assert diff_kmh < 0.05
    assert abs(japan_10_15().distance_m / ref.distance_m - 1.0) < 1e-4


def test_nedc_difference_to_reference_is_the_urban_part(shared_cycles: Path) -> None:
    mine = nedc()
    ref = load_cycle_csv(shared_cycles / 'cycle_nedc.csv')

    def part(c: DriveCycle, lo: float, hi: float) -> DriveCycle:
        keep = (c.time_s >= lo) & (c.time_s <= hi)
        return DriveCycle('part', c.time_s[keep] - lo, c.speed_m_s[keep])

    eudc_mine, eudc_ref = part(mine, 780, 1180), part(ref, 780, 1180)
    urban_mine, urban_ref = part(mine, 0, 780), part(ref, 0, 780)
    v_diff_kmh = np.max(np.abs(eudc_mine.speed_m_s - eudc_ref.speed_m_s)) * 3.6
    print(f'\nnedc EUDC: built-in {eudc_mine.distance_m:.1f} m, reference '
          f'{eudc_ref.distance_m:.1f} m, max |dv| {v_diff_kmh:.3f} km/h; urban 4 x ECE-15: '
          f'built-in {urban_mine.distance_m:.1f} m, reference {urban_ref.distance_m:.1f} m')
    assert abs(eudc_mine.distance_m / eudc_ref.distance_m - 1.0) < 1e-3
    assert v_diff_kmh < 0.1  # the reference is rounded to 0.1 km/h after an mph round trip
    # the whole difference sits in the urban part, where the reference has no gear-change
    # plateaus: it is shorter, by about 20 m per ECE-15 cycle
    gap_m = urban_mine.distance_m - urban_ref.distance_m
    assert 4 * 15.0 < gap_m < 4 * 25.0
    assert abs(mine.distance_m - ref.distance_m - gap_m) < 2.0


# --------------------------------------------------------------------------------------------
# modal tables: self-consistency and the figures the regulations publish
# --------------------------------------------------------------------------------------------

def test_ece15_and_eudc_tables_match_the_listed_accelerations() -> None:
    for table in (ECE15_OPERATIONS, EUDC_OPERATIONS):
        for op in table:
            if op.accel_m_s2 is None:
                assert op.kind in ('idle', 'steady', 'gear_change')
                continue
            a = (op.v_to_kmh - op.v_from_kmh) * KMH / op.duration_s
            # the regulation rounds to 0.01 m/s^2; rows 11 and 23 of the urban cycle are the
            # loosest (32 -> 10 km/h: 0.764 listed 0.75, 0.873 listed 0.86)
            assert abs(a - op.accel_m_s2) < 0.015, op


@pytest.mark.parametrize(('build', 'duration_s', 'distance_m', 'rel_tol', 'top_kmh'), [
    (ece15_urban, 195, 1013.0, 2e-3, 50.0),     # R83: theoretical distance 1.013 km per cycle
    (eudc, 400, 6955.0, 1e-3, 120.0),           # R83: 6.955 km
    (nedc, 1180, 11007.0, 1e-3, 120.0),         # 4 x 1.013 + 6.955 km
    (japan_10_mode, 135, 664.0, 2e-3, 40.0),    # 0.664 km, 17.7 km/h mean
    (japan_15_mode, 231, 2170.0, 3e-3, 70.0),
    (japan_10_15, 660, 4160.0, 3e-3, 70.0),     # 4.16 km, 22.7 km/h mean
])
def test_modal_cycles_have_the_published_figures(build, duration_s: float, distance_m: float,
                                                 rel_tol: float, top_kmh: float) -> None:
    c = build()
    print(f'\n{c.name}: {c.duration_s:g} s, {c.distance_m:.1f} m '
          f'(published {distance_m:g} m), mean {c.distance_m / c.duration_s * 3.6:.2f} km/h')
    assert c.duration_s == duration_s
    assert c.n_samples == duration_s + 1
    np.testing.assert_array_equal(c.time_s, np.arange(duration_s + 1.0))
    assert abs(c.distance_m / distance_m - 1.0) < rel_tol
    assert math.isclose(c.max_speed_m_s, top_kmh * KMH, rel_tol=1e-12)
    assert c.speed_m_s[0] == 0.0 and c.speed_m_s[-1] == 0.0


def test_japan_plateaus() -> None:
    plateaus = {op.v_from_kmh for op in JAPAN_10_MODE_OPERATIONS + JAPAN_15_MODE_OPERATIONS
                if op.kind == 'steady'}
    assert plateaus == {20.0, 40.0, 50.0, 60.0, 70.0}
    assert sum(op.duration_s for op in JAPAN_10_MODE_OPERATIONS) == 135
    assert sum(op.duration_s for op in JAPAN_15_MODE_OPERATIONS) == 231
    assert cycles.JAPAN_10_15_LEAD_IN_IDLE_S + 3 * 135 + 231 == 660


def test_nedc_is_four_ece_and_one_eudc() -> None:
    c, u, x = nedc(), ece15_urban(), eudc()
    for k in range(4):
        np.testing.assert_array_equal(c.speed_m_s[195 * k:195 * (k + 1) + 1], u.speed_m_s)
    np.testing.assert_array_equal(c.speed_m_s[780:], x.speed_m_s)
    assert math.isclose(c.distance_m, 4 * u.distance_m + x.distance_m, rel_tol=1e-12)


def test_modal_cycle_rejects_bad_tables() -> None:
    with pytest.raises(CycleError, match='no operations'):
        modal_cycle('x', [])
    with pytest.raises(CycleError, match=r'operation 2 .*starts at 10\.0 km/h.*ends at 20\.0'):
        modal_cycle('x', [ModalOperation('accelerate', 5, 0.0, 20.0),
                          ModalOperation('steady', 5, 10.0, 10.0)])
    with pytest.raises(CycleError, match=r'operation 1 .*duration_s = 0'):
        modal_cycle('x', [ModalOperation('idle', 0, 0.0, 0.0)])
    with pytest.raises(CycleError, match="does not fit the kind 'steady'"):
        modal_cycle('x', [ModalOperation('steady', 5, 0.0, 10.0)])
    with pytest.raises(CycleError, match="unknown kind 'cruise'"):
        modal_cycle('x', [ModalOperation('cruise', 5, 0.0, 0.0)])  # type: ignore[arg-type]


def test_modal_cycle_breakpoints_only() -> None:
    c = modal_cycle('x', [ModalOperation('accelerate', 10, 0.0, 36.0),
                          ModalOperation('decelerate', 10, 36.0, 0.0)], dt_s=None)
    np.testing.assert_array_equal(c.time_s, [0.0, 10.0, 20.0])
    assert math.isclose(c.distance_m, 100.0)


# --------------------------------------------------------------------------------------------
# names and get_cycle
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize(('alias', 'name'), [
    ('nedc', 'nedc'), ('NEDC', 'nedc'), (' nedc ', 'nedc'), ('japan_10_15', 'japan_10_15'),
    ('1015', 'japan_10_15'), ('10-15', 'japan_10_15'), ('JC10_15', 'japan_10_15'),
    ('Japan-10-15', 'japan_10_15'), ('japan 10.15', 'japan_10_15'),
])
def test_aliases(alias: str, name: str) -> None:
    assert builtin_cycle(alias).name == name
    assert get_cycle(alias).name == name
    assert builtin_cycle(alias) is builtin_cycle(name)  # cached, immutable


def test_builtin_cycles_tuple() -> None:
    assert BUILTIN_CYCLES == ('nedc', 'japan_10_15')


def test_unknown_builtin_lists_the_names() -> None:
    with pytest.raises(CycleError) as info:
        builtin_cycle('wltc')
    assert "'wltc'" in str(info.value)
    for name in BUILTIN_CYCLES:
        assert name in str(info.value)


def test_get_cycle_unknown_name_not_a_file(tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(CycleError) as info:
        get_cycle('udds')
    msg = str(info.value)
    assert "'udds'" in msg and 'nedc' in msg and 'japan_10_15' in msg and 'file' in msg


def test_get_cycle_rejects_empty_and_non_path() -> None:
    with pytest.raises(CycleError, match='is empty'):
        get_cycle('  ')
    with pytest.raises(CycleError, match='built-in name'):
        get_cycle(42)  # type: ignore[arg-type]


def test_get_cycle_missing_csv_path(tmp_path: Path) -> None:
    missing = tmp_path / 'nope.csv'
    with pytest.raises(CycleFileError, match='not found') as info:
        get_cycle(str(missing))
    assert str(missing) in str(info.value)


def test_get_cycle_csv_and_resampling(tmp_path: Path, shared_cycles: Path) -> None:
    path = write(tmp_path, 'time_s,speed_kmh\n0,0\n10,36\n20,0\n')
    c = get_cycle(path)
    np.testing.assert_array_equal(c.time_s, np.arange(21.0))
    assert get_cycle(str(path), dt_s=None).n_samples == 3
    assert get_cycle('nedc', dt_s=None) is nedc()
    half = get_cycle('nedc', dt_s=0.5)
    assert half.n_samples == 2361
    assert math.isclose(half.distance_m, nedc().distance_m, rel_tol=1e-12)
    udds = get_cycle(shared_cycles / 'cycle_udds.csv')
    assert udds.n_samples == 1370


# --------------------------------------------------------------------------------------------
# DriveCycle
# --------------------------------------------------------------------------------------------

def small_cycle() -> DriveCycle:
    return DriveCycle('tri', [0.0, 10.0, 20.0, 25.0], [0.0, 10.0, 10.0, 0.0])


def test_drive_cycle_summary() -> None:
    c = small_cycle()
    assert c.n_samples == 4
    assert c.duration_s == 25.0
    assert c.distance_m == pytest.approx(50.0 + 100.0 + 25.0)
    assert c.max_speed_m_s == 10.0
    assert not c.is_uniform and nedc().is_uniform
    np.testing.assert_allclose(c.speed_km_h, [0.0, 36.0, 36.0, 0.0])
    assert 'tri' in repr(c) and 'n_samples=4' in repr(c)


def test_drive_cycle_arrays_are_read_only_copies() -> None:
    t = np.array([0.0, 1.0, 2.0])
    c = DriveCycle('x', t, [0, 1, 0])
    t[1] = 5.0
    assert c.time_s[1] == 1.0
    assert c.speed_m_s.dtype == np.float64
    with pytest.raises(ValueError):
        c.time_s[0] = 1.0
    with pytest.raises(AttributeError):
        c.name = 'y'  # type: ignore[misc]


def test_drive_cycle_equality_and_hash() -> None:
    assert small_cycle() == small_cycle()
    assert hash(small_cycle()) == hash(small_cycle())
    assert small_cycle() != DriveCycle('tri', [0.0, 10.0, 20.0, 25.0], [0.0, 10.0, 9.0, 0.0])
    assert small_cycle() != 'tri'


def test_acceleration_is_the_zero_order_hold_step() -> None:
    c = small_cycle()
    a = c.acceleration_m_s2()
    np.testing.assert_allclose(a, [1.0, 0.0, -2.0])
    np.testing.assert_allclose(c.acceleration_m_s2(include_last=True), [1.0, 0.0, -2.0, 0.0])
    # constant a[k] over step k from v[k] reaches v[k+1] and covers the trapezoid's distance
    for cyc in (c, nedc(), japan_10_15(), nedc().resampled(0.5)):
        t, v = cyc.time_s, cyc.speed_m_s
        a = cyc.acceleration_m_s2()
        dt = np.diff(t)
        assert a.shape == (cyc.n_samples - 1,)
        np.testing.assert_allclose(v[:-1] + a * dt, v[1:], atol=1e-12)
        assert math.isclose(float(np.sum(v[:-1] * dt + 0.5 * a * dt**2)), cyc.distance_m,
                            rel_tol=1e-12)


def test_at_interpolates() -> None:
    c = small_cycle()
    assert c.at(5.0) == 5.0 and isinstance(c.at(5.0), float)
    assert c.at(22.5) == 5.0
    assert c.at(25.0) == 0.0
    np.testing.assert_allclose(c.at([0.0, 5.0, 15.0]), [0.0, 5.0, 10.0])
    assert c.at(np.array([[1.0, 2.0]])).shape == (1, 2)
    for bad in (-1.0, 25.5, math.nan, math.inf, [1.0, 30.0]):
        with pytest.raises(CycleError, match='outside the route'):
            c.at(bad)


@pytest.mark.parametrize(('time_s', 'speed_m_s', 'fragment'), [
    ([0.0, 1.0], [0.0], 'has 2 samples but speed_m_s has 1'),
    ([0.0], [0.0], 'at least 2 samples'),
    ([[0.0, 1.0]], [[0.0, 1.0]], 'shape'),
    ([1.0, 2.0], [0.0, 0.0], 'time_s[0] = 1.0'),
    ([0.0, 2.0, 2.0], [0.0, 0.0, 0.0], 'time_s[2] = 2.0 is not after'),
    ([0.0, 2.0, 1.0], [0.0, 0.0, 0.0], 'strictly increasing'),
    ([0.0, math.nan], [0.0, 0.0], 'time_s[1] = nan is not finite'),
    ([0.0, 1.0], [0.0, math.inf], 'speed_m_s[1] = inf is not finite'),
    ([0.0, 1.0], [0.0, -0.5], 'speed_m_s[1] = -0.5 is negative'),
    ([0.0, 1.0], [0.0, 150.0], 'exceeds 100 m/s'),
    ([0.0, 90000.0], [0.0, 0.0], 'exceeds 24 h'),
    ([0.0, 1e-4], [0.0, 0.0], 'below 0.001 s'),
    (['a', 'b'], [0.0, 0.0], 'not an array of numbers'),
])
def test_drive_cycle_validation(time_s: object, speed_m_s: object, fragment: str) -> None:
    with pytest.raises(CycleError) as info:
        DriveCycle('bad', time_s, speed_m_s)  # type: ignore[arg-type]
    assert fragment in str(info.value)
    assert "'bad'" in str(info.value)


def test_resampling_keeps_distance(shared_cycles: Path) -> None:
    for c in (nedc(), japan_10_15(), load_cycle_csv(shared_cycles / 'cycle_udds.csv'),
              load_cycle_csv(shared_cycles / 'cycle_hwfet.csv')):
        for dt in (0.5, 0.25, 0.1):
            r = c.resampled(dt)
            assert r.duration_s == c.duration_s
            assert r.n_samples == round(c.duration_s / dt) + 1
            assert math.isclose(r.distance_m, c.distance_m, rel_tol=1e-9), (c.name, dt)
            np.testing.assert_allclose(np.diff(r.time_s), dt, rtol=1e-9)
        coarse = c.resampled(2.0)  # misses breakpoints at odd seconds: cuts corners, a little
        print(f'\n{c.name}: dt 1 s {c.distance_m:.1f} m, dt 2 s {coarse.distance_m:.1f} m')
        assert abs(coarse.distance_m / c.distance_m - 1.0) < 0.005
    again = nedc().resampled(0.5).resampled(1.0)
    np.testing.assert_allclose(again.speed_m_s, nedc().speed_m_s, atol=1e-12)


def test_resampling_grid_and_tail() -> None:
    c = DriveCycle('x', [0.0, 10.0], [0.0, 10.0])
    r = c.resampled(3.0)
    np.testing.assert_array_equal(r.time_s, [0.0, 3.0, 6.0, 9.0])  # partial last step dropped
    np.testing.assert_allclose(r.speed_m_s, [0.0, 3.0, 6.0, 9.0])
    r = c.resampled(0.1)
    assert r.n_samples == 101 and r.time_s[-1] == 10.0
    for bad in (0.0, -1.0, math.nan, math.inf, 1e-5, 'x', True):
        with pytest.raises(CycleError, match='dt_s'):
            c.resampled(bad)  # type: ignore[arg-type]
    with pytest.raises(CycleError, match='exceeds the duration'):
        c.resampled(11.0)


# --------------------------------------------------------------------------------------------
# CSV loader: the shared reference cycles
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize(('stem', 'n_samples', 'distance_km'), [
    ('nedc', 1181, 10.93), ('udds', 1370, 11.99), ('hwfet', 766, 16.51),
    ('japan_10_15', 661, 4.17),
])
def test_loader_reads_shared_cycles(stem: str, n_samples: int, distance_km: float,
                                    shared_cycles: Path) -> None:
    path = shared_cycles / f'cycle_{stem}.csv'
    c = load_cycle_csv(path)
    print(f'\n{path.name}: {c.n_samples} samples, {c.duration_s:g} s, {c.distance_m:.1f} m, '
          f'top {c.max_speed_m_s * 3.6:.2f} km/h')
    assert c.name == f'cycle_{stem}'
    assert c.n_samples == n_samples
    assert c.duration_s == n_samples - 1
    assert abs(c.distance_m / (1000 * distance_km) - 1.0) < 0.005
    # both speed_kmh and speed_mps are there: m/s is preferred, and they agree
    kmh = parse_cycle_csv(
        '\n'.join(line.replace('speed_mps', 'ignored') for line in
                  path.read_text(encoding='utf-8').splitlines()), source=str(path))
    np.testing.assert_allclose(kmh.speed_m_s, c.speed_m_s, atol=2e-4)  # mps has 3 decimals
    assert load_cycle_csv(path, dt_s=0.5).distance_m == pytest.approx(c.distance_m, rel=1e-9)


# --------------------------------------------------------------------------------------------
# CSV loader: accepted variations
# --------------------------------------------------------------------------------------------

def test_loader_units_and_preference(tmp_path: Path) -> None:
    c = load_cycle_csv(write(tmp_path, 'time_s,speed_mph\n0,0\n1,10\n'))
    assert c.speed_m_s[1] == pytest.approx(4.4704)
    c = load_cycle_csv(write(tmp_path, 'time_s,speed_km_h\n0,0\n1,36\n'))
    assert c.speed_m_s[1] == pytest.approx(10.0)
    c = load_cycle_csv(write(tmp_path, 'time_s,speed_m_s\n0,0\n1,3\n'))
    assert c.speed_m_s[1] == 3.0
    # several speed columns: m/s, then km/h, then mph
    c = load_cycle_csv(write(tmp_path, 'speed_mph,speed_kmh,time_s,speed_mps\n0,0,0,0\n1,2,1,3\n'))
    assert c.speed_m_s[1] == 3.0
    c = load_cycle_csv(write(tmp_path, 'speed_mph,speed_kmh,time_s\n0,0,0\n1,36,1\n'))
    assert c.speed_m_s[1] == pytest.approx(10.0)
    # a bare 'speed' column next to an accepted one is ignored
    c = load_cycle_csv(write(tmp_path, 'time_s,speed,speed_kmh\n0,x,0\n1,y,36\n'))
    assert c.speed_m_s[1] == pytest.approx(10.0)


def test_loader_shifts_the_start_to_zero(tmp_path: Path) -> None:
    c = load_cycle_csv(write(tmp_path, 'time_s,speed_mps\n100,1\n101,2\n103,0\n'))
    np.testing.assert_array_equal(c.time_s, [0.0, 1.0, 3.0])
    np.testing.assert_array_equal(c.speed_m_s, [1.0, 2.0, 0.0])
    c = load_cycle_csv(write(tmp_path, 'time_s,speed_mps\n-5,0\n0,1\n'))
    np.testing.assert_array_equal(c.time_s, [0.0, 5.0])


def test_loader_tolerates_comments_blank_lines_bom_crlf_case(tmp_path: Path) -> None:
    text = ('\ufeff# source: test\r\n\r\n  # another comment\r\n Time_S , Speed_KMH ,note\r\n'
            '0, 0 ,start\r\n# mid-file comment\r\n\r\n1,36,"a, quoted"\r\n2,0,\r\n')
    c = load_cycle_csv(write(tmp_path, text), name='custom')
    assert c.name == 'custom'
    np.testing.assert_array_equal(c.time_s, [0.0, 1.0, 2.0])
    np.testing.assert_allclose(c.speed_m_s, [0.0, 10.0, 0.0])
    # old-Mac line breaks; a blank extra field is allowed
    c = load_cycle_csv(write(tmp_path, 'time_s,speed_mps\r0,0\r1,1,\r'))
    assert c.n_samples == 2
    c = load_cycle_csv(write(tmp_path, 'time_s,speed_mps\n0,-0\n1e0,1_0\n'))
    assert c.speed_m_s[0] == 0.0 and math.copysign(1.0, c.speed_m_s[0]) == 1.0
    assert c.speed_m_s[1] == 10.0
    assert load_cycle_csv(write(tmp_path, 'time_s,speed_mps\n0,0\n1,1\n'), dt_s=0.5).n_samples == 3


# --------------------------------------------------------------------------------------------
# CSV loader: every bad input raises a one-line CycleError naming line, column and value
# --------------------------------------------------------------------------------------------

# (content, fragments the message must hold, line, column)
BAD_FILES = {
    'empty': ('', ['is empty'], None, ''),
    'only-comments': ('# a comment\n\n# another\n', ['is empty'], None, ''),
    'header-only': ('# c\ntime_s,speed_kmh\n', ['no data rows', 'line 2'], None, ''),
    'no-time-column': ('distance_m,speed_kmh\n0,0\n1,1\n',
                       ['line 1', 'no time column', "'time_s'", "'distance_m'"], 1, ''),
    'bare-time': ('time,speed_kmh\n0,0\n1,1\n',
                  ['line 1', "column 'time'", 'no unit', "'time_s'", 'seconds'], 1, 'time'),
    'time-unknown-unit': ('time_min,speed_kmh\n0,0\n1,1\n',
                          ["column 'time_min'", "unknown time unit 'min'", "'time_s'"], 1,
                          'time_min'),
    'no-speed-column': ('time_s,distance_m\n0,0\n1,1\n',
                        ['line 1', 'no speed column', 'speed_kmh', 'speed_mps', 'speed_mph'], 1,
                        ''),
    'bare-speed': ('time_s,speed\n0,0\n1,1\n',
                   ["column 'speed'", 'no unit', 'speed_mps', 'speed_m_s', 'speed_kmh',
                    'speed_km_h', 'speed_mph'], 1, 'speed'),
    'speed-unknown-unit': ('time_s,speed_kph\n0,0\n1,1\n',
                           ["column 'speed_kph'", "unknown speed unit 'kph'", 'speed_kmh'], 1,
                           'speed_kph'),
    'speed-bracket-unit': ('time_s,Speed [km/h]\n0,0\n1,1\n',
                           ["unknown speed unit 'km/h'", 'speed_kmh'], 1, 'Speed [km/h]'),
    'header-is-data': ('0,0\n1,1\n', ['line 1', 'looks like data', 'time_s,speed_kmh'], 1, ''),
    'duplicate-time': ('time_s,time_s,speed_kmh\n0,0,0\n1,1,1\n', ['duplicate time column'], 1,
                       'time_s'),
    'non-numeric': ('# c\ntime_s,speed_kmh\n0,0\n1,abc\n',
                    ['line 4', "column 'speed_kmh'", "value 'abc'", 'not a number'], 4,
                    'speed_kmh'),
    'non-numeric-time': ('time_s,speed_kmh\n0,0\n1s,3\n',
                         ['line 3', "column 'time_s'", "value '1s'", 'not a number'], 3,
                         'time_s'),
    'empty-cell': ('time_s,speed_kmh\n0,0\n1,\n',
                   ['line 3', "column 'speed_kmh'", 'is empty'], 3, 'speed_kmh'),
    'nan-speed': ('time_s,speed_kmh\n0,0\n1,nan\n',
                  ['line 3', "column 'speed_kmh'", "value 'nan'", 'not finite'], 3, 'speed_kmh'),
    'inf-time': ('time_s,speed_kmh\n0,0\ninf,1\n',
                 ['line 3', "column 'time_s'", "value 'inf'", 'not finite'], 3, 'time_s'),
    'overflow': ('time_s,speed_mps\n0,0\n1,1e999\n', ["value '1e999'", 'not finite'], 3,
                 'speed_mps'),
    'negative-speed': ('time_s,speed_kmh\n0,0\n1,-1.5\n2,0\n',
                       ['line 3', "column 'speed_kmh'", "value '-1.5'", 'negative'], 3,
                       'speed_kmh'),
    'implausible-speed': ('time_s,speed_mps\n0,0\n1,120\n',
                          ['line 3', "value '120'", 'above 100 m/s', 'unit'], 3, 'speed_mps'),
    'time-repeated': ('time_s,speed_kmh\n0,0\n1,1\n1,2\n',
                      ['line 4', "column 'time_s'", "value '1'", 'line 3',
                       'strictly increasing'], 4, 'time_s'),
    'time-decreasing': ('time_s,speed_kmh\n0,0\n2,1\n1.5,2\n',
                        ['line 4', "value '1.5'", 'strictly increasing'], 4, 'time_s'),
    'time-step-too-small': ('time_s,speed_kmh\n0,0\n0.0001,1\n',
                            ['line 3', "value '0.0001'", '0.001 s'], 3, 'time_s'),
    'longer-than-24h': ('time_s,speed_kmh\n0,0\n3600,10\n86401,0\n',
                        ['line 4', "value '86401'", 'longer than 24 h'], 4, 'time_s'),
    'longer-than-24h-shifted': ('time_s,speed_kmh\n-50000,0\n40000,0\n',
                                ['line 3', 'longer than 24 h'], 3, 'time_s'),
    'one-sample': ('time_s,speed_kmh\n0,0\n', ['line 2', 'only one data row', 'at least 2'], 2,
                   ''),
    'too-few-fields': ('time_s,speed_kmh\n0,0\n1\n', ['line 3', '1 field(s)', 'has 2'], 3, ''),
    'too-many-fields': ('time_s,speed_kmh\n0,0\n1,2,3\n', ['line 3', '3 field(s)'], 3, ''),
    'bad-quoting': ('time_s,speed_kmh\n0,0\n1,"2\n', ['line 3', 'malformed CSV'], 3, ''),
}


@pytest.mark.parametrize('case', list(BAD_FILES))
def test_loader_rejects_bad_input(case: str, tmp_path: Path) -> None:
    text, fragments, line, column = BAD_FILES[case]
    path = write(tmp_path, text, f'{case}.csv')
    with pytest.raises(CycleError) as info:
        load_cycle_csv(path)
    err = info.value
    msg = str(err)
    print(f'\n{case}: {msg}')
    assert isinstance(err, CycleFileError) and isinstance(err, ValueError)
    assert '\n' not in msg
    assert msg.startswith(str(path))
    for fragment in fragments:
        assert fragment in msg, (fragment, msg)
    assert err.line == line
    assert err.column == column
    assert err.path == str(path)


def test_loader_missing_file(tmp_path: Path) -> None:
    missing = tmp_path / 'missing.csv'
    with pytest.raises(CycleFileError, match='not found') as info:
        load_cycle_csv(missing)
    assert str(missing) in str(info.value)


def test_loader_directory(tmp_path: Path) -> None:
    with pytest.raises(CycleFileError, match='is a directory'):
        load_cycle_csv(tmp_path)


def test_loader_not_utf8(tmp_path: Path) -> None:
    path = write(tmp_path, b'time_s,speed_kmh\n0,0\n1,\xff\n')
    with pytest.raises(CycleFileError, match=r'line 3: is not UTF-8') as info:
        load_cycle_csv(path)
    assert info.value.line == 3


def test_loader_bad_path_values() -> None:
    with pytest.raises(CycleFileError, match='cannot read'):
        load_cycle_csv('bad\x00name.csv')


def test_loader_bad_dt(tmp_path: Path) -> None:
    with pytest.raises(CycleError, match='dt_s'):
        load_cycle_csv(write(tmp_path, 'time_s,speed_kmh\n0,0\n1,1\n'), dt_s=0.0)


def test_max_speed_constant_is_a_plausibility_bound() -> None:
    assert MAX_SPEED_M_S * 3.6 == pytest.approx(360.0)
