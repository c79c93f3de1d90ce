"""The forked table worker: same tables and the same plan as building them in one process."""

from __future__ import annotations

import numpy as np
import pytest

from hev_sim_node.model.cycles import get_cycle
from hev_sim_node.model.params import load_vehicle_params

from hev_dp_planner.solver.dp_core import StageTable
from hev_dp_planner.errors import TableError
from hev_dp_planner.plan.planning import plan_route
from hev_dp_planner.plan.table_worker import WORKERS_ENV, TableWorker, workers_wanted


def test_plan_with_worker_equals_plan_without():
    params, cycle = load_vehicle_params(), get_cycle('japan_10_15')
    a = plan_route(params, cycle, 2, workers=1)
    b = plan_route(params, cycle, 2, workers=0)
    w = a._stages.worker
    assert w is not None and b._stages.worker is None
    # both processes did build tables, and every distinct table was built exactly once
    assert w.built_here > 0 and w.built_by_worker > 0
    n_distinct = len({a.problem._key(k) for k in range(a.n_steps)})
    assert w.built_here + w.built_by_worker == n_distinct
    np.testing.assert_array_equal(a.solution.value, b.solution.value)
    np.testing.assert_array_equal(a.solution.policy, b.solution.policy)
    assert a.total_cost_g == b.total_cost_g
    np.testing.assert_array_equal(a.soc, b.soc)
    assert a.lookup(100, 0.57) == b.lookup(100, 0.57)


def _build(k: int) -> StageTable:
    if k == 3:
        return StageTable(cost=np.array([np.nan]), dx=np.array([0.0]))   # raises TableError
    return StageTable(cost=np.array([float(k), k + 0.5]), dx=np.array([0.0, -0.01]))


def test_every_key_once_in_need_order_and_errors_reach_the_caller():
    order = [((k, k), k) for k in range(40)]
    with TableWorker(_build, order) as worker:
        got = []
        for key, k in order:
            if k == 3:
                with pytest.raises(TableError, match='nan'):
                    worker.get(key)
                continue
            got.append(float(worker.get(key).cost[0]))
    assert got == [float(k) for k in range(40) if k != 3]
    assert worker.built_here + worker.built_by_worker >= 39


def test_workers_env(monkeypatch):
    monkeypatch.setenv(WORKERS_ENV, '0')
    assert workers_wanted() == 0
    monkeypatch.setenv(WORKERS_ENV, '1')
    assert workers_wanted() == 1
    monkeypatch.setenv(WORKERS_ENV, 'many')
    with pytest.raises(ValueError, match="HEV_DP_WORKERS = 'many': use 0"):
        workers_wanted()
