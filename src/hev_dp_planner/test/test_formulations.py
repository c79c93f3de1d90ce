"""The two DP formulations: 'paper' keeps problem (38)-(39) and its Table 3 figures; the
default 'drivable' one has engine drag, fuel cut, brake blending and the mode state; routes
beyond the vehicle with infeasible='error' | 'best-effort'."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hev_sim_node.model.cycles import DriveCycle, get_cycle
from hev_sim_node.model.dynamics import Mode
from hev_sim_node.model.params import load_vehicle_params

from hev_dp_planner.cli import main as hev_dp
from hev_dp_planner.control.closed_loop import run_closed_loop
from hev_dp_planner.errors import GridError, InfeasibleError
from hev_dp_planner.plan.planning import plan_route


@pytest.fixture(scope='module')
def params():
    return load_vehicle_params()


@pytest.mark.parametrize('case, cost_g, km_per_l', [(1, 346.5, 23.70), (2, 341.6, 24.04)])
def test_paper_formulation_keeps_the_table_3_figures(params, case, cost_g, km_per_l):
    """NEDC (route I) with problem (38)-(39) as printed: the figures of the README's Table 3
    counterpart, as they were before the drivable formulation existed."""
    r = plan_route(params, get_cycle('nedc'), case, formulation='paper')
    assert r.total_cost_g == pytest.approx(cost_g, abs=0.05)
    assert r.km_per_l == pytest.approx(km_per_l, abs=0.005)
    assert r.mode_before is None            # one-dimensional state
    assert abs(r.soc[-1] - r.soc[0]) <= 0.005 + 1e-9


@pytest.fixture(scope='module')
def drivable(params):
    return plan_route(params, get_cycle('japan_10_15'), 2)


def test_drivable_is_the_default_and_has_the_mode_state(drivable):
    assert drivable.formulation == 'drivable'
    assert drivable.mode_before is not None
    # the discrete state of step k + 1 follows the control of step k
    stage_mode = drivable.mode[:-1]
    nxt = drivable.mode_before[1:]
    pr = drivable.problem
    # (power-split leads to the band of its engine speed: the engine-speed state)
    nxt_mode = pr.state_mode[nxt]
    assert np.all((nxt_mode == stage_mode) | ((stage_mode == Mode.PARALLEL) & (nxt == 3)))
    split = stage_mode == Mode.SPLIT
    assert split.any()
    band = [
        int(np.flatnonzero(pr.band_state == d)[0]) for d in nxt[split]]
    np.testing.assert_allclose(pr.band_speed_rad_s[band], drivable.omega_e_rad_s[:-1][split])


def test_drivable_engine_never_turns_for_free(drivable, params):
    """No power-split below idle (engine off is EV) and no fuelled torque in parallel below
    the firing speed: an engine that turns unfuelled is dragged (fuel cut, tau_e < 0)."""
    r = drivable
    idle = params.engine.idle_speed_rpm * np.pi / 30
    split = r.mode == Mode.SPLIT
    assert np.all(r.omega_e_rad_s[split] >= idle * (1 - 1e-9))
    par = r.mode == Mode.PARALLEL
    firing = r.problem.components.engine.firing_speed_rad_s
    assert np.all((r.omega_e_rad_s[par] >= firing) | (r.tau_e_nm[par] < 0.0))


def test_drivable_switches_less_than_paper(params, drivable):
    paper = plan_route(params, get_cycle('japan_10_15'), 2, formulation='paper')
    assert drivable.mode_switches < paper.mode_switches
    assert drivable.engine_starts <= paper.engine_starts


def test_switch_penalty_trades_switches_for_fuel(params):
    cycle = get_cycle('japan_10_15')
    free = plan_route(params, cycle, 2)
    penalised = plan_route(params, cycle, 2, switch_penalty_g=1.0)
    assert penalised.mode_switches < free.mode_switches
    assert penalised.total_fuel_g >= free.total_fuel_g - 1e-9


def test_friction_brake_makes_a_low_soc_feasible(params):
    """Forced regeneration made NEDC from SoC 0.012 infeasible (the braking at the end
    charges beyond the window, 'infeasible from step 1146'); braking with the friction brake
    alone is a control of the drivable formulation. From 0.0125: a start spun up at
    standstill draws 0.0022 of SoC before the engine charges, so from 0.012 the first one
    would take the battery below its floor of 0.01 (feasible from 0.01228)."""
    cycle = get_cycle('nedc')
    with pytest.raises(InfeasibleError, match='step 1146'):
        plan_route(params, cycle, 2, soc0=0.012, formulation='paper')
    with pytest.raises(InfeasibleError, match='step 1145'):
        plan_route(params, cycle, 2, soc0=0.0125, formulation='paper')
    r = plan_route(params, cycle, 2, soc0=0.0125)
    assert abs(r.soc[-1] - 0.0125) <= 0.005 + 1e-9


def _too_fast() -> DriveCycle:
    t = np.arange(0.0, 301.0)
    v = np.zeros_like(t)
    v[5:15] = np.linspace(0.0, 40.0, 10)          # 0 to 144 km/h in 9 s: beyond the vehicle
    v[15:40] = 40.0
    v[40:50] = np.linspace(40.0, 20.0, 10)
    v[50:280] = 20.0
    v[280:295] = np.linspace(20.0, 0.0, 15)
    return DriveCycle('too_fast', t, v)


def test_route_beyond_the_vehicle_error_names_the_steps(params):
    with pytest.raises(InfeasibleError, match=r'k = 5, 6, 7'):
        plan_route(params, _too_fast(), 2)
    with pytest.raises(GridError, match='infeasible'):
        plan_route(params, _too_fast(), 2, infeasible='maybe')


def test_route_beyond_the_vehicle_best_effort(params):
    r = plan_route(params, _too_fast(), 2, infeasible='best-effort')
    assert r.deficits and r.deficits[0].step == 5
    for d in r.deficits:
        assert 0.0 < d.achievable_speed_m_s < d.route_speed_m_s
        # the achievable route is what the plan drives
        assert r.problem.cycle.speed_m_s[d.step + 1] == pytest.approx(d.achievable_speed_m_s)
    # maximum tractive effort: a little more than the achievable end speed is not feasible
    d = r.deficits[0]
    v0 = float(r.problem.cycle.speed_m_s[d.step])
    assert not r.problem.step_feasible(v0, d.achievable_speed_m_s + 0.05)
    assert r.route is not None and r.route.speed_m_s[6] == pytest.approx(40.0 / 9 * 1)
    loop = run_closed_loop(r, cycle=r.route)
    assert loop.missed_commands == 0
    assert loop.deficit_steps >= len(r.deficits) - 2


def test_cli_formulation_and_infeasible(tmp_path, capsys, params):
    route = tmp_path / 'too_fast.csv'
    c = _too_fast()
    route.write_text('time_s,speed_mps\n' + ''.join(
        f'{t:g},{v:.6f}\n' for t, v in zip(c.time_s, c.speed_m_s)))
    assert hev_dp(['--cycle', str(route), '--quiet']) == 2
    assert 'k = 5' in capsys.readouterr().err
    out = tmp_path / 'plan.json'
    assert hev_dp(['--cycle', str(route), '--quiet', '--infeasible', 'best-effort',
                   '--json', str(out)]) == 0
    text = capsys.readouterr().out
    assert 'speed deficits' in text and 'k =     5' in text
    summary = json.loads(out.read_text())
    assert summary['formulation'] == 'drivable' and summary['deficit_steps'][0]['step'] == 5
    with pytest.raises(SystemExit) as exc:
        hev_dp(['--formulation', 'bogus'])
    assert exc.value.code == 2
