"""The planner's closed-loop logic without ROS: policy look-ups, engine look-ahead, sync."""

from __future__ import annotations

import numpy as np
import pytest

from hev_msgs_py.schemas import PlantState as PlantStateMsg
from hev_msgs_py.schemas import records_from_rows
from hev_sim_node.model.cycles import get_cycle
from hev_sim_node.model.dynamics import Mode
from hev_sim_node.model.params import load_vehicle_params
from hev_sim_node.plant.plant_core import PlantCore

from hev_dp_planner.control.planner_core import PlannerCore
from hev_dp_planner.plan.planning import plan_route


@pytest.fixture(scope='module')
def plan():
    return plan_route(load_vehicle_params(), get_cycle('japan_10_15'), 2)


def _closed_loop(plan, **planner_options):
    """The plant and the planner in lockstep, in this process; the final state and log."""
    planner = PlannerCore(plan, **planner_options)
    core = PlantCore(plan.problem.params, plan.problem.cycle, 0.6, 1.0, 5)
    state = core.state_message()
    commands = []
    while not core.done:
        cmd = planner.command(state)
        commands.append(cmd)
        core.offer(cmd)
        core.begin_step()
        states = core.advance_step()
        state = records_from_rows(PlantStateMsg, core.state_rows(states, core.substep_flows))[-1]
    return planner, state, commands


def test_lookahead_starts_the_engine_one_step_early_without_torque(plan):
    planner, _, commands = _closed_loop(plan)
    assert planner.lookahead_steps > 0
    # a command that goes from EV to power-split spins the engine up without torque (asked
    # to idle: it fires once past its firing speed), aimed at the engine speed the policy
    # wants at the next step; the next command has engine torque (unless the battery's power
    # limit slowed the spin-up: then it spins on)
    starts = [i for i, c in enumerate(commands[:-1])
              if c.mode == Mode.SPLIT and i > 0 and commands[i - 1].mode == Mode.EV]
    assert starts
    for i in starts:
        c0 = commands[i]
        assert c0.tau_e_nm == 0.0 and c0.omega_e_ref_rad_s > 0.0, i
        assert commands[i + 1].mode == Mode.SPLIT, i
        # the engine delivers torque within three steps of the spin-up command (the battery's
        # 12 kW limit, shared with the drive, can slow a spin-up by a step or two)
        assert any(c.tau_e_nm > 0.0 for c in commands[i + 1:i + 4]), i


@pytest.fixture(scope='module')
def mode_only_plan():
    return plan_route(load_vehicle_params(), get_cycle('japan_10_15'), 2, speed_band_rpm=0.0)


def test_lookahead_saves_fuel_and_keeps_soc_closer_to_the_plan(plan, mode_only_plan):
    # with the engine-speed state (the default) the look-ahead costs next to nothing here:
    # measured 134.33 g with it, 134.16 g without (+0.13 %); on UDDS it saves 1.8 % of the
    # equivalent cost (440.6 g against 448.6 g, docs/drivable.md)
    assert (_closed_loop(plan)[1].fuel_g
            <= 1.005 * _closed_loop(plan, engine_lookahead=False)[1].fuel_g)
    plan = mode_only_plan
    with_la = _closed_loop(plan)
    without = _closed_loop(plan, engine_lookahead=False)
    assert without[0].lookahead_steps == 0
    fuel_with, fuel_without = with_la[1].fuel_g, without[1].fuel_g
    soc_plan = float(plan.soc[-1])
    # measured on Japan 10-15, case 2, the mode-only state: 130.4 g with the look-ahead,
    # 132.9 g without (-1.9 %), final SoC 0.5900 and 0.5893 (plan 0.5950)
    assert fuel_with <= fuel_without * 0.995
    assert abs(with_la[1].soc - soc_plan) <= abs(without[1].soc - soc_plan) + 0.002
    # every command is for the step it was asked for
    assert [c.step_index for c in with_la[2]] == list(range(plan.n_steps))
    assert np.all(np.isfinite([c.tau_m_nm for c in with_la[2]]))


def _spin_up_ends(plan, preview: bool):
    """(engine speed at the end of every look-ahead spin-up, the spin-ups the preview boosted,
    the loop's result) over the plan's closed loop."""
    from hev_dp_planner.control.closed_loop import run_closed_loop
    planner = PlannerCore(plan, spin_up_preview=preview)
    ends, seen = [], [planner.lookahead_steps, planner.spin_up.boosted]
    boosted = []

    def on_step(_state, cmd, after):
        if planner.lookahead_steps > seen[0]:
            ends.append(float(after.omega_e_rad_s))
            boosted.append(planner.spin_up.boosted > seen[1])
        seen[:] = [planner.lookahead_steps, planner.spin_up.boosted]
    cl = run_closed_loop(plan, planner=planner, on_step=on_step)
    return np.array(ends), np.array(boosted, dtype=bool), cl


def test_spin_up_preview_ends_the_spin_ups_the_battery_slows_above_idle(plan):
    """Japan 10-15 launches at 2.4 m/s: the linear ramp's held MG1 torque, scaled down by the
    inverters at the battery's 12 kW, leaves the engine below idle at the step's end (it then
    gives the next step no torque). The preview asks more of MG1 for exactly those spin-ups,
    and the plant (not the preview) ends them above idle."""
    idle = plan.problem.params.engine.idle_speed_rpm * 2 * np.pi / 60
    ends_off, _, cl_off = _spin_up_ends(plan, preview=False)
    ends_on, boosted, cl_on = _spin_up_ends(plan, preview=True)
    assert np.count_nonzero(ends_off < idle) >= 4, ends_off
    assert boosted.any()
    assert np.all(ends_on[boosted] >= idle), ends_on[boosted]
    assert np.count_nonzero(ends_on < idle) < np.count_nonzero(ends_off < idle)
    # the loop keeps the route and the terminal window either way
    for cl in (cl_off, cl_on):
        assert cl.deficit_steps == 0 and cl.abandoned_steps == 0
        assert 0.595 <= cl.soc_final <= 0.605
