"""The drivable DP's engine-speed state (issue 10): the price of a change of engine speed in
power-split against the plant, the bands as discrete states, and the closed loop it buys."""

from __future__ import annotations

import numpy as np
import pytest

from hev_sim_node.model.cycles import get_cycle
from hev_sim_node.model.dynamics import Mode
from hev_sim_node.model.params import load_vehicle_params
from hev_sim_node.model.simulation import Command, PlantState, Powertrain
from hev_sim_node.model.switching import SwitchCosts

from hev_dp_planner.control.closed_loop import run_closed_loop
from hev_dp_planner.errors import GridError
from hev_dp_planner.plan.planning import plan_route
from hev_dp_planner.plan.problem import CASES, HevDpProblem

DT = 1.0


@pytest.fixture(scope='module')
def plant() -> Powertrain:
    return Powertrain(load_vehicle_params())


def _split_step(plant: Powertrain, v: float, w0: float, w1: float, tau_e: float
                ) -> tuple[float, float, PlantState]:
    """Battery energy (J) and fuel (g) of one power-split step at constant vehicle speed
    that takes the engine from ``w0`` to ``w1`` at engine torque ``tau_e``, commanded as the
    planner does: the demand torques (32) with d omega_e/dt = (w1 - w0) / dt."""
    dem = plant.model.demand_torques(Mode.SPLIT, v, 0.0, tau_e_nm=tau_e, omega_e_rad_s=w0,
                                     domega_ed_rad_s2=(w1 - w0) / DT, moving=True)
    u = Command(0, 1, tau_e, float(dem.tau_g_nm), float(dem.tau_m_nm), float(dem.tau_b_nm))
    state = PlantState(0.0, Mode.SPLIT, w0, v, 0.6, 0.0)
    res = plant.step(state, u, DT, n_out=100)
    return float(np.mean([f.p_batt_w for f in res.flows]) * DT), res.state.fuel_g, res.state


@pytest.mark.parametrize('v, w0, w1, tau_e', [
    (15.0, 150.0, 200.0, 80.0),      # speed-up
    (15.0, 200.0, 150.0, 20.0),      # slow-down
    (25.0, 240.0, 180.0, 60.0),
    (8.0, 220.0, 170.0, 10.0),
])
def test_speed_change_costs_what_the_plant_pays(plant, v, w0, w1, tau_e):
    costs = SwitchCosts(plant.model, plant.components, plant.params.engine.start_fuel_g)
    e_ramp, f_ramp, after = _split_step(plant, v, w0, w1, tau_e)
    e_held, f_held, held = _split_step(plant, v, w1, w1, tau_e)
    assert after.omega_e_rad_s == pytest.approx(w1, abs=1.0)   # the plant follows the ramp
    assert held.omega_e_rad_s == pytest.approx(w1, abs=1.0)
    battery_j, fuel_g, feasible = costs.split_speed_change(v, 0.0, w0, w1, tau_e, DT)
    assert bool(feasible)
    measured = e_ramp - e_held
    # most of it is the kinetic energy of the engine, MG1 and PG1 (kJ), the rest losses
    ke = float(plant.model.kinetic_energy_j(Mode.SPLIT, w1, v)
               - plant.model.kinetic_energy_j(Mode.SPLIT, w0, v))
    assert abs(measured) > 0.5 * abs(ke) > 1e3
    assert float(battery_j) == pytest.approx(measured, rel=0.01)
    assert float(fuel_g) == pytest.approx(f_ramp - f_held, abs=1e-3)


