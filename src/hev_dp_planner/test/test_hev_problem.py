"""Tests of the HEV problem (38)-(39) on top of the DP core: the stage tables of
:class:`~hev_dp_planner.plan.problem.HevDpProblem` against the reference solver, the constraints
the tables encode, :func:`~hev_dp_planner.plan.planning.plan_route` and the ``hev-dp`` command.

Short routes (slices of NEDC) and coarse grids keep the whole file at a few seconds.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from hev_dp_planner import cli
from hev_dp_planner.solver.dp_core import DPGrid, TerminalWindow, solve
from hev_dp_planner.solver.dp_reference import reference_solve
from hev_dp_planner.errors import GridError
from hev_dp_planner.plan.planning import TERMINAL_HALF_WIDTH, PlanResult, plan_route
from hev_dp_planner.plan.problem import CASES, GridSpec, HevDpProblem
from hev_sim_node.model.cycles import DriveCycle, get_cycle
from hev_sim_node.model.dynamics import Mode
from hev_sim_node.model.params import RPM_TO_RAD_S, VehicleParams, load_vehicle_params

pytestmark = pytest.mark.filterwarnings('error::RuntimeWarning')

#: coarse grid: 50 SoC points, 7 x 12 engine points (92 controls per step)
COARSE = GridSpec(0.02, 25.0, 500.0)
#: the SoC step of case 1 with the coarse controls
COARSE_X01 = GridSpec(0.1, 25.0, 500.0)
SOC0 = 0.6

# NEDC slices (start, steps): [8:38] idle, 0 -> 15 km/h in 4 s, cruise, stop;
# [45:85] 0 -> 32 km/h with a gear-change pause, cruise, braking; [10:22] the first
# acceleration (for the full case-1 control grid).
FIRST_HILL = (8, 30)
SECOND_HILL = (45, 40)
FIRST_ACCEL = (10, 12)


@pytest.fixture(scope='module')
def params() -> VehicleParams:
    return load_vehicle_params()


@pytest.fixture(scope='module')
def nedc() -> DriveCycle:
    return get_cycle('nedc')


def nedc_slice(nedc: DriveCycle, start: int, n_steps: int) -> DriveCycle:
    """Steps ``start .. start + n_steps`` of NEDC as a route of its own (time from 0)."""
    v = nedc.speed_m_s[start:start + n_steps + 1]
    return DriveCycle(f'nedc_{start}_{start + n_steps}', np.arange(v.size, dtype=float), v)


def dp_setup(spec: GridSpec, soc0: float = SOC0) -> tuple[DPGrid, TerminalWindow]:
    return (DPGrid(spec.soc_min, spec.soc_max, spec.dx_soc),
            TerminalWindow(soc0 - TERMINAL_HALF_WIDTH, soc0 + TERMINAL_HALF_WIDTH))


@pytest.fixture(scope='module')
def short_plan(params: VehicleParams, nedc: DriveCycle) -> PlanResult:
    return plan_route(params, nedc_slice(nedc, *SECOND_HILL), COARSE, 'exact', SOC0)


# ---------------------------------------------------------------------------------------
# fast solver against the reference, on the HEV stage tables
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize('route, spec', [
    (FIRST_HILL, COARSE),
    (SECOND_HILL, COARSE),
    (SECOND_HILL, COARSE_X01),
    (FIRST_ACCEL, CASES[1]),
], ids=['hill1-dx0.02', 'hill2-dx0.02', 'hill2-dx0.1', 'accel-case1'])
def test_fast_solver_matches_reference_on_hev_tables(params, nedc, route, spec):
    problem = HevDpProblem(params, nedc_slice(nedc, *route), spec, 'exact')
    tables = [problem.stage(k) for k in range(problem.n_steps)]
    grid, window = dp_setup(spec)
    fast = solve(tables, grid, window)
    ref = reference_solve(tables, grid, window)
    assert fast.feasible and ref.feasible, (fast.message, ref.message)
    # the same steps and states are feasible
    assert fast.infeasible_from == ref.infeasible_from
    assert fast.no_control_steps == ref.no_control_steps
    fin = np.isfinite(ref.value)
    np.testing.assert_array_equal(np.isfinite(fast.value), fin)
    np.testing.assert_array_equal(fast.policy >= 0, ref.policy >= 0)
    np.testing.assert_allclose(fast.x_low, ref.x_low, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.x_high, ref.x_high, rtol=0, atol=1e-12)
    # the problem is not trivial: some grid states cannot reach the window
    assert (~fin[0]).any() and fin[0].any()
    # the same total cost V_0(soc0), within 0.1 % (in fact to round-off)
    v_fast, v_ref = fast.value_at(0, SOC0), ref.value_at(0, SOC0)
    assert math.isfinite(v_ref) and v_ref > 0
    assert v_fast == pytest.approx(v_ref, rel=1e-3)
    np.testing.assert_allclose(fast.value[fin], ref.value[fin], rtol=1e-9)


# ---------------------------------------------------------------------------------------
# stage tables: what the constraints of (38) do
# ---------------------------------------------------------------------------------------


@pytest.fixture(scope='module')
def nedc_coarse(params, nedc) -> HevDpProblem:
    """The whole NEDC on the coarse grid (cheap tables; low and high speeds)."""
    return HevDpProblem(params, nedc, COARSE, 'exact')


def test_stage_tables_cost_finite_exactly_where_feasible(params, nedc_coarse):
    bat = params.battery
    p = nedc_coarse
    for k in range(0, p.n_steps, 2):
        c = p.controls(k)
        t = p.stage(k)
        assert t.cost.shape == (p.n_controls_max,) == t.dx.shape  # constant battery: 1-D
        within = ((c.p_batt_w <= bat.max_discharge_power_w)
                  & (c.p_batt_w >= -bat.max_charge_power_w * (1 + 1e-9) - 1e-6))
        fin = np.isfinite(t.cost)
        np.testing.assert_array_equal(fin, c.feasible & within, err_msg=f'step {k}')
        assert np.isfinite(t.dx).all()
        assert (t.cost[fin] >= -1e6).all()
        assert np.isfinite(c.fuel_rate_g_s[c.feasible]).all()
        assert (c.fuel_rate_g_s[c.feasible] >= 0).all()


def test_ev_control_is_index_0_at_every_step(nedc_coarse, nedc):
    p = nedc_coarse
    for k in range(p.n_steps):
        c = p.controls(k)
        assert c.mode[0] == Mode.EV
        assert c.tau_e_nm[0] == 0.0 and c.omega_e_rad_s[0] == 0.0
        assert c.fuel_rate_g_s[0] == 0.0
        assert np.sum(c.mode == Mode.EV) == 1
        if nedc.speed_m_s[k] == 0.0 and nedc.speed_m_s[k + 1] == 0.0:
            assert c.feasible[0] and math.isfinite(p.stage(k).cost[0]), f'step {k}'


def test_parallel_engine_below_idle_cannot_deliver_torque(params, nedc_coarse):
    p = nedc_coarse
    idle = params.engine.idle_speed_rpm * RPM_TO_RAD_S
    below = above = 0
    for k in range(0, p.n_steps, 2):
        c = p.controls(k)
        par = c.mode == Mode.PARALLEL
        w_par = c.omega_e_rad_s[par]
        assert np.all(w_par == w_par[0])                 # eq. (24): fixed by the speed
        assert w_par[0] == pytest.approx(p.exact.k * p.exact.g_rf * p.v_mid_m_s[k])
        if w_par[0] < idle:
            below += 1
            pushing = par & (c.tau_e_nm > 0)
            assert not c.feasible[pushing].any(), f'step {k}'
            assert not np.isfinite(p.stage(k).cost[pushing]).any()
        else:
            above += 1
    assert below > 0 and above > 0   # NEDC's extra-urban part runs the engine above idle


def test_split_engine_speed_above_generator_limit_is_infeasible(params, nedc_coarse):
    p = nedc_coarse
    d = params.driveline
    w_g_max = params.generator.max_speed_rpm * RPM_TO_RAD_S
    n_over = 0
    for k in range(0, p.n_steps, 2):
        c = p.controls(k)
        spl = c.mode == Mode.SPLIT
        w_g = (1 + d.eps1) * c.omega_e_rad_s - d.eps1 * p.exact.g_rf * p.v_mid_m_s[k]  # eq. (15)
        over = spl & (np.abs(w_g) > w_g_max * (1 + 1e-12))
        n_over += int(over.sum())
        assert not c.feasible[over].any(), f'step {k}'
        assert not np.isfinite(p.stage(k).cost[over]).any()
    assert n_over > 0


def test_battery_power_limits_respected(params, nedc_coarse):
    bat = params.battery
    p = nedc_coarse
    cut = 0
    for k in range(0, p.n_steps, 2):
        c = p.controls(k)
        fin = np.isfinite(p.stage(k).cost)
        assert (c.p_batt_w[fin] <= bat.max_discharge_power_w).all()
        assert (c.p_batt_w[fin] >= -bat.max_charge_power_w * (1 + 1e-9) - 1e-6).all()
        cut += int(np.sum(c.feasible & ~fin))
    assert cut > 0   # the limits do remove some mechanically feasible controls


def test_electric_term_telescopes(params, nedc):
    # the mode-only state: with the engine-speed state, cost_g also holds the fuel of the
    # engine-speed changes, which fuel_g (the controls' fuel and the start fuel) does not
    r = plan_route(params, nedc_slice(nedc, *SECOND_HILL), COARSE, 'exact', SOC0,
                   speed_band_rpm=0.0)
    bat = params.battery
    assert bat.model == 'constant'
    gamma_g_per_j = params.cost.gamma_e_g_per_kj * 1e-3
    expected = gamma_g_per_j * bat.open_circuit_voltage_v * bat.capacity_c * (r.soc[0] - r.soc[-1])
    electric = float(np.sum(r.cost_g - r.fuel_g))       # sum of Gamma_e m_e dt, eqs. (33), (36)
    assert abs(expected) > 1e-3
    assert electric == pytest.approx(expected, rel=1e-9, abs=0)
    assert r.electric_cost_g == pytest.approx(expected, rel=1e-9, abs=0)


# ---------------------------------------------------------------------------------------
# plan_route
# ---------------------------------------------------------------------------------------


def test_plan_route_terminal_window_and_totals(params, short_plan):
    r = short_plan
    assert r.n_steps == SECOND_HILL[1]
    assert r.soc.shape == (r.n_steps + 1,)
    assert r.soc[0] == SOC0
    assert abs(r.soc[-1] - r.soc[0]) <= TERMINAL_HALF_WIDTH + 1e-9
    assert np.isfinite(r.cost_g).all() and np.isfinite(r.fuel_g).all()
    assert r.total_cost_g == pytest.approx(float(np.sum(r.cost_g)), rel=1e-12)
    assert r.total_fuel_g == pytest.approx(float(np.sum(r.fuel_g)), rel=1e-12)
    assert r.total_cost_g == pytest.approx(r.total_fuel_g + r.electric_cost_g, rel=1e-12)
    assert r.total_fuel_g > 0
    litres = r.total_fuel_g / params.cost.fuel_density_g_per_l
    assert r.km_per_l == pytest.approx(r.distance_km / litres, rel=1e-12)
    s = r.summary()
    assert s['total_cost_g'] == pytest.approx(s['fuel_g'] + s['electric_cost_g'], rel=1e-12)
    assert sum(s['mode_counts'].values()) == r.n_steps
    assert s['infeasible_steps'] == []
    assert s['soc_final'] == r.soc[-1]


def test_lookup_along_the_trajectory_returns_its_controls(short_plan):
    r = short_plan
    for k in range(r.n_steps):
        pc = r.lookup(k, float(r.soc[k]))
        assert pc is not None, f'step {k}'
        assert pc.mode == Mode(int(r.mode[k])), f'step {k}'
        assert pc.tau_e_nm == r.tau_e_nm[k] and pc.omega_e_rad_s == r.omega_e_rad_s[k]
    with pytest.raises(GridError):
        r.lookup(r.n_steps, SOC0)


def test_baseline_model_plans_differently(params, nedc, short_plan):
    base = plan_route(params, nedc_slice(nedc, *SECOND_HILL), COARSE, 'baseline', SOC0)
    assert base.model == 'baseline' and short_plan.model == 'exact'
    assert abs(base.soc[-1] - SOC0) <= TERMINAL_HALF_WIDTH + 1e-9
    assert abs(base.total_cost_g - short_plan.total_cost_g) > 1e-3 * short_plan.total_cost_g
    different = ((base.mode != short_plan.mode)
                 | (np.abs(base.tau_e_nm - short_plan.tau_e_nm) > 1e-9)
                 | (np.abs(base.tau_m_nm - short_plan.tau_m_nm) > 1e-9))
    assert different.any()


# ---------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize('spec, field', [
    (GridSpec(0.0, 5.0, 50.0), 'dx_soc'),
    (GridSpec(float('nan'), 5.0, 50.0), 'dx_soc'),
    (GridSpec(0.01, 0.0, 50.0), 'dtau_e_nm'),
    (GridSpec(0.01, 5.0, -50.0), 'domega_e_rpm'),
    (GridSpec(1.5, 5.0, 50.0), 'dx_soc'),            # larger than 0.99 - 0.01
    (GridSpec(0.01, 200.0, 50.0), 'dtau_e_nm'),      # larger than 150 Nm
    (GridSpec(0.01, 5.0, 6000.0), 'domega_e_rpm'),   # larger than 5500 rpm
], ids=['dx0', 'dxnan', 'dtau0', 'domega-neg', 'dx-range', 'dtau-range', 'domega-range'])
def test_bad_grid_raises_grid_error(params, nedc, spec, field):
    route = nedc_slice(nedc, *FIRST_ACCEL)
    with pytest.raises(GridError) as exc:
        HevDpProblem(params, route, spec)
    assert exc.value.field == field
    with pytest.raises(GridError):
        plan_route(params, route, spec)


@pytest.mark.parametrize('soc0', [0.0, 0.005, 0.995, 1.2, -0.1])
def test_soc0_outside_bounds(params, nedc, soc0):
    with pytest.raises(GridError) as exc:
        plan_route(params, nedc_slice(nedc, *FIRST_ACCEL), COARSE, soc0=soc0)
    assert exc.value.field == 'soc0'


@pytest.mark.parametrize('case', [0, 5, 7])
def test_unknown_case(params, nedc, case):
    with pytest.raises(GridError) as exc:
        plan_route(params, nedc_slice(nedc, *FIRST_ACCEL), case)
    assert exc.value.field == 'case'
    assert 'case' in str(exc.value) and str(case) in str(exc.value)


def test_unknown_model(params, nedc):
    with pytest.raises(GridError):
        HevDpProblem(params, nedc_slice(nedc, *FIRST_ACCEL), COARSE, 'exactish')  # type: ignore


# ---------------------------------------------------------------------------------------
# the hev-dp command
# ---------------------------------------------------------------------------------------


@pytest.fixture(scope='module')
def route_csv(tmp_path_factory, nedc) -> Path:
    """NEDC [45:85] (40 s) as a route CSV file."""
    route = nedc_slice(nedc, *SECOND_HILL)
    path = tmp_path_factory.mktemp('routes') / 'short_route.csv'
    rows = '\n'.join(f'{t:g},{v:.6f}' for t, v in zip(route.time_s, route.speed_m_s))
    path.write_text('time_s,speed_mps\n' + rows + '\n')
    return path


def _assert_one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip('\n').split('\n')
    assert len(lines) == 1, err
    assert lines[0].startswith('hev-dp: error: ')
    return lines[0]


def test_cli_unknown_cycle(capsys):
    assert cli.main(['--cycle', 'no_such_cycle', '--quiet']) == 2
    line = _assert_one_line_error(capsys)
    assert 'no_such_cycle' in line


def test_cli_malformed_csv(tmp_path, capsys):
    bad = tmp_path / 'bad.csv'
    bad.write_text('time_s,speed_mps\n0,0\n1,abc\n2,1.0\n')
    assert cli.main(['--cycle', str(bad), '--quiet']) == 2
    line = _assert_one_line_error(capsys)
    assert 'abc' in line


def test_cli_soc0_outside_bounds(route_csv, capsys):
    assert cli.main(['--cycle', str(route_csv), '--soc0', '1.5', '--quiet']) == 2
    assert 'soc0' in _assert_one_line_error(capsys)


def test_cli_zero_soc_step(route_csv, capsys):
    assert cli.main(['--cycle', str(route_csv), '--dx-soc', '0', '--quiet']) == 2
    assert 'dx_soc' in _assert_one_line_error(capsys)


def test_cli_missing_vehicle_file(tmp_path, route_csv, capsys):
    missing = tmp_path / 'no_vehicle.yaml'
    assert cli.main(['--cycle', str(route_csv), '--vehicle', str(missing), '--quiet']) == 2
    assert 'no_vehicle.yaml' in _assert_one_line_error(capsys)


JSON_KEYS = {'case', 'cycle', 'model', 'n_steps', 'n_soc', 'n_controls_max', 'solve_seconds',
             'total_cost_g', 'fuel_g', 'electric_cost_g', 'distance_km', 'km_per_l',
             'soc_initial', 'soc_final', 'mode_counts', 'infeasible_steps'}


def test_cli_json(tmp_path, route_csv, capsys):
    out = tmp_path / 'sub' / 'totals.json'
    assert cli.main(['--cycle', str(route_csv), '--case', '1', '--json', str(out),
                     '--quiet']) == 0
    captured = capsys.readouterr()
    assert captured.err == ''
    assert 'total cost' in captured.out
    data = json.loads(out.read_text())
    assert JSON_KEYS <= set(data)
    assert set(data['mode_counts']) == {'ev', 'parallel', 'split'}
    assert data['case'] == 1 and data['model'] == 'exact'
    assert data['n_steps'] == SECOND_HILL[1]
    assert data['n_soc'] == 10
    assert data['n_controls_max'] > 1000
    assert sum(data['mode_counts'].values()) == data['n_steps']
    assert data['infeasible_steps'] == []
    assert data['soc_initial'] == SOC0
    assert abs(data['soc_final'] - SOC0) <= TERMINAL_HALF_WIDTH + 1e-9
    assert data['total_cost_g'] == pytest.approx(data['fuel_g'] + data['electric_cost_g'])
    for key in ('solve_seconds', 'total_cost_g', 'fuel_g', 'distance_km', 'km_per_l'):
        assert isinstance(data[key], (int, float)) and data[key] >= 0, key


def test_cli_plots(tmp_path, route_csv, capsys):
    folder = tmp_path / 'figs'
    assert cli.main(['--cycle', str(route_csv), '--case', '1', '--dtau-e', '25',
                     '--domega-e', '500', '--plots', str(folder), '--quiet']) == 0
    capsys.readouterr()
    pngs = sorted(folder.glob('*.png'))
    assert len(pngs) == 4, pngs
    for png in pngs:
        assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_chosen_controls_equal_the_same_candidates_of_the_full_set(params, nedc):
    """The decoding of a trajectory evaluates only the chosen candidates: the same values
    as the full candidate list (case 1's grid, every kind of step of NEDC's first hills)."""
    p = HevDpProblem(params, nedc, CASES[1], 'exact')
    rng = np.random.default_rng(3)
    fields = ('mode', 'tau_e_nm', 'omega_e_rad_s', 'tau_m_nm', 'tau_g_nm', 'tau_b_nm',
              'p_batt_w', 'fuel_rate_g_s', 'feasible')
    for k in (0, 12, 20, 30, 60, 110, 180):            # idle, accelerating, cruising, braking
        full = p.controls(k)
        picks = [np.array([0]), np.array([1, 5, 5]), rng.integers(0, full.size, 40),
                 np.flatnonzero(full.feasible)[::97]]
        for j in picks:
            sub, where = p.chosen_controls(k, j)
            assert sub.size < full.size
            for name in fields:
                np.testing.assert_allclose(getattr(sub, name)[where], getattr(full, name)[j],
                                           rtol=1e-12, atol=1e-12, err_msg=f'{name}, step {k}')
    with pytest.raises(GridError, match=r'j = 16913: is not a control index'):
        p.chosen_controls(0, np.array([p.n_controls_max]))


def test_plan_decoded_from_the_chosen_controls_equals_the_full_decoding(params, nedc):
    """plan_route decodes with chosen_controls; the full control sets give the same plan."""
    cycle = DriveCycle('nedc-slice', nedc.time_s[:91] - nedc.time_s[0], nedc.speed_m_s[:91])
    r = plan_route(params, cycle, COARSE, 'exact', SOC0, workers=0)
    fired = r.fired
    starts = fired & ~np.concatenate([[False], fired[:-1]])
    assert starts.any()
    for k in range(r.n_steps):
        c, j = r.problem.controls(k), int(r.control[k])
        assert (c.mode[j], c.tau_e_nm[j]) == (r.mode[k], r.tau_e_nm[k]), k
        assert c.omega_e_rad_s[j] == r.omega_e_rad_s[k], k
        assert c.tau_m_nm[j] == pytest.approx(r.tau_m_nm[k], rel=1e-12, abs=1e-12), k
        assert c.tau_g_nm[j] == pytest.approx(r.tau_g_nm[k], rel=1e-12, abs=1e-12), k
        assert c.p_batt_w[j] == pytest.approx(r.p_batt_w[k], rel=1e-12, abs=1e-9), k
        # the plan's fuel adds the start fuel at each start (drivable formulation)
        start = params.engine.start_fuel_g if starts[k] else 0.0
        assert c.fuel_rate_g_s[j] * r.problem.dt_s + start == pytest.approx(r.fuel_g[k],
                                                                             rel=1e-12), k
