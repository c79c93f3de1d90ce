"""The limited demand (speeds, demand torques (30)-(32), machine limits, brake share) is one
function of the model: its float and array paths agree to the bit, it is the inversion
limited to the machines, and the demo's rule controller commands what it gives (the planner
core's and the DP problem's agreement with it is tested in hev_dp_planner's
test_limited_demand)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from hev_sim_node.model import LimitedDemand, limited_demand, machine_speeds_rad_s
from hev_sim_node.model.battery import battery_power_w
from hev_sim_node.model.cycles import get_cycle
from hev_sim_node.model.demo import RuleController
from hev_sim_node.model.dynamics import BaselineModel, Mode, PowertrainModel
from hev_sim_node.model.limited_demand import LIMIT_TOLERANCE_NM
from hev_sim_node.model.params import RPM_TO_RAD_S, load_vehicle_params
from hev_sim_node.model.simulation import Powertrain


@pytest.fixture(scope='module')
def params():
    return load_vehicle_params()


@pytest.fixture(scope='module', params=['exact', 'paper', 'baseline'])
def model(request, params):
    if request.param == 'baseline':
        return BaselineModel(params)
    return PowertrainModel(params, 'consistent' if request.param == 'exact' else 'paper')


# a grid wide enough to reach every limit: MG2 beyond its torque in hard traction, the
# charge limit and the brake in braking, MG1 beyond its torque at high engine torque
V = np.array([0.0, 0.5, 6.0, 14.0, 24.0, 33.0])
A = np.array([-3.0, -0.7, 0.0, 0.4, 1.5, 3.5])
TAU_E = np.array([-8.0, 0.0, 40.0, 110.0, 160.0])
W_E = np.array([0.0, 90.0, 160.0, 260.0, 420.0])
DWE = np.array([-150.0, 0.0, 60.0, 300.0])
FIELDS = ('omega_e_rad_s', 'omega_g_rad_s', 'omega_m_rad_s', 'tau_e_nm', 'tau_g_nm',
          'tau_m_nm', 'tau_b_nm', 'motor_limit_nm', 'generator_limit_nm',
          'motor_beyond_limit', 'generator_beyond_limit', 'engine_limited')


def _grid(mode):
    if mode == Mode.EV:
        return [(v, a, 0.0, 0.0, 0.0) for v, a in itertools.product(V, A)]
    if mode == Mode.PARALLEL:
        return [(v, a, t, 0.0, 0.0) for v, a, t in itertools.product(V, A, TAU_E)]
    return list(itertools.product(V, A, TAU_E, W_E, DWE))


@pytest.mark.parametrize('charge', [None, 0.0, 20e3])
@pytest.mark.parametrize('mode', list(Mode))
def test_float_path_equals_array_path_to_the_bit(model, mode, charge):
    pts = np.array(_grid(mode), dtype=float)
    v, a, tau_e, w_e, dwe = pts.T
    moving = (v > 0) | (a > 0)
    arr = limited_demand(model, mode, v, a, tau_e_nm=tau_e, omega_e_rad_s=w_e,
                         domega_e_rad_s2=dwe, moving=moving, charge_limit_w=charge,
                         engine_within_generator=True)
    for i, (vi, ai, ti, wi, di) in enumerate(pts):
        one = limited_demand(model, mode, float(vi), float(ai), tau_e_nm=float(ti),
                             omega_e_rad_s=float(wi), domega_e_rad_s2=float(di),
                             moving=bool(moving[i]), charge_limit_w=charge,
                             engine_within_generator=True)
        for f in FIELDS:
            got = getattr(one, f)
            assert isinstance(got, (float, bool)), (f, type(got))
            want = np.broadcast_to(getattr(arr, f), v.shape)[i]
            assert got == want, (mode, f, pts[i], got, want)


@pytest.mark.parametrize('mode', list(Mode))
def test_it_is_the_inversion_limited_to_the_machines(model, params, mode):
    """The demand torques of the model, clipped to the torque limits at the speeds of eqs.
    (15)-(16); the flags say where the demand went beyond them; the brake never pulls."""
    pts = np.array(_grid(mode), dtype=float)
    v, a, tau_e, w_e, dwe = pts.T
    charge = params.battery.max_charge_power_w
    ld = limited_demand(model, mode, v, a, tau_e_nm=tau_e, omega_e_rad_s=w_e,
                        domega_e_rad_s2=dwe, charge_limit_w=charge)
    assert isinstance(ld, LimitedDemand) and ld.mode == mode
    dem = model.demand_torques(mode, v, a, tau_e_nm=tau_e, omega_e_rad_s=w_e,
                               domega_ed_rad_s2=dwe, charge_limit_w=charge)
    exact = PowertrainModel(params)
    s = exact.speeds(mode, w_e, v)
    np.testing.assert_allclose(ld.omega_m_rad_s, s.omega_m_rad_s, rtol=1e-14)
    np.testing.assert_allclose(ld.omega_g_rad_s, s.omega_g_rad_s, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(np.broadcast_to(ld.omega_e_rad_s, v.shape), s.omega_e_rad_s,
                               rtol=1e-14)
    m_lim = params.motor.max_torque_at(s.omega_m_rad_s)
    np.testing.assert_allclose(ld.motor_limit_nm, m_lim, rtol=1e-14)
    np.testing.assert_array_equal(ld.tau_m_nm, np.clip(dem.tau_m_nm, -ld.motor_limit_nm,
                                                        ld.motor_limit_nm))
    np.testing.assert_array_equal(ld.motor_beyond_limit,
                                  dem.tau_m_nm > ld.motor_limit_nm + LIMIT_TOLERANCE_NM)
    np.testing.assert_array_equal(ld.tau_b_nm, dem.tau_b_nm)
    assert (np.asarray(ld.tau_b_nm) >= 0.0).all()
    if mode == Mode.SPLIT:
        g_lim = params.generator.max_torque_at(s.omega_g_rad_s)
        np.testing.assert_allclose(ld.generator_limit_nm, g_lim, rtol=1e-14)
        np.testing.assert_array_equal(ld.tau_g_nm, np.clip(dem.tau_g_nm, -ld.generator_limit_nm,
                                                            ld.generator_limit_nm))
        beyond = np.abs(dem.tau_g_nm) > ld.generator_limit_nm + LIMIT_TOLERANCE_NM
        np.testing.assert_array_equal(ld.generator_beyond_limit, beyond)
        assert beyond.any() and not beyond.all()
    else:
        assert not np.any(ld.tau_g_nm) and not np.any(ld.generator_beyond_limit)
    np.testing.assert_array_equal(ld.within_limits,
                                  ~(ld.motor_beyond_limit | ld.generator_beyond_limit))
    if mode != Mode.EV:
        assert np.any(ld.motor_beyond_limit) and not np.all(ld.motor_beyond_limit)


def test_engine_within_generator_lowers_only_what_mg1_cannot_react(model, params):
    """Where MG1 cannot hold a positive engine torque at its speed, the engine torque drops
    to the largest MG1 can react (tau_g at -limit); elsewhere nothing changes."""
    pts = np.array(_grid(Mode.SPLIT), dtype=float)
    v, a, tau_e, w_e, dwe = pts.T
    kw = dict(tau_e_nm=tau_e, omega_e_rad_s=w_e, domega_e_rad_s2=dwe)
    free = limited_demand(model, Mode.SPLIT, v, a, **kw)
    held = limited_demand(model, Mode.SPLIT, v, a, engine_within_generator=True, **kw)
    short = (tau_e > 0.0) & (free.demand.tau_g_nm < -free.generator_limit_nm)
    assert short.any()
    np.testing.assert_array_equal(held.engine_limited, short)
    for f in FIELDS[3:-1]:
        np.testing.assert_array_equal(np.broadcast_to(getattr(held, f), v.shape)[~short],
                                      np.broadcast_to(getattr(free, f), v.shape)[~short])
    assert (held.tau_e_nm[short] >= 0.0).all()
    if isinstance(model, PowertrainModel):
        # the exact first row of eq. (32): lower, and MG1 at its limit unless the engine
        # torque had to go to 0 (the baseline has no a12 dv/dt in its MG1 torque, so the
        # exact row can give it more than it asked for at high acceleration)
        assert (held.tau_e_nm[short] < tau_e[short]).all()
        lowered = short & (held.tau_e_nm > 0.0)
        np.testing.assert_allclose(held.tau_g_nm[lowered], -held.generator_limit_nm[lowered],
                                   rtol=1e-9)


@pytest.mark.parametrize('mode', list(Mode))
def test_machine_speeds_on_a_trajectory_of_modes(params, mode):
    exact = PowertrainModel(params)
    v = np.linspace(0.0, 30.0, 7)
    w_e = np.linspace(0.0, 300.0, 7)
    modes = np.array([Mode.EV, Mode.SPLIT, Mode.PARALLEL, Mode.SPLIT, Mode.EV, Mode.PARALLEL,
                      Mode.SPLIT], dtype=np.int8)
    traj = machine_speeds_rad_s(exact, modes, w_e, v)
    one = machine_speeds_rad_s(exact, mode, w_e, v)
    sel = modes == mode
    for t, o in zip(traj, one):
        np.testing.assert_array_equal(np.asarray(t)[sel], np.broadcast_to(o, v.shape)[sel])
    ld = limited_demand(exact, mode, v, 0.0 * v, omega_e_rad_s=w_e)
    for o, f in zip(one, FIELDS[:3]):
        np.testing.assert_array_equal(np.broadcast_to(o, v.shape),
                                      np.broadcast_to(getattr(ld, f), v.shape))


def test_demo_rule_controller_commands_the_limited_demand(params):
    """On NEDC (all three modes), every command of the rule controller has the limited
    demand's brake, and its machine torques wherever its own battery limits (MG1 motoring
    within half the discharge limit, MG2 within the rest) do not bind (measured: 1091 of
    the 1180 steps)."""
    pt = Powertrain(params)
    ctl = RuleController()
    cycle = get_cycle('nedc', dt_s=1.0)
    state = pt.initial_state(0.6)
    idle = params.engine.idle_speed_rpm * RPM_TO_RAD_S
    c = pt.components
    exact_steps = 0
    for k in range(cycle.speed_m_s.size - 1):
        v_next = float(cycle.speed_m_s[k + 1])
        u = ctl.command(pt, state, v_next, k, 1.0)
        v, a = state.v_m_s, v_next - state.v_m_s
        w_e, dwe = 0.0, 0.0
        if u.mode == Mode.PARALLEL:
            w_e = pt.model.parallel_engine_speed_rad_s(v)
        elif u.mode == Mode.SPLIT:
            w_e = state.omega_e_rad_s if state.mode == Mode.SPLIT else 0.0
            dwe = float(np.clip(ctl.split_omega_e_rpm * RPM_TO_RAD_S - w_e,
                                -ctl.max_domega_e_rad_s2, ctl.max_domega_e_rad_s2))
        assert u.tau_e_nm == 0.0 or w_e >= idle
        ld = limited_demand(pt.model, u.mode, v, a, tau_e_nm=u.tau_e_nm, omega_e_rad_s=w_e,
                            domega_e_rad_s2=dwe,
                            charge_limit_w=params.battery.max_charge_power_w)
        assert u.tau_b_nm == ld.tau_b_nm, k
        limit = float(pt.battery.power_limits_w(state.soc)[0])
        w_g, w_m = ld.omega_g_rad_s, ld.omega_m_rad_s
        mg1_motoring = ld.tau_g_nm * w_g > 0.0 and \
            abs(ld.tau_g_nm * w_g) + float(c.generator.loss_w(abs(ld.tau_g_nm), abs(w_g))) \
            > 0.5 * limit
        p_b = float(battery_power_w(ld.tau_m_nm, w_m, ld.tau_g_nm, w_g, c.motor, c.generator))
        if not mg1_motoring and p_b <= limit:
            assert (u.tau_m_nm, u.tau_g_nm) == (ld.tau_m_nm, ld.tau_g_nm), k
            exact_steps += 1
        else:   # the controller's battery limits only lower the machines' torques
            assert abs(u.tau_g_nm) <= abs(ld.tau_g_nm) and u.tau_m_nm <= ld.tau_m_nm, k
        state = pt.step(state, u, 1.0, method='dopri5').state
    assert exact_steps > 0.9 * (cycle.speed_m_s.size - 1)
