"""The plant ODE: closed forms, agreement with solve_ivp, limits, the demo end to end."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hev_sim_node.model.cycles import get_cycle
from hev_sim_node.model.demo import run_rules
from hev_sim_node.model.dynamics import Mode
from hev_sim_node.errors import BatteryPowerError
from hev_sim_node.model.params import load_vehicle_params
from hev_sim_node.model.simulation import Command, PlantState, Powertrain


@pytest.fixture(scope='module')
def params():
    return load_vehicle_params()


def test_constant_torque_ev_matches_closed_form(params):
    """No aero drag: M_Sigma dv/dt = A tau_m - F0 - c v has an exponential solution."""
    body = dataclasses.replace(params.body, drag_coefficient=0.0)
    p = dataclasses.replace(params, body=body)
    pt = Powertrain(p, power_limit=False)
    m = pt.model
    tau_m = 40.0
    a = p.driveline.eps2 * m.g_rf * p.driveline.efficiency_b_eta
    f0 = p.body.mass_kg * p.body.gravity_m_s2 * p.body.rolling_resistance_coefficient
    c = p.driveline.spin_loss_nm_per_m_s * p.driveline.g_f / p.body.tire_radius_m
    m_sigma = m.mass_sigma_kg()
    v_inf = (a * tau_m - f0) / c
    state = PlantState(0.0, Mode.EV, 0.0, 2.0, 0.6, 0.0)
    u = Command(0, 0, 0.0, 0.0, tau_m, 0.0)
    for _ in range(5):
        state = pt.step(state, u, 1.0, rtol=1e-10, atol=1e-12).state
    expected = v_inf + (2.0 - v_inf) * math.exp(-c * 5.0 / m_sigma)
    assert state.v_m_s == pytest.approx(expected, rel=1e-8)
    assert state.omega_e_rad_s == 0.0
    assert state.fuel_g == 0.0
    assert state.soc < 0.6


def test_power_split_step_matches_solve_ivp(params):
    pt = Powertrain(params)
    m = pt.model
    x0 = np.array([150.0, 12.0])
    tau = dict(tau_e=60.0, tau_g=-15.0, tau_m=40.0, tau_b=0.0)

    def f(_t, x):
        dwe, dv = m.accelerations(Mode.SPLIT, x[0], x[1], tau['tau_e'], tau['tau_g'],
                                  tau['tau_m'], tau['tau_b'])
        return [float(dwe), float(dv)]
    ref = solve_ivp(f, (0.0, 3.0), x0, rtol=1e-12, atol=1e-12, method='DOP853')
    state = PlantState(0.0, Mode.SPLIT, x0[0], x0[1], 0.6, 0.0)
    u = Command(0, 1, tau['tau_e'], tau['tau_g'], tau['tau_m'], tau['tau_b'])
    for _ in range(3):
        state = pt.step(state, u, 1.0, rtol=1e-10, atol=1e-12).state
    assert state.omega_e_rad_s == pytest.approx(ref.y[0, -1], rel=1e-7)
    assert state.v_m_s == pytest.approx(ref.y[1, -1], rel=1e-7)
    assert state.fuel_g > 0


def test_rhs_is_solve_ivp_compatible(params):
    pt = Powertrain(params)
    u = Command(1, 1, 80.0, 0.0, 20.0, 0.0)
    x0 = np.array([pt.model.k * pt.model.g_rf * 25.0, 25.0, 0.6, 0.0])
    sol = solve_ivp(pt.rhs, (0.0, 2.0), x0, args=(u,), rtol=1e-8)
    assert sol.success
    assert sol.y[3, -1] > 0            # fuel burnt
    # parallel mode: the engine speed stays on eq. (24)
    assert sol.y[0, -1] == pytest.approx(pt.model.k * pt.model.g_rf * sol.y[1, -1], rel=1e-6)


def test_speed_never_negative_under_braking(params):
    pt = Powertrain(params)
    state = PlantState(0.0, Mode.EV, 0.0, 1.0, 0.6, 0.0)
    u = Command(0, 0, 0.0, 0.0, -50.0, 2000.0)
    for _ in range(4):
        state = pt.step(state, u, 1.0).state
        assert state.v_m_s >= 0.0
    assert state.v_m_s == 0.0


def test_inverter_power_limit_and_strict_battery_error(params):
    pt = Powertrain(params)
    u = Command(0, 0, 0.0, 0.0, 207.0, 0.0)
    x = np.array([0.0, 8.0, 0.6, 0.0])
    f = pt.flows(x, u)
    assert f.p_batt_w <= params.battery.max_discharge_power_w + 1.0
    strict = Powertrain(params, power_limit=False)
    with pytest.raises(BatteryPowerError, match='U_o'):
        strict.rhs(0.0, x, u)


def test_power_limit_does_not_jump_when_the_vehicle_leaves_rest(params):
    """An engine spun up by MG1 at standstill beyond the battery's 12 kW: MG2, which holds
    the ring against PG1's reaction, is scaled with MG1 whether the vehicle stands (MG2 at 0
    rad/s) or has just started to roll. Before, it was scaled only once moving: at rest it
    pushed the vehicle forward, rolling it pulled it back, and the step chattered on v = 0
    until both integrators gave up (seen at UDDS launches under the DP's commands)."""
    pt = Powertrain(params)
    u = Command(0, 1, 0.0, 85.0, 11.41, 0.0)           # the planner's spin-up command
    for w_e in (100.3, 101.0):
        at_rest = pt.power_limited(np.array([w_e, 0.0, 0.57, 0.0]), u)
        rolling = pt.power_limited(np.array([w_e, 1e-9, 0.57, 0.0]), u)
        assert at_rest.tau_g_nm < 85.0                                  # the limit binds
        assert at_rest.tau_m_nm == pytest.approx(rolling.tau_m_nm, rel=1e-6)
        assert at_rest.tau_g_nm == pytest.approx(rolling.tau_g_nm, rel=1e-6)
        # held at rest: no push forward that rolling would turn around
        assert pt.flows(np.array([w_e, 0.0, 0.57, 0.0]), u).dv_m_s2 == 0.0
    state = PlantState(0.0, Mode.SPLIT, 0.0, 0.0, 0.5737, 0.0)
    ref = pt.step(state, u, 1.0, rtol=1e-10, atol=1e-12)
    fast = pt.step(state, u, 1.0, rtol=1e-8, atol=np.array([1e-4, 1e-7, 1e-11, 1e-8,
                                                            1e-2, 1e-2, 1e-2, 1e-2]),
                   method='dopri5')
    assert ref.state.v_m_s == 0.0 and ref.state.omega_e_rad_s > 115.0
    assert fast.state.omega_e_rad_s == pytest.approx(ref.state.omega_e_rad_s, abs=1e-3)
    assert fast.state.soc == pytest.approx(ref.state.soc, abs=1e-8)


def test_demo_drives_all_modes_with_energy_balance():
    """The rule controller on NEDC, whose extra-urban part is fast enough for parallel mode
    (above 27 m/s; Japan 10-15 never is): EV, power-split and parallel each for more than 10
    steps, the energy balance closed, the route followed (measured: 621 EV, 66 parallel and
    493 power-split steps, 10.94 km, speed error 0.30 m/s RMS, residual 1e-9)."""
    r = run_rules('nedc')
    assert all(r.mode_counts[m] > 10 for m in ('ev', 'parallel', 'split')), r.mode_counts
    assert abs(r.energy_residual_rel) < 1e-6, r
    assert r.fuel_g > 0
    cycle = get_cycle('nedc')
    want_km = float(np.trapezoid(cycle.speed_m_s, cycle.time_s)) / 1000.0
    assert r.distance_km == pytest.approx(want_km, rel=0.03)
    assert r.speed_rms_error_m_s < 0.5, r


