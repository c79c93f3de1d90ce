"""The DP with a discrete state (dp_modal) against the 1-D solver and against enumeration."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from hev_dp_planner.solver.dp_core import DPGrid, StageTable, TerminalWindow, solve
from hev_dp_planner.solver.dp_modal import ModalStage, forward_modal, lookup_modal, solve_modal
from hev_dp_planner.errors import TableError


def _random_tables(rng: np.random.Generator, n_steps: int, n_u: int) -> list[StageTable]:
    out = []
    for _ in range(n_steps):
        cost = rng.uniform(0.0, 2.0, n_u)
        cost[rng.random(n_u) < 0.2] = np.inf
        out.append(StageTable(cost, rng.uniform(-0.06, 0.06, n_u)))
    return out


@pytest.mark.parametrize('dx', [0.01, 0.1])
def test_one_discrete_state_is_the_1d_solver(dx: float) -> None:
    rng = np.random.default_rng(3)
    tables = _random_tables(rng, 40, 300)
    grid = DPGrid(0.1, 0.9, dx)
    window = TerminalWindow.around(0.5, 0.005)
    ref = solve(tables, grid, window)
    sol = solve_modal([ModalStage((t,), np.zeros(t.n_controls, dtype=np.int64)) for t in tables],
                      grid, window)
    assert sol.feasible and ref.feasible
    np.testing.assert_array_equal(sol.value[:, 0], ref.value)
    np.testing.assert_array_equal(sol.policy[:, 0], ref.policy)
    np.testing.assert_array_equal(sol.node_low[:, 0], ref.node_low)
    np.testing.assert_array_equal(sol.value_low[:, 0], ref.value_low)
    np.testing.assert_array_equal(sol.value_high[:, 0], ref.value_high)


def _tiny_problem() -> tuple[list[ModalStage], DPGrid, TerminalWindow]:
    """Two discrete states (0 'off', 1 'on'), SoC steps that land on grid points, a switch
    cost on 0 -> 1 and a state change on 1 -> 0, so the discrete state matters."""
    rng = np.random.default_rng(11)
    h = 0.1
    to = np.array([0, 0, 1, 1, 1])
    stages = []
    for _k in range(5):
        base_cost = rng.integers(0, 5, to.size).astype(float)
        base_dx = h * rng.integers(-2, 3, to.size).astype(float)
        off = StageTable(np.where(to == 1, base_cost + 1.5, base_cost), base_dx)   # start cost
        on = StageTable(base_cost, np.where(to == 0, base_dx - h, base_dx))       # stop costs SoC
        stages.append(ModalStage((off, on), to))
    return stages, DPGrid(0.0, 1.0, h), TerminalWindow(0.45, 0.55)


def _enumerate(stages: list[ModalStage], x0: float, d0: int, window: TerminalWindow,
               grid: DPGrid) -> float:
    best = math.inf
    n_u = stages[0].n_controls
    for seq in itertools.product(range(n_u), repeat=len(stages)):
        x, d, total = x0, d0, 0.0
        for stage, j in zip(stages, seq):
            t = stage.tables[d]
            total += float(t.cost[j])
            x += float(t.dx[j])
            d = int(stage.to_state[j])
            if not (grid.x_min - 1e-12 <= x <= grid.x_last + 1e-12) or math.isinf(total):
                total = math.inf
                break
        if window.contains(x, 1e-9) and total < best:
            best = total
    return best


def test_tiny_problem_matches_enumeration_of_every_control_sequence() -> None:
    stages, grid, window = _tiny_problem()
    sol = solve_modal(stages, grid, window)
    assert sol.feasible
    for i, x0 in enumerate(grid.points):
        for d0 in (0, 1):
            want = _enumerate(stages, float(x0), d0, window, grid)
            assert sol.value[0, d0, i] == pytest.approx(want, abs=1e-12), (x0, d0)
            if math.isfinite(want):
                traj = forward_modal(sol, stages, float(x0), d0)
                assert traj.total_cost == pytest.approx(want, abs=1e-9)
                assert traj.in_window


def test_the_discrete_state_changes_the_decision() -> None:
    stages, grid, window = _tiny_problem()
    sol = solve_modal(stages, grid, window)
    differs = [(k, i) for k in range(sol.n_steps) for i in range(grid.n)
               if sol.policy[k, 0, i] != sol.policy[k, 1, i]]
    assert differs, 'the start cost should change some decision'


def test_lookup_off_grid_is_finite_inside_the_interval() -> None:
    rng = np.random.default_rng(5)
    tables = _random_tables(rng, 30, 200)
    to = (np.arange(200) % 2).astype(np.int64)
    stages = [ModalStage((t, StageTable(t.cost + 0.1, t.dx)), to) for t in tables]
    grid = DPGrid(0.1, 0.9, 0.01)
    sol = solve_modal(stages, grid, TerminalWindow.around(0.5, 0.005))
    lo, hi = sol.feasible_interval(0, 1)
    j, v = lookup_modal(sol, stages[0], 0, 0.5 * (lo + hi) + 0.00123, 1)
    assert j >= 0 and math.isfinite(v)


def test_bad_stage_is_named() -> None:
    t = StageTable(np.zeros(3), np.zeros(3))
    with pytest.raises(TableError, match='to_state'):
        ModalStage((t, t), np.array([0, 1, 2]))
    with pytest.raises(TableError, match='same controls'):
        ModalStage((t, StageTable(np.zeros(2), np.zeros(2))), np.array([0, 1, 1]))
