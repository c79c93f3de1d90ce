"""The gap breakdown books every closed-loop step against the DP's table: its totals are the
closed loop's, its categories add up, and it refuses the paper formulation."""

from __future__ import annotations

import pytest

from hev_sim_node.model.cycles import get_cycle
from hev_sim_node.model.params import load_vehicle_params

from hev_dp_planner.control.closed_loop import run_closed_loop
from hev_dp_planner.control.gap_breakdown import gap_breakdown
from hev_dp_planner.plan.planning import plan_route


@pytest.fixture(scope='module')
def params():
    return load_vehicle_params()


@pytest.fixture(scope='module')
def plan(params):
    return plan_route(params, get_cycle('japan_10_15'), 2)


def test_breakdown_totals_are_the_closed_loops(plan):
    cl = run_closed_loop(plan)
    b = gap_breakdown(plan)
    assert b.plant_cost_g == pytest.approx(cl.equivalent_cost_g, rel=1e-12)
    assert b.plant_soc_final == pytest.approx(cl.soc_final, rel=1e-12)
    assert b.plan_cost_g == pytest.approx(plan.total_cost_g)
    # every step of the route is in one category, and the categories add up to the loop
    assert sum(r.steps for r in b.rows) == plan.n_steps
    assert sum(r.plant_cost_g for r in b.rows) == pytest.approx(b.plant_cost_g, rel=1e-9)
    names = {r.category for r in b.rows}
    assert 'EV -> EV' in names and 'SPLIT -> SPLIT, held' in names
    text = b.table()
    assert 'all steps' in text and 'SoC drift' in text


def test_breakdown_needs_the_drivable_tables(params):
    paper = plan_route(params, get_cycle('japan_10_15'), 1, formulation='paper')
    with pytest.raises(ValueError, match='drivable'):
        gap_breakdown(paper)
