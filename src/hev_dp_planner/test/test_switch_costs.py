"""The DP's price of an engine start, an engine stop and a clutch engagement against what the
plant (hev_sim_node.model.simulation.Powertrain) measures for the same event at the same speeds."""

from __future__ import annotations

import numpy as np
import pytest

from hev_sim_node.model.dynamics import Mode
from hev_sim_node.model.params import RPM_TO_RAD_S, load_vehicle_params
from hev_sim_node.model.simulation import Command, PlantState, Powertrain
from hev_sim_node.model.switching import SwitchCosts

DT = 1.0
_N_OUT = 100          # sub-steps at which the battery power is sampled (midpoint-like sum)


@pytest.fixture(scope='module')
def plant() -> Powertrain:
    return Powertrain(load_vehicle_params())


@pytest.fixture(scope='module')
def costs(plant: Powertrain) -> SwitchCosts:
    return SwitchCosts(plant.model, plant.components, plant.params.engine.start_fuel_g)


def _battery_j(plant: Powertrain, state: PlantState, u: Command) -> tuple[float, PlantState]:
    """Energy at the battery's terminals over one step (the machines' electric power, eq. 35,
    averaged over the sub-steps), and the state after it. The DP books terminal energy; the
    SoC change adds the battery's own loss I^2 R_b to both alike (eq. 37)."""
    res = plant.step(state, u, DT, n_out=_N_OUT)
    return float(np.mean([f.p_batt_w for f in res.flows]) * DT), res.state


def _ev_command(plant: Powertrain, v: float) -> Command:
    dem = plant.model.demand_torques(Mode.EV, v, 0.0, moving=True)
    return Command(0, 0, 0.0, 0.0, float(dem.tau_m_nm), float(dem.tau_b_nm))


def _split_command(plant: Powertrain, costs: SwitchCosts, v: float, w_from: float,
                   w_to: float, tau_e_cmd: float, a: float = 0.0) -> Command:
    """What the planner sends to change the engine speed within a step without engine
    torque (asked to idle, ``tau_e_cmd`` 0, or with the fuel cut, < 0): the demand torques
    (32) with the engine's mean torque along the ramp."""
    tau = costs.mean_ramp_torque_nm(w_from, w_to)
    dem = plant.model.demand_torques(Mode.SPLIT, v, a, tau_e_nm=tau, omega_e_rad_s=w_from,
                                     domega_ed_rad_s2=(w_to - w_from) / DT, moving=True)
    return Command(0, 1, tau_e_cmd, float(dem.tau_g_nm), float(dem.tau_m_nm),
                   float(dem.tau_b_nm))


@pytest.mark.parametrize('v, rpm', [(10.0, 1000.0), (15.0, 1000.0)])
def test_engine_start_costs_what_the_plant_pays(plant, costs, v, rpm):
    """Starts whose spin-up and drive stay within the battery's 12 kW (beyond it the plant's
    inverters slow the spin-up and the start takes longer than the DP books)."""
    w_to = rpm * RPM_TO_RAD_S
    ev = plant.initial_state(0.6, v, Mode.EV)
    e_ev, _ = _battery_j(plant, ev, _ev_command(plant, v))
    # EV -> power-split: the clutch engages (the engine jumps to the speed after the
    # impact), MG1 spins the engine up (asked to idle)
    sw = plant.model.switch_mode(Mode.EV, Mode.SPLIT, 0.0, v)
    # MG2 also gives the vehicle back what the impact took (back at v at the step's end)
    e_start, after = _battery_j(plant, ev, _split_command(plant, costs, v, sw.omega_e_rad_s,
                                                          w_to, 0.0, (v - sw.v_m_s) / DT))
    assert after.v_m_s == pytest.approx(v, abs=0.01)
    assert after.omega_e_rad_s == pytest.approx(w_to, rel=0.2)   # it overshoots a little
    measured = e_start - e_ev
    assert max(f.p_batt_w for f in plant.step(ev, _split_command(
        plant, costs, v, sw.omega_e_rad_s, w_to, 0.0, (v - sw.v_m_s) / DT), DT,
        n_out=_N_OUT).flows) < plant.params.battery.max_discharge_power_w
    booked_event = costs.engine_start(v, 0.0, w_to, DT)
    booked = float(booked_event.battery_j)
    # the start fuel and the idle fuel past the firing speed
    assert float(booked_event.fuel_g) == pytest.approx(
        after.fuel_g + plant.params.engine.start_fuel_g, rel=0.05)
    assert measured > 1e3
    assert booked == pytest.approx(measured, rel=0.05)