@pytest.mark.parametrize('v, w0, w1, tau_e', [
    (15.0, 150.0, 200.0, 10.0),      # speed-up while the battery drives the car (2.5 kW)
    (20.0, 200.0, 150.0, 0.0),       # slow-down at 7 kW
    (25.0, 230.0, 180.0, 0.0),       # slow-down at 11.5 kW
])
def test_speed_change_soc_is_priced_at_the_steps_battery_power(plant, v, w0, w1, tau_e):
    """The SoC a speed change costs is the secant of eq. (37) at the step's own battery
    power (:meth:`Battery.extra_soc_change`): the internal resistance's loss at that power
    comes with it. Priced at the open-circuit voltage alone it misses by more than 10 %."""
    costs = SwitchCosts(plant.model, plant.components, plant.params.engine.start_fuel_g)
    _, _, after = _split_step(plant, v, w0, w1, tau_e)
    e_held, _, held = _split_step(plant, v, w1, w1, tau_e)
    assert e_held / DT > 2e3                        # the battery carries the drive
    measured = after.soc - held.soc
    battery_j, _, feasible = costs.split_speed_change(v, 0.0, w0, w1, tau_e, DT)
    assert bool(feasible)
    priced = float(plant.battery.extra_soc_change(e_held / DT, battery_j, 0.6, DT))
    assert priced == pytest.approx(measured, rel=0.02)
    at_ocv = -float(battery_j) / (plant.params.battery.open_circuit_voltage_v
                                  * plant.params.battery.capacity_c)
    assert abs(at_ocv - measured) > 0.1 * abs(measured)


def test_speed_change_beyond_mg1_or_the_battery_is_infeasible(plant):
    costs = SwitchCosts(plant.model, plant.components, plant.params.engine.start_fuel_g)
    _, _, ok = costs.split_speed_change(15.0, 0.0, 270.0, 180.0, 100.0, DT)
    # 90 rad/s down in a second sends some 40 kW of MG1 into a battery that takes 12 kW
    assert not bool(ok)
    _, _, ok = costs.split_speed_change(15.0, 0.0, 180.0, 190.0, 100.0, DT)
    assert bool(ok)


@pytest.fixture(scope='module')
def nedc():
    return get_cycle('nedc', dt_s=1.0)


def test_bands_are_discrete_states(nedc):
    params = load_vehicle_params()
    pr = HevDpProblem(params, nedc, CASES[2], formulation='drivable', speed_band_rpm=150.0)
    assert pr.speed_state
    w = pr.band_speed_rad_s
    assert w[0] == pytest.approx(params.engine.idle_speed_rpm * np.pi / 30.0)
    np.testing.assert_allclose(np.diff(w), 150.0 * np.pi / 30.0)
    assert pr.n_discrete == 3 + w.size
    assert pr.band_state[0] == Mode.SPLIT and pr.band_state[1] == 4
    assert (pr.state_mode[pr.band_state] == Mode.SPLIT).all()
    # a measured power-split state goes to the nearest band; the others keep their codes
    assert pr.discrete_state_of(Mode.SPLIT, 50.0, w[3] + 0.4 * (w[4] - w[3])) == pr.band_state[3]
    assert pr.discrete_state_of(Mode.SPLIT, 50.0, w[3] + 0.6 * (w[4] - w[3])) == pr.band_state[4]
    assert pr.discrete_state_of(Mode.EV, 0.0, 0.0) == Mode.EV
    assert pr.discrete_state_of(Mode.PARALLEL, -5.0, 200.0) == 3
    stage = pr.stage(200)
    assert stage.shifted and stage.n_discrete == pr.n_discrete
    # power-split runs at the bands' centre speeds only, each leading to its own band
    split = [j for j in range(stage.n_controls) if np.isfinite(stage.base.cost[j])
             and pr.operating_point(200, j)[0] == Mode.SPLIT]
    assert split
    for j in split:
        _, _, w_e = pr.operating_point(200, j)
        b = int(np.argmin(np.abs(w - w_e)))
        assert w[b] == pytest.approx(w_e)
        assert stage.to_state[j] == pr.band_state[b]
        # holding the band costs nothing beyond the table; leaving it costs its change
        assert stage.table(int(pr.band_state[b])).cost[j] == stage.base.cost[j]


