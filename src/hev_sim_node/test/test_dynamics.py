"""Mode dynamics: energy balance, torque split, demand-torque inversion, mode switches."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hev_sim_node.model.dynamics import BaselineModel, Mode, PowertrainModel, mode_from_clutches
from hev_sim_node.errors import ModeError
from hev_sim_node.model.params import load_vehicle_params

RNG = np.random.default_rng(20261213)


@pytest.fixture(scope='module')
def params():
    return load_vehicle_params()


@pytest.fixture(scope='module')
def lossless(params):
    """B_eta = 1 and A_eta = 0, the conditions of model-notes check 1."""
    d = dataclasses.replace(params.driveline, efficiency_b_eta=1.0, spin_loss_nm_per_m_s=0.0)
    return dataclasses.replace(params, driveline=d)


def _random_state(n: int):
    return dict(
        omega_e=RNG.uniform(0.0, 500.0, n), v=RNG.uniform(0.1, 40.0, n),
        tau_e=RNG.uniform(0.0, 150.0, n), tau_g=RNG.uniform(-60.0, 60.0, n),
        tau_m=RNG.uniform(-200.0, 200.0, n), tau_b=RNG.uniform(0.0, 800.0, n))


def _power_residual(model: PowertrainModel, mode: Mode, s: dict) -> np.ndarray:
    """(dKE/dt - input power) / scale for random states and torques."""
    p = model.params
    d = p.driveline
    dwe, dv = model.accelerations(mode, s['omega_e'], s['v'], s['tau_e'], s['tau_g'],
                                  s['tau_m'], s['tau_b'])
    w = model.speeds(mode, s['omega_e'], s['v'])
    wd = model.speeds(mode, dwe, dv)          # speeds are linear in (omega_e, v)
    dke = (p.body.mass_kg * s['v'] * dv
           + d.inertia_engine_kg_m2 * w.omega_e_rad_s * wd.omega_e_rad_s
           + d.inertia_generator_kg_m2 * w.omega_g_rad_s * wd.omega_g_rad_s
           + d.inertia_ring1_kg_m2 * w.omega_r1_rad_s * wd.omega_r1_rad_s
           + d.inertia_ring2_kg_m2 * w.omega_r2_rad_s * wd.omega_r2_rad_s
           + d.inertia_motor_kg_m2 * w.omega_m_rad_s * wd.omega_m_rad_s
           + d.inertia_differential_kg_m2 * w.omega_t_rad_s * wd.omega_t_rad_s)
    power = (s['tau_e'] * w.omega_e_rad_s + s['tau_g'] * w.omega_g_rad_s
             + s['tau_m'] * w.omega_m_rad_s - model.road_load_n(s['v']) * s['v']
             - s['tau_b'] * w.omega_wheel_rad_s)
    scale = (np.abs(s['tau_e'] * w.omega_e_rad_s) + np.abs(s['tau_g'] * w.omega_g_rad_s)
             + np.abs(s['tau_m'] * w.omega_m_rad_s) + np.abs(s['tau_b'] * w.omega_wheel_rad_s)
             + np.abs(model.road_load_n(s['v']) * s['v']))
    return (dke - power) / scale


@pytest.mark.parametrize('mode', list(Mode))
def test_energy_balance_consistent(lossless, mode):
    model = PowertrainModel(lossless)
    residual = _power_residual(model, mode, _random_state(2000))
    worst = np.max(np.abs(residual))
    assert worst < 1e-9, f'{mode.name}: max residual {worst:.3g}'


@pytest.mark.parametrize('mode', [Mode.PARALLEL, Mode.SPLIT])
def test_energy_balance_fails_with_paper_coefficients(lossless, mode):
    model = PowertrainModel(lossless, coefficients='paper')
    residual = _power_residual(model, mode, _random_state(2000))
    worst = np.max(np.abs(residual))
    assert worst > 1e-3, f'{mode.name}: paper coefficients unexpectedly balance ({worst:.3g})'


def test_steady_split_torque_split(params):
    """In steady power-split the generator reacts -tau_e/(1+eps1); the ring gets k tau_e."""
    model = PowertrainModel(params)
    e1 = params.driveline.eps1
    tau_e = np.linspace(10.0, 150.0, 15)
    dem = model.demand_torques(Mode.SPLIT, 15.0, 0.0, tau_e_nm=tau_e, omega_e_rad_s=200.0,
                               domega_ed_rad_s2=0.0)
    np.testing.assert_allclose(dem.tau_g_nm, -tau_e / (1 + e1), rtol=1e-12)
    # ring torque from PG1 = the motor torque it saves: eps2 * (tau_m(0) - tau_m(tau_e))
    base = model.demand_torques(Mode.SPLIT, 15.0, 0.0, tau_e_nm=0.0, omega_e_rad_s=200.0)
    ring = params.driveline.eps2 * (base.tau_m_nm - dem.tau_m_nm)
    np.testing.assert_allclose(ring, e1 / (1 + e1) * tau_e, rtol=1e-12)


@pytest.mark.parametrize('coefficients', ['consistent', 'paper'])
@pytest.mark.parametrize('mode', list(Mode))
def test_demand_torques_reproduce_accelerations(params, mode, coefficients):
    model = PowertrainModel(params, coefficients=coefficients)
    n = 500
    v = RNG.uniform(0.5, 35.0, n)
    dv = RNG.uniform(-1.5, 1.5, n)
    tau_e = RNG.uniform(0.0, 120.0, n)
    w_e = RNG.uniform(100.0, 500.0, n)
    dwe = RNG.uniform(-50.0, 50.0, n)
    dem = model.demand_torques(mode, v, dv, tau_e_nm=tau_e, omega_e_rad_s=w_e,
                               domega_ed_rad_s2=dwe)
    ok = dem.feasible
    assert ok.mean() > 0.5
    got_dwe, got_dv = model.accelerations(mode, w_e, v, tau_e, dem.tau_g_nm, dem.tau_m_nm,
                                          dem.tau_b_nm)
    np.testing.assert_allclose(got_dv[ok], dv[ok], rtol=1e-9, atol=1e-9 * np.abs(dv).max())
    if mode == Mode.SPLIT:
        np.testing.assert_allclose(got_dwe[ok], dwe[ok], rtol=1e-9, atol=1e-9 * 50)
    assert np.all(dem.tau_b_nm >= 0)


def test_brake_takes_what_regeneration_cannot(params):
    model = PowertrainModel(params)
    # hard stop from 20 m/s: more than MG2 can regenerate
    dem = model.demand_torques(Mode.EV, 20.0, -6.0)
    assert dem.tau_b_nm > 0
    lim = params.motor.max_torque_at(params.driveline.eps2 * model.g_rf * 20.0)
    assert dem.tau_m_nm == pytest.approx(-lim)
    # a charge-power limit moves more of the braking to the friction brake
    limited = model.demand_torques(Mode.EV, 20.0, -1.0, charge_limit_w=5000.0)
    free = model.demand_torques(Mode.EV, 20.0, -1.0)
    assert limited.tau_b_nm > free.tau_b_nm
    w_m = params.driveline.eps2 * model.g_rf * 20.0
    assert limited.tau_m_nm * w_m >= -5000.0 - 1e-6


def test_driveline_never_creates_energy(params):
    model = PowertrainModel(params)
    assert params.driveline.efficiency_b_eta < 1
    v = RNG.uniform(0.0, 40.0, 5000)
    tau_pera = RNG.uniform(-300.0, 300.0, 5000)
    loss = model.driveline_loss_w(v, tau_pera)
    assert np.all(loss >= -1e-9), f'min loss {loss.min():.3g} W'
    # the paper's single linear fit creates energy in regeneration
    paper = PowertrainModel(params, coefficients='paper').driveline_loss_w(v, tau_pera)
    assert paper[tau_pera < -1].min() < 0


def test_mode_switch_plastic_engagement(params):
    model = PowertrainModel(params)
    v = 20.0
    ke_ev = float(model.kinetic_energy_j(Mode.EV, 0.0, v))
    sw = model.switch_mode(Mode.EV, Mode.PARALLEL, 0.0, v)
    ke_par = float(model.kinetic_energy_j(Mode.PARALLEL, 0.0, sw.v_m_s))
    assert sw.v_m_s < v
    assert sw.energy_loss_j > 0
    assert ke_ev - sw.energy_loss_j == pytest.approx(ke_par, rel=1e-12)
    assert sw.omega_e_rad_s == pytest.approx(model.k * model.g_rf * sw.v_m_s)
    # releasing a constraint keeps every speed and loses nothing
    rel = model.switch_mode(Mode.PARALLEL, Mode.SPLIT, 0.0, v)
    assert rel.v_m_s == pytest.approx(v, rel=1e-12)
    assert rel.omega_e_rad_s == pytest.approx(model.k * model.g_rf * v, rel=1e-12)
    assert rel.energy_loss_j == pytest.approx(0.0, abs=1e-6)
    # split -> parallel with a speed mismatch loses energy, never negative
    for w_e in (0.0, 50.0, 300.0, 600.0):
        sw = model.switch_mode(Mode.SPLIT, Mode.PARALLEL, w_e, v)
        before = float(model.kinetic_energy_j(Mode.SPLIT, w_e, v))
        after = float(model.kinetic_energy_j(Mode.PARALLEL, 0.0, sw.v_m_s))
        assert sw.energy_loss_j >= 0
        assert before - sw.energy_loss_j == pytest.approx(after, rel=1e-12)
    # entering EV keeps the vehicle speed; the engine's energy is reported lost
    sw = model.switch_mode(Mode.SPLIT, Mode.EV, 300.0, v)
    assert sw.v_m_s == pytest.approx(v, rel=1e-12)
    assert sw.omega_e_rad_s == 0.0
    assert sw.energy_loss_j > 0


def test_mode_from_clutches():
    assert mode_from_clutches(0, 0) == Mode.EV
    assert mode_from_clutches(1, 1) == Mode.PARALLEL
    assert mode_from_clutches(0, 1) == Mode.SPLIT
    with pytest.raises(ModeError, match=r'\(1, 0\)'):
        mode_from_clutches(1, 0)


def test_baseline_ignores_rotating_inertia(params):
    """The 1-D model's demand torque depends on v and dv only, not on the mode's inertia."""
    base = BaselineModel(params)
    exact = PowertrainModel(params)
    ev_b = base.demand_torques(Mode.EV, 10.0, 1.0)
    ev_x = exact.demand_torques(Mode.EV, 10.0, 1.0)
    par_b = base.demand_torques(Mode.PARALLEL, 10.0, 1.0, tau_e_nm=0.0)
    assert ev_b.tau_drive_nm == pytest.approx(par_b.tau_drive_nm)
    assert ev_x.tau_m_nm > ev_b.tau_m_nm          # rotating inertia costs torque



def test_energy_balance_engine_held_in_split(lossless):
    """Power-split with the engine at rest: MG1 drives through PG1, energy still balances."""
    model = PowertrainModel(lossless)
    s = _random_state(2000)
    s['omega_e'] = np.zeros(2000)
    s['tau_e'] = np.zeros(2000)
    dv = model.split_engine_held_accel(s['v'], s['tau_g'], s['tau_m'], s['tau_b'])
    p, d = lossless, lossless.driveline
    w = model.speeds(Mode.SPLIT, 0.0, s['v'])
    wd = model.speeds(Mode.SPLIT, 0.0, dv)
    dke = (p.body.mass_kg * s['v'] * dv
           + d.inertia_generator_kg_m2 * w.omega_g_rad_s * wd.omega_g_rad_s
           + d.inertia_ring1_kg_m2 * w.omega_r1_rad_s * wd.omega_r1_rad_s
           + d.inertia_ring2_kg_m2 * w.omega_r2_rad_s * wd.omega_r2_rad_s
           + d.inertia_motor_kg_m2 * w.omega_m_rad_s * wd.omega_m_rad_s
           + d.inertia_differential_kg_m2 * w.omega_t_rad_s * wd.omega_t_rad_s)
    power = (s['tau_g'] * w.omega_g_rad_s + s['tau_m'] * w.omega_m_rad_s
             - model.road_load_n(s['v']) * s['v'] - s['tau_b'] * w.omega_wheel_rad_s)
    scale = np.abs(s['tau_g'] * w.omega_g_rad_s) + np.abs(s['tau_m'] * w.omega_m_rad_s) \
        + np.abs(s['tau_b'] * w.omega_wheel_rad_s)
    assert np.max(np.abs(dke - power) / scale) < 1e-9


def test_machine_speeds_have_one_function_each():
    """MG2's eq. (15) and MG1's eq. (16) are model functions (the DP, the planner, the plots and
    the demo call them): they agree with speeds(), and no module writes them out again."""
    import re
    from pathlib import Path

    model = PowertrainModel(load_vehicle_params())
    v = np.linspace(0.0, 40.0, 81)
    w_e = np.linspace(0.0, 500.0, 81)
    s = model.speeds(Mode.SPLIT, w_e, v)
    assert np.allclose(model.motor_speed_rad_s(v), s.omega_m_rad_s, rtol=1e-14, atol=1e-12)
    assert np.allclose(model.generator_speed_rad_s(w_e, v), s.omega_g_rad_s, rtol=1e-14,
                       atol=1e-9)
    src = Path(__file__).resolve().parents[2]
    copy = re.compile(r'\beps[12]\s*\*\s*[\w.]*g_rf\b')
    found = [f'{p.relative_to(src)}:{i}' for p in sorted(src.rglob('*.py')) if '/test/' not in
             str(p) for i, line in enumerate(p.read_text().splitlines(), 1) if copy.search(line)]
    assert all(f.startswith('hev_sim_node/hev_sim_node/model/dynamics.py:') for f in found), found
    assert len(found) == 2, found                          # the two functions themselves


def test_parallel_engine_speed_is_computed_once():
    """k G_rf v, the engine speed in parallel mode, has one function in the model; the plant,
    the DP, the planner, the switching and the demo call it. It agrees with speeds() and with
    the plant's state after a parallel step, and no module writes the product out again."""
    import re
    from pathlib import Path

    from hev_sim_node.model.simulation import Command, Powertrain

    params = load_vehicle_params()
    model = PowertrainModel(params)
    v = np.linspace(0.0, 40.0, 81)
    assert np.allclose(model.parallel_engine_speed_rad_s(v),
                       model.speeds(Mode.PARALLEL, 0.0, v).omega_e_rad_s, rtol=1e-15, atol=0)
    assert model.parallel_engine_speed_rad_s(10.0) == pytest.approx(
        model.k * params.g_rf_per_m * 10.0, rel=1e-15)
    pt = Powertrain(params)
    state = pt.initial_state(0.6)
    ev = Command(0, 0, 0.0, 0.0, 120.0, 0.0)
    for _ in range(8):
        state = pt.step(state, ev, 1.0).state               # EV up to a speed
    par = pt.step(state, Command(1, 1, 60.0, 0.0, 60.0, 0.0), 1.0).state
    assert par.mode == Mode.PARALLEL
    assert par.omega_e_rad_s == pytest.approx(model.parallel_engine_speed_rad_s(par.v_m_s),
                                              rel=1e-12)
    src = Path(__file__).resolve().parents[2]                # src/
    copy = re.compile(r'\bk\s*\*\s*[\w.]*g_rf\s*\*')
    found = [f'{p.relative_to(src)}:{i}' for p in sorted(src.rglob('*.py')) if '/test/' not in
             str(p) for i, line in enumerate(p.read_text().splitlines(), 1) if copy.search(line)
             and 'def parallel_engine_speed_rad_s' not in line]
    dynamics_py = 'hev_sim_node/hev_sim_node/model/dynamics.py:'
    assert found == [dynamics_py + str(_line_of_the_function())], \
        f'k * g_rf * v written out again: {found}; call model.parallel_engine_speed_rad_s(v)'


