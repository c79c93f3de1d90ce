"""Stage tables built for chunks of steps (stage_batch) against the per-step reference path,
on routes whose steps do not repeat; the compact modal stage; the synthetic routes."""

from __future__ import annotations

import numpy as np
import pytest

from hev_sim_node.model.cycles import DriveCycle, get_cycle
from hev_sim_node.model.params import load_vehicle_params
from hev_sim_node.model.reference_data import find_shared_data

from hev_dp_planner.solver.dp_core import DPGrid, TerminalWindow
from hev_dp_planner.solver.dp_modal import ModalStage, solve_modal
from hev_dp_planner.errors import GridError
from hev_dp_planner.plan.planning import plan_route
from hev_dp_planner.plan.problem import CASES, HevDpProblem
from hev_dp_planner.studies.synthetic_routes import synthetic_route, trips_of


@pytest.fixture(scope='module')
def params():
    return load_vehicle_params()


@pytest.fixture(scope='module')
def sources():
    out = [get_cycle('nedc'), get_cycle('japan_10_15')]
    data = find_shared_data(required=False)
    if data is not None and (data / 'cycles' / 'cycle_udds.csv').exists():
        out.append(get_cycle(data / 'cycles' / 'cycle_udds.csv'))
    return out


@pytest.fixture(scope='module')
def route(sources):
    """80 steps of a synthetic route: almost no speed pair repeats."""
    return synthetic_route(sources, 80, seed=3)


def _pair(params, route, case, formulation):
    spec = CASES[case]
    a = HevDpProblem(params, route, spec, formulation=formulation)
    b = HevDpProblem(params, route, spec, formulation=formulation)
    b.table_path = 'step'
    return a, b


