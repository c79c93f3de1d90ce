"""The plant's fast integrator (dopri5) against solve_ivp at tight tolerance, under the DP
planner's own commands on NEDC and UDDS (issue 12's bounds): the commands the closed loop
gives, each step integrated by both methods from the same state.

The rule controller of ``hev_sim_node``'s ``test_integrator.py`` rarely meets the power
limit and the engine's switching levels; the DP's commands meet both at most engine starts
(at 0.25 s trial steps and mid-step levels the SoC summed to -2.3e-7 on NEDC, beyond 1e-7).
"""

from __future__ import annotations

import numpy as np
import pytest

from hev_msgs_py.schemas import PlantState as PlantStateMsg
from hev_msgs_py.schemas import records_from_rows
from hev_sim_node.model.cycles import get_cycle
from hev_sim_node.model.dynamics import Mode
from hev_sim_node.model.params import load_vehicle_params
from hev_sim_node.plant.plant_core import PlantCore
from hev_sim_node.model.reference_data import find_shared_data

from hev_dp_planner.control.planner_core import PlannerCore
from hev_dp_planner.plan.planning import plan_route

#: solve_ivp (RK45) at this tolerance is the reference (as in hev_sim_node's test)
REF_RTOL = 1e-11
REF_ATOL = np.array([1e-10, 1e-12, 1e-14, 1e-12, 1e-6, 1e-6, 1e-6, 1e-6])


def _route(name: str):
    if name == 'nedc':
        return get_cycle('nedc', dt_s=1.0)
    data = find_shared_data(required=False)
    if data is None:
        pytest.skip('shared/data not found (set HEV_SHARED_DATA)')
    return get_cycle(str(data / 'cycles' / f'cycle_{name}.csv'), dt_s=1.0)


@pytest.fixture(scope='module', params=['nedc', 'udds'])
def dp_errors(request):
    """The closed loop (plant and DP planner cores, as in the graph) records every step's
    start state and applied command; then each step is integrated from that state by the
    plant's integrator and by the reference. Returns the largest speed difference at any
    sub-step, the SoC and fuel differences at the step ends summed over the route, and the
    energy balance of the fast path summed over its steps."""
    params = load_vehicle_params()
    cycle = _route(request.param)
    planner = PlannerCore(plan_route(params, cycle, 2))
    core = PlantCore(params, cycle, 0.6, 1.0, 10)
    msg = core.state_message()
    steps = []
    while not core.done:
        cmd = planner.command(msg)
        if cmd is not None:
            core.offer(cmd)
        u = core.begin_step()
        steps.append((core.state, u))
        states = core.advance_step()
        msg = records_from_rows(PlantStateMsg, core.state_rows(states, core.substep_flows))[-1]
    pt = core.powertrain
    e = {'route': request.param, 'v_max': 0.0, 'soc': 0.0, 'fuel_g': 0.0, 'soc_abs': 0.0,
         'residual_j': 0.0, 'work_j': 0.0, 'modes': {m: 0 for m in Mode}, 'limited': 0}
    limit_w = min(pt._power_limits(0.6))
    for state, u in steps:
        ref = pt.step(state, u, 1.0, rtol=REF_RTOL, atol=REF_ATOL, n_out=10)
        new = pt.step(state, u, 1.0, rtol=core.rtol, atol=core.atol, n_out=10, method='dopri5')
        assert new.state.mode == ref.state.mode
        e['modes'][u.mode] += 1
        e['limited'] += any(abs(f.p_batt_w) > limit_w - 1.0 for f in ref.flows)
        e['v_max'] = max(e['v_max'], max(abs(a.v_m_s - b.v_m_s)
                                         for a, b in zip(ref.states, new.states)))
        e['soc'] += new.state.soc - ref.state.soc
        e['soc_abs'] += abs(new.state.soc - ref.state.soc)
        e['fuel_g'] += new.state.fuel_g - ref.state.fuel_g
        # machine work = road + brake + driveline loss + kinetic energy gained (the clutch
        # loss of a mode switch is booked before the step: start from the switched state)
        start = pt.enter_mode(state, u.mode)
        m = pt.model
        ke0 = float(m.kinetic_energy_j(start.mode, start.omega_e_rad_s, start.v_m_s))
        ke1 = float(m.kinetic_energy_j(new.state.mode, new.state.omega_e_rad_s,
                                       new.state.v_m_s))
        w_mach, w_road, w_brake, w_loss = new.energy_j
        e['residual_j'] += w_mach - w_road - w_brake - w_loss - (ke1 - ke0)
        e['work_j'] += abs(w_mach)
    return e


def test_dp_commands_speed_soc_fuel_within_bounds_of_the_reference(dp_errors):
    e = dp_errors
    print(e)                                  # the figures (pytest -s)
    # the routes exercise every mode and the battery's power limit
    assert all(n >= 10 for n in e['modes'].values()), e
    assert e['limited'] >= 20, e
    assert e['v_max'] < 1e-4, e
    assert abs(e['soc']) < 1e-7, e
    assert abs(e['fuel_g']) < 1e-4, e


def test_dp_commands_energy_balance_closes(dp_errors):
    e = dp_errors
    assert abs(e['residual_j']) < 1e-6 * e['work_j'], e
