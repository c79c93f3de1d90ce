"""The plant's fast integrator (dopri5 on floats) against solve_ivp at tight tolerance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hev_sim_node.model.cycles import get_cycle
from hev_sim_node.model.demo import RuleController, run_rules
from hev_sim_node.model.dynamics import Mode
from hev_sim_node.model.params import load_vehicle_params
from hev_sim_node.plant.plant_core import PLANT_ATOL, PLANT_RTOL
from hev_sim_node.model.simulation import Command, PlantState, Powertrain

#: solve_ivp (RK45) at this tolerance is the reference
REF_RTOL = 1e-11
REF_ATOL = np.array([1e-10, 1e-12, 1e-14, 1e-12, 1e-6, 1e-6, 1e-6, 1e-6])


@pytest.fixture(scope='module')
def params():
    return load_vehicle_params()


@pytest.fixture(scope='module')
def nedc_errors(params):
    """NEDC driven by the rule controller on the reference; at every step the plant's
    integrator (its tolerances) starts from the reference state with the same command.
    Returns the largest speed difference at any sub-step and the sums over the route of
    the SoC and fuel differences at the step ends (what the errors add up to when none is
    amplified), signed and absolute, and the number of steps per mode."""
    pt = Powertrain(params)
    cycle = get_cycle('nedc', dt_s=1.0)
    ctl = RuleController()
    state = pt.initial_state(0.6)
    v_max = 0.0
    soc_abs = soc_signed = fuel_abs = fuel_signed = 0.0
    modes = {m: 0 for m in Mode}
    v = cycle.speed_m_s
    for k in range(v.size - 1):
        u = ctl.command(pt, state, float(v[k + 1]), k, 1.0)
        modes[u.mode] += 1
        ref = pt.step(state, u, 1.0, rtol=REF_RTOL, atol=REF_ATOL, n_out=10)
        new = pt.step(state, u, 1.0, rtol=PLANT_RTOL, atol=PLANT_ATOL, n_out=10,
                      method='dopri5')
        v_max = max(v_max, max(abs(a.v_m_s - b.v_m_s) for a, b in zip(ref.states, new.states)))
        d_soc, d_fuel = new.state.soc - ref.state.soc, new.state.fuel_g - ref.state.fuel_g
        soc_abs += abs(d_soc)
        soc_signed += d_soc
        fuel_abs += abs(d_fuel)
        fuel_signed += d_fuel
        assert new.state.mode == ref.state.mode
        state = ref.state
    return {'v_max': v_max, 'soc_abs': soc_abs, 'soc_signed': soc_signed,
            'fuel_abs': fuel_abs, 'fuel_signed': fuel_signed, 'modes': modes}


def test_nedc_speed_soc_fuel_within_bounds_of_the_reference(nedc_errors):
    e = nedc_errors
    assert all(n > 50 for n in e['modes'].values()), e['modes']
    assert e['v_max'] < 1e-4, e
    assert abs(e['soc_signed']) < 1e-7, e
    assert abs(e['fuel_signed']) < 1e-4, e


def test_energy_balance_closes_on_the_fast_path():
    r = run_rules('japan_10_15', method='dopri5')
    assert abs(r.energy_residual_rel) < 1e-6, r
    ref = run_rules('japan_10_15')             # solve_ivp at its default (looser) tolerance
    assert r.fuel_g == pytest.approx(ref.fuel_g, abs=1e-2)
    assert r.soc_final == pytest.approx(ref.soc_final, abs=1e-5)


def test_outputs_and_flows_match_the_reference_in_every_mode(params):
    pt = Powertrain(params)
    cases = [(PlantState(0.0, Mode.EV, 0.0, 5.0, 0.6, 0.0), Command(0, 0, 0.0, 0.0, 60.0, 0.0)),
             (PlantState(0.0, Mode.PARALLEL, pt.model.k * pt.model.g_rf * 25.0, 25.0, 0.6, 1.0),
              Command(1, 1, 80.0, 0.0, 20.0, 0.0)),
             (PlantState(0.0, Mode.SPLIT, 150.0, 12.0, 0.6, 1.0),
              Command(0, 1, 60.0, -15.0, 40.0, 0.0))]
    for state, u in cases:
        ref = pt.step(state, u, 1.0, rtol=REF_RTOL, atol=REF_ATOL, n_out=10)
        new = pt.step(state, u, 1.0, rtol=PLANT_RTOL, atol=PLANT_ATOL, n_out=10,
                      method='dopri5')
        assert len(new.states) == len(new.flows) == 10
        for a, b, fa, fb in zip(ref.states, new.states, ref.flows, new.flows):
            assert b.time_s == pytest.approx(a.time_s, abs=1e-12)
            # sub-step states come from the dense output (fourth order)
            assert b.v_m_s == pytest.approx(a.v_m_s, abs=1e-6)
            assert b.omega_e_rad_s == pytest.approx(a.omega_e_rad_s, abs=1e-4)
            assert b.soc == pytest.approx(a.soc, abs=1e-9)
            assert b.fuel_g == pytest.approx(a.fuel_g, abs=1e-7)
            assert fb.p_batt_w == pytest.approx(fa.p_batt_w, abs=0.1)
        assert new.state.soc == pytest.approx(ref.state.soc, abs=1e-10)
        assert new.state.fuel_g == pytest.approx(ref.state.fuel_g, abs=1e-8)
        np.testing.assert_allclose(new.energy_j, ref.energy_j, rtol=1e-6, atol=1e-3)


def test_events_speed_and_engine_reach_zero_and_stay(params):
    pt = Powertrain(params)
    # braking to standstill within the step: v reaches 0 and stays there
    state = PlantState(0.0, Mode.EV, 0.0, 1.0, 0.6, 0.0)
    u = Command(0, 0, 0.0, 0.0, -50.0, 2000.0)
    for method in ('solve_ivp', 'dopri5'):
        r = pt.step(state, u, 1.0, rtol=PLANT_RTOL, atol=PLANT_ATOL, n_out=10, method=method)
        assert all(s.v_m_s >= 0.0 for s in r.states)
        assert r.state.v_m_s == 0.0
    # power-split: MG1 brakes the engine to rest, which then stays at rest while MG1 drives
    state = PlantState(0.0, Mode.SPLIT, 60.0, 10.0, 0.6, 0.0)
    u = Command(0, 1, 0.0, -30.0, 10.0, 0.0)
    ref = pt.step(state, u, 1.0, rtol=REF_RTOL, atol=REF_ATOL, n_out=10)
    new = pt.step(state, u, 1.0, rtol=PLANT_RTOL, atol=PLANT_ATOL, n_out=10, method='dopri5')
    assert ref.state.omega_e_rad_s == 0.0 and new.state.omega_e_rad_s == 0.0
    assert new.state.v_m_s == pytest.approx(ref.state.v_m_s, abs=1e-7)
    assert new.state.soc == pytest.approx(ref.state.soc, abs=1e-8)
    # a step that starts at rest is integrated (the battery still feeds the machines)
    state = PlantState(0.0, Mode.SPLIT, 150.0, 0.0, 0.6, 0.0)
    u = Command(0, 1, 0.0, -40.0, 0.0, 500.0)
    for method in ('solve_ivp', 'dopri5'):
        r = pt.step(state, u, 1.0, rtol=PLANT_RTOL, atol=PLANT_ATOL, n_out=10, method=method)
        assert r.state.v_m_s == 0.0
        assert r.state.omega_e_rad_s < 150.0 - 1.0
        assert r.state.soc != 0.6


def test_the_result_has_no_history(params):
    """The same step from the same state gives the same floats, whatever ran before and
    however many outputs are asked for (a controller running the model predicts exactly)."""
    pt = Powertrain(params)
    state = PlantState(3.0, Mode.SPLIT, 150.0, 12.0, 0.6, 1.0)
    u = Command(0, 1, 60.0, -15.0, 40.0, 0.0)
    a = pt.step(state, u, 1.0, rtol=PLANT_RTOL, atol=PLANT_ATOL, n_out=10, method='dopri5')
    pt.step(state, Command(0, 0, 0.0, 0.0, 150.0, 0.0), 0.3, rtol=PLANT_RTOL, atol=PLANT_ATOL,
            method='dopri5')
    b = pt.step(state, u, 1.0, rtol=PLANT_RTOL, atol=PLANT_ATOL, n_out=1, method='dopri5')
    assert a.state == b.state


def test_unknown_method_is_named(params):
    pt = Powertrain(params)
    with pytest.raises(ValueError, match="method = 'euler'"):
        pt.step(pt.initial_state(0.6), Command(0, 0, 0.0, 0.0, 0.0, 0.0), 1.0, method='euler')
    assert math.isfinite(PLANT_RTOL)