def _same_table(u, w, k, d):
    fu, fw = np.isfinite(u.cost), np.isfinite(w.cost)
    assert np.array_equal(fu, fw), f'step {k}, from-state {d}: feasibility differs at ' \
        f'{np.flatnonzero(fu != fw)[:5]}'
    np.testing.assert_allclose(u.cost[fu], w.cost[fu], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(u.dx[fu], w.dx[fu], rtol=1e-11, atol=1e-15)


@pytest.mark.parametrize('case', [1, 2])
@pytest.mark.parametrize('formulation', ['paper', 'drivable'])
def test_batch_tables_equal_the_per_step_path(params, route, case, formulation):
    a, b = _pair(params, route, case, formulation)
    distinct = {a._key(k) for k in range(a.n_steps)}
    assert len(distinct) > 0.6 * a.n_steps          # a route without repetition
    for k in range(a.n_steps):
        x, y = a.stage(k), b.stage(k)
        if formulation == 'paper':
            _same_table(x, y, k, None)
            continue
        assert isinstance(x, ModalStage) and x.compact and not y.compact
        fin = np.isfinite(y.tables[0].cost)
        assert np.array_equal(x.to_state[fin], y.to_state[fin])
        for d in range(y.n_discrete):
            _same_table(x.table(d), y.tables[d], k, d)


def test_route_feasibility_scan_equals_the_per_step_path(params, sources):
    # a route beyond the vehicle at some steps (a speed jump), to exercise both branches
    r = synthetic_route(sources, 60, seed=5)
    v = r.speed_m_s.copy()
    v[30] = v[29] + 8.0
    route = DriveCycle('jump', r.time_s, v)
    for formulation in ('paper', 'drivable'):
        a, b = _pair(params, route, 2, formulation)
        fa = [a.step_feasible(v[k], v[k + 1]) for k in range(a.n_steps)]
        fb = [b.step_feasible(v[k], v[k + 1]) for k in range(b.n_steps)]
        assert fa == fb and not all(fa)


@pytest.mark.parametrize('formulation', ['paper', 'drivable'])
def test_decode_equals_chosen_controls(params, route, formulation):
    a = HevDpProblem(params, route, CASES[2], formulation=formulation)
    rng = np.random.default_rng(0)
    steps = np.arange(a.n_steps)
    j = rng.integers(0, a.n_controls_max, steps.size)
    j[:4] = [0, 1, a.n_controls_max - 1, a.n_controls_max - 2]   # EV, parallel, extras
    c = a.decode(steps, j)
    for k in steps:
        ref, where = a.chosen_controls(int(k), np.array([j[k]]))
        i = int(where[0])
        assert c.mode[k] == ref.mode[i]
        for f in ('tau_e_nm', 'omega_e_rad_s', 'tau_m_nm', 'tau_g_nm', 'tau_b_nm', 'p_batt_w',
                  'fuel_rate_g_s'):
            np.testing.assert_allclose(getattr(c, f)[k], getattr(ref, f)[i], rtol=1e-12,
                                       atol=1e-9, err_msg=f'{f} at step {k}')


def test_compact_modal_stages_solve_as_their_full_tables(params, route):
    a = HevDpProblem(params, route, CASES[2], formulation='drivable')
    compact = [a.stage(k) for k in range(a.n_steps)]
    full = [ModalStage(s.tables, s.to_state) for s in compact]
    spec = CASES[2]
    grid = DPGrid(spec.soc_min, spec.soc_max, spec.dx_soc)
    window = TerminalWindow(0.595, 0.605)
    x, y = solve_modal(compact, grid, window), solve_modal(full, grid, window)
    fin = np.isfinite(y.value)
    assert np.array_equal(np.isfinite(x.value), fin)
    np.testing.assert_allclose(x.value[fin], y.value[fin], rtol=1e-12)
    assert x.infeasible_from == y.infeasible_from


def test_plan_on_a_route_without_repetition_matches_the_per_step_tables(params, route,
                                                                        monkeypatch):
    a = plan_route(params, route, 1, formulation='paper', workers=0)
    monkeypatch.setattr(HevDpProblem, 'table_path', 'step')
    b = plan_route(params, route, 1, formulation='paper', workers=0)
    assert a.total_cost_g == pytest.approx(b.total_cost_g, rel=1e-9)
    assert a.solution.infeasible_steps == b.solution.infeasible_steps
    np.testing.assert_allclose(a.soc, b.soc, atol=1e-12)


def test_synthetic_route_is_seeded_and_pure(sources):
    a = synthetic_route(sources, 500, seed=1)
    b = synthetic_route(sources, 500, seed=1)
    c = synthetic_route(sources, 500, seed=2)
    assert a.n_samples == 501 and np.array_equal(a.speed_m_s, b.speed_m_s)
    assert not np.array_equal(a.speed_m_s, c.speed_m_s)
    assert a.speed_m_s[0] == 0.0 and a.speed_m_s.min() >= 0.0
    assert np.allclose(np.diff(a.time_s), 1.0)
    pairs = set(zip(a.speed_m_s[:-1], a.speed_m_s[1:]))
    # NEDC repeats itself (about 180 distinct speed pairs in 1180 steps, 15 %); the scaled
    # trips do not: 172 of 500 from the built-in cycles alone, more with UDDS from the shared
    # data
    assert len(pairs) > 0.3 * 500
    assert all(t[0] == 0.0 and t[-1] == 0.0 for t in trips_of(sources[0]))


def test_synthetic_route_bad_arguments(sources):
    for kwargs, field in (({'n_steps': 0}, 'n_steps'), ({'speed_scale': (1.2, 1.0)},
                                                         'speed_scale'),
                          ({'stop_s': (5, 2)}, 'stop_s')):
        args = {'n_steps': 10, 'seed': 0, **kwargs}
        with pytest.raises(GridError, match=field):
            synthetic_route(sources, **args)
    still = DriveCycle('still', np.arange(5.0), np.zeros(5))
    with pytest.raises(GridError, match='sources'):
        synthetic_route([still], 10, 0)
