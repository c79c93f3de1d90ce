"""The published plan (PlannedTrajectory) row by row against the DP result it carries.

The schema (:class:`hev_msgs_py.schemas.PlanPoint`) puts ``time_s`` and ``v_m_s`` at the
start of step k and ``soc`` at its end; tools (``hev-compare``) rebuild the route from it.
"""

from __future__ import annotations

import numpy as np
import pytest

from hev_dp_planner.control.planner_core import MODEL_CODES, plan_message
from hev_dp_planner.plan.planning import plan_route
from hev_dp_planner.plan.problem import GridSpec
from hev_msgs_py.schemas import PLAN_COLUMNS
from hev_sim_node.model.cycles import DriveCycle
from hev_sim_node.model.params import load_vehicle_params


@pytest.fixture(scope='module')
def plan():
    # 0 -> 36 km/h in 6 s, cruise, stop: every row has a distinct speed at start and end
    v = np.concatenate([np.linspace(0.0, 10.0, 7), np.full(5, 10.0), np.linspace(8.0, 0.0, 5)])
    cycle = DriveCycle('ramp', np.arange(v.size, dtype=float), v)
    return plan_route(load_vehicle_params(), cycle, GridSpec(0.02, 25.0, 500.0), 'baseline')


def test_rows_start_at_the_route_point_of_their_step(plan):
    msg = plan_message(plan)
    pts = msg.points
    col = PLAN_COLUMNS.index
    assert msg.n_steps == plan.n_steps == plan.v_m_s.size - 1
    np.testing.assert_array_equal(pts[:, col('time_s')], plan.problem.cycle.time_s[:-1])
    np.testing.assert_array_equal(pts[:, col('v_m_s')], plan.problem.cycle.speed_m_s[:-1])
    np.testing.assert_allclose(pts[:, col('soc')], np.clip(plan.soc[1:], 0.0, 1.0))
    np.testing.assert_array_equal(pts[:, col('mode')], plan.mode)
    assert msg.model_code == MODEL_CODES['baseline'] and msg.soc0 == pytest.approx(plan.soc[0])
