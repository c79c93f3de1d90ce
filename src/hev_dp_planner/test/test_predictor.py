"""The planner's one-step prediction is the plant's next boundary state, to the last bit."""

from __future__ import annotations

import dataclasses

from hev_dp_planner.control.planner_core import PlannerCore
from hev_dp_planner.plan.planning import plan_route
from hev_dp_planner.control.predictor import PlantPredictor, same_physical_state
from hev_msgs_py.schemas import PlantState, records_from_rows
from hev_sim_node.model.cycles import get_cycle
from hev_sim_node.model.params import load_vehicle_params
from hev_sim_node.plant.plant_core import PlantCore


def test_prediction_equals_the_plant_and_early_commands_change_nothing():
    """Japan 10-15 closed loop in one process: at every step the prediction from the measured
    state and the step's command is the state the plant (10 sub-steps) reaches; so the
    command for k + 1 computed from it is the command the measured state gives."""
    params = load_vehicle_params(None)
    cycle = get_cycle('japan_10_15', dt_s=1.0)
    plan = plan_route(params, cycle, 2)
    planner = PlannerCore(plan)
    shadow = PlannerCore(plan)
    predictor = PlantPredictor(params, cycle)
    core = PlantCore(params, cycle, 0.6, 1.0, 10)
    state = core.state_message()
    predicted_cmd = None
    n = 0
    while not core.done:
        cmd = planner.command(state)
        if predicted_cmd is not None:
            assert predicted_cmd == cmd
        core.offer(cmd)
        core.begin_step()
        states = core.advance_step()
        after = records_from_rows(PlantState, core.state_rows(states, core.substep_flows))[-1]
        predicted = predictor.predict(state, cmd)
        assert predicted is not None
        assert same_physical_state(predicted, after), (predicted, after)
        predicted_cmd = shadow.command(predicted) if not core.done else None
        state = after
        n += 1
    assert n == 660
    assert core.counters.missed_commands == 0


def test_prediction_refuses_what_the_plant_would_not_run():
    params = load_vehicle_params(None)
    cycle = get_cycle('japan_10_15', dt_s=1.0)
    predictor = PlantPredictor(params, cycle)
    core = PlantCore(params, cycle, 0.6, 1.0, 10)
    state = core.state_message()
    planner = PlannerCore(plan_route(params, cycle, 2))
    cmd = planner.command(state)
    assert predictor.predict(state, dataclasses.replace(cmd, step_index=3)) is None
    assert predictor.predict(state, dataclasses.replace(cmd, tau_m_nm=1e4)) is None
    assert predictor.predict(state, cmd) is not None