def _line_of_the_function() -> int:
    import inspect

    lines, start = inspect.getsourcelines(PowertrainModel.parallel_engine_speed_rad_s)
    return start + next(i for i, x in enumerate(lines) if 'return self.k * self.g_rf' in x)


@pytest.mark.parametrize('coefficients', ['consistent', 'paper'])
@pytest.mark.parametrize('mode', list(Mode))
def test_scalar_twins_equal_the_array_functions_to_the_bit(params, mode, coefficients):
    """The plant's right-hand side calls the float versions (issue 12): the same operations
    as speeds(), accelerations(moving=True), road_load_n() and driveline_loss_from_motion_w(),
    so the same floats, in traction and in regeneration, moving and at rest."""
    model = PowertrainModel(params, coefficients)
    s = _random_state(400)
    s['v'][:40] = 0.0
    s['tau_m'][40:120] *= -1.0
    s['tau_b'][120:200] = 0.0
    dv = RNG.uniform(-4.0, 3.0, 400)
    for i in range(400):
        w_e, v = float(s['omega_e'][i]), float(s['v'][i])
        taus = [float(s[k][i]) for k in ('tau_e', 'tau_g', 'tau_m', 'tau_b')]
        want = model.accelerations(mode, w_e, v, *taus, moving=True)
        assert model.accelerations_scalar(mode, w_e, v, *taus) == (float(want[0]),
                                                                   float(want[1]))
        sp = model.speeds(mode, w_e, v)
        assert model.machine_speeds_scalar(mode, w_e, v) == (float(sp.omega_g_rad_s),
                                                             float(sp.omega_m_rad_s))
        a, tau_b = float(dv[i]), taus[3]
        assert model.road_and_driveline_scalar(v, a, tau_b) == (
            float(model.road_load_n(v, v > 0.0)) * v,
            float(model.driveline_loss_from_motion_w(v, a, tau_b, v > 0.0)))