@pytest.mark.parametrize('v', [5.0, 14.0])
def test_engine_stop_costs_what_the_plant_pays(plant, costs, v):
    idle = plant.params.engine.idle_speed_rpm * RPM_TO_RAD_S
    split = PlantState(0.0, Mode.SPLIT, idle, v, 0.6, 0.0, 0.0)
    ev = plant.initial_state(0.6, v, Mode.EV)
    e_ev, _ = _battery_j(plant, ev, _ev_command(plant, v))
    # power-split -> EV: MG1 brings the engine to rest, fuel cut
    e_stop, after = _battery_j(plant, split, _split_command(plant, costs, v, idle, 0.0, -1.0))
    assert after.omega_e_rad_s < 0.1 * idle
    measured = e_stop - e_ev
    booked = float(costs.engine_stop(v, 0.0, idle, DT).battery_j)
    # MG1 takes back the engine's energy, but turns faster backwards once the engine
    # stands: at higher speeds a stop costs energy
    assert abs(measured) > 100.0
    assert booked == pytest.approx(measured, rel=0.05)


@pytest.mark.parametrize('v', [10.0, 20.0])
def test_parallel_engagement_costs_what_the_plant_pays(plant, costs, v):
    model = plant.model
    # the clutch loss the DP books is the plant's plastic-impact loss at the same speeds
    sw = model.switch_mode(Mode.EV, Mode.PARALLEL, 0.0, v)
    ev = plant.initial_state(0.6, v, Mode.EV)
    assert plant.enter_mode(ev, Mode.PARALLEL).clutch_loss_j == pytest.approx(sw.energy_loss_j)
    # the battery energy to be back at v at the end of the step, engaging or already engaged
    cut = -float(plant.components.engine.friction_torque_nm(model.k * model.g_rf * v))

    def parallel_step(start: PlantState, v_start: float) -> float:
        dem = model.demand_torques(Mode.PARALLEL, v, (v - v_start) / DT, tau_e_nm=cut,
                                   moving=True)
        e, end = _battery_j(plant, start, Command(1, 1, cut, 0.0, float(dem.tau_m_nm),
                                                  float(dem.tau_b_nm)))
        assert end.v_m_s == pytest.approx(v, abs=0.01)
        return e
    engaged = PlantState(0.0, Mode.PARALLEL, model.k * model.g_rf * v, v, 0.6, 0.0, 0.0)
    measured = parallel_step(ev, sw.v_m_s) - parallel_step(engaged, v)
    booked = float(costs.parallel_engagement(v, 0.0, DT, False).battery_j)
    assert measured > 0.0
    assert booked == pytest.approx(measured, rel=0.05)


def test_start_the_battery_limits_costs_what_the_planners_spin_up_pays(plant, costs):
    """A start from standstill to idle: the held-torque ramp would end above the battery's
    12 kW, so the plant's inverters would leave the engine below idle; the planner's previewed
    spin-up (:mod:`hev_dp_planner.control.spin_up`) asks MG1 for more torque early and ends
    above idle for 6 % more energy than the ramp the DP books (MG1's loss at the higher
    torque). A start to 2800 rpm at 1.2 m/s (66 kJ within a second) is impossible."""
    from types import SimpleNamespace

    from hev_sim_node.model.limited_demand import limited_demand

    from hev_dp_planner.control.spin_up import SpinUpPreview
    idle = plant.params.engine.idle_speed_rpm * RPM_TO_RAD_S
    p_lim = plant.params.battery.max_discharge_power_w
    booked = costs.engine_start(0.0, 0.0, idle, DT)
    assert bool(booked.feasible) and float(booked.battery_j) < p_lim * DT
    tau = costs.mean_ramp_torque_nm(0.0, idle)

    def demand_at(dwe: float):
        return limited_demand(plant.model, Mode.SPLIT, 0.0, 0.0, tau_e_nm=tau, omega_e_rad_s=0.0,
                              domega_e_rad_s2=dwe, moving=False, charge_limit_w=p_lim,
                              engine_within_generator=True)
    rest = plant.initial_state(0.6, 0.0, Mode.EV)
    ramp = demand_at(idle / DT)
    res = plant.step(rest, Command(0, 1, 0.0, float(ramp.tau_g_nm), float(ramp.tau_m_nm), 0.0),
                     DT, n_out=_N_OUT)
    assert max(f.p_batt_w for f in res.flows) >= p_lim - 1.0     # the inverters' limit binds
    assert res.state.omega_e_rad_s < idle                         # ... and the ramp falls short
    preview = SpinUpPreview(plant.params, plant.components, DT)
    ld = preview.demand(SimpleNamespace(mode=Mode.EV, omega_e_rad_s=0.0, v_m_s=0.0, soc=0.6),
                        0.0, 0.0, idle, ramp, demand_at)
    assert preview.boosted == 1
    u = Command(0, 1, 0.0, float(ld.tau_g_nm), float(ld.tau_m_nm), float(ld.tau_b_nm))
    measured, after = _battery_j(plant, rest, u)
    assert after.omega_e_rad_s >= idle
    assert measured == pytest.approx(float(booked.battery_j), rel=0.07)
    # beyond what the battery gives within a step: impossible
    high = costs.engine_start(1.2, 1.5, 2800.0 * RPM_TO_RAD_S, DT)
    assert not bool(high.feasible) and float(high.battery_j) > 4 * p_lim * DT