@pytest.mark.parametrize('kwargs, field', [
    ({'speed_band_rpm': -1.0}, 'speed_band_rpm'),
    ({'speed_band_rpm': float('nan')}, 'speed_band_rpm'),
    ({'speed_band_rpm': 150.0, 'formulation': 'paper'}, 'speed_band_rpm'),
])
def test_bad_speed_band_is_refused(nedc, kwargs, field):
    kw = {'formulation': 'drivable', **kwargs}
    with pytest.raises(GridError) as e:
        HevDpProblem(load_vehicle_params(), nedc, CASES[2], **kw)
    assert field in str(e.value)


def test_engine_speed_state_closes_the_plan_to_plant_gap_on_nedc(nedc):
    """The measured figures (docs/drivable.md): without the state the plant following the
    plan pays 2.6 % more than the plan (356.41 -> 365.83 g), with it 0.3 % (362.97 -> 364.20
    g), and less in absolute terms."""
    params = load_vehicle_params()
    four = plan_route(params, nedc, 2, 'exact', speed_band_rpm=0.0)
    banded = plan_route(params, nedc, 2, 'exact')             # the default: 200 rpm
    assert banded.problem.speed_band_rpm == 200.0
    cl4, clb = run_closed_loop(four), run_closed_loop(banded)
    gap4 = cl4.equivalent_cost_g / four.total_cost_g - 1.0
    clb_gap = clb.equivalent_cost_g / banded.total_cost_g - 1.0
    assert gap4 > 0.02
    assert clb_gap < 0.01
    assert clb.equivalent_cost_g < cl4.equivalent_cost_g
    # the plan changes the engine speed far less often than it runs power-split
    sp = (banded.mode[1:] == Mode.SPLIT) & (banded.mode[:-1] == Mode.SPLIT)
    changes = sp & (np.abs(np.diff(banded.omega_e_rad_s)) > 1.0)
    assert changes.sum() < 0.5 * sp.sum()


def test_a_start_is_priced_at_the_step_before():
    """With the engine-speed state a start from EV is priced at the EV step before it (the
    planner spins the engine up there): two steps with the same speeds, one after a launch
    from rest and one after a slow-down, get their own tables (memoised by the speed before
    too), and the start after the launch draws more SoC (the secant at the launch's EV
    power, against the slow-down's regeneration)."""
    from hev_sim_node.model.cycles import DriveCycle
    from hev_dp_planner.plan.stage_batch import SLOT_SPLIT0
    v = np.array([0.0, 0.0, 0.5, 1.0, 0.5, 1.0, 0.5, 0.0, 0.0])
    pr = HevDpProblem(load_vehicle_params(), DriveCycle('pairs', np.arange(v.size, dtype=float),
                                                      v), CASES[2], formulation='drivable',
                      speed_band_rpm=200.0)
    # steps 2 and 4: 0.5 -> 1 m/s after a launch from rest, and after a slow-down from 1
    assert pr._pair(2) == pr._pair(4) and pr._key(2) != pr._key(4)
    assert pr._key(0) == (0.0, 0.0, 0.0)        # before the route: at the first speed
    sp = SLOT_SPLIT0 + pr.batch_tables().split_cols
    after_launch, after_slowing = pr.stage(2), pr.stage(4)
    assert after_launch is not after_slowing
    dx_l, dx_s = after_launch.extra_dx[0, sp], after_slowing.extra_dx[0, sp]
    # where the start is possible and some control of the column meets the step (the only
    # columns priced)
    def used(stage):
        out = np.zeros(stage.extra_cost.shape[1], dtype=bool)
        out[stage.slot[np.isfinite(stage.base.cost)]] = True
        return out[sp]
    ok = (np.isfinite(after_launch.extra_cost[0, sp])
          & np.isfinite(after_slowing.extra_cost[0, sp])
          & used(after_launch) & used(after_slowing))
    assert ok.any()
    # the same spin-up energy would cost the same; the launch's own EV power makes it dearer
    assert np.all(dx_l[ok] < dx_s[ok])
    # the paper's mode-only key stays the speed pair
    mode_only = HevDpProblem(load_vehicle_params(), pr.cycle, CASES[2], formulation='drivable')
    assert mode_only._key(2) == mode_only._pair(2)
