"""Closed loop: the look-up at a measured state and the forward simulation.

Part of :mod:`hev_dp_planner.solver.dp_core`, whose docstring explains the method.
"""

from __future__ import annotations

import math

import numpy as np

from hev_dp_planner.errors import DPError, InfeasibleError, TableError
from ._base import SNAP_TOL
from .bellman import _bellman_at
from .inputs import DPGrid, Stages, StageTable, TerminalWindow
from .prepare import _coerce_table, _Prep, _prepare
from .results import DPSolution, Trajectory
from .stages import _stage_source


def _check_step(solution: DPSolution, k: int) -> None:
    if (isinstance(k, bool) or not isinstance(k, (int, np.integer))
            or not 0 <= k < solution.n_steps):
        raise DPError(f'k = {k!r}: must be an integer step in 0..{solution.n_steps - 1}')


def lookup(solution: DPSolution, stage_k_table: StageTable, k: int, x: float) -> tuple[int, float]:
    """Optimal control at step ``k`` for a measured (off-grid) state.

    Re-evaluates ``min_j cost_j(x) + V_{k+1}(x + dx_j(x))`` with the stored ``V_{k+1}`` and the
    method's interpolation nodes (about 1 ms for 17 000 controls).

    Parameters
    ----------
    solution : DPSolution
        Result of :func:`solve`.
    stage_k_table : StageTable
        The table of step ``k`` (the same one given to :func:`solve`).
    k : int
        Step, ``0 <= k < N``.
    x : float
        Current state (e.g. measured SoC).

    Returns
    -------
    control_index : int
        Index into the table, ``-1`` if no control keeps the terminal window reachable.
    expected_cost_to_go : float
        ``cost_j(x) + V_{k+1}(x + dx_j(x))`` of that control (``inf`` if none).
    """
    _check_step(solution, k)
    if not math.isfinite(x):
        raise DPError(f'x = {x!r}: the state must be finite')
    table = _coerce_table(stage_k_table, k)
    grid = solution.grid
    if table.state_dependent:  # only the two rows around x are needed
        if table.cost.shape[0] != grid.n:
            raise TableError(
                'cost', f'state-dependent table has {table.cost.shape[0]} rows, the grid has '
                f'{grid.n} states', step=k)
        p = _Prep()
        p.k, p.n_u, p.two_d = k, table.n_controls, True
        p.cost2, p.dx2, p.h = table.cost, table.dx, grid.dx
    else:
        key = id(table)
        hit = _LOOKUP_CACHE.get(key)
        if hit is not None and hit[0] is table and hit[1] == (grid.dx, grid.n):
            p = hit[2]
        else:
            p = _prepare(k, table, grid.dx, grid.n, False)
            if len(_LOOKUP_CACHE) >= _LOOKUP_CACHE_SIZE:
                _LOOKUP_CACHE.clear()
            _LOOKUP_CACHE[key] = (table, (grid.dx, grid.n), p)
    q0 = (x - grid.x_min) / grid.dx
    return _bellman_at(p, solution._nodes(k + 1), q0, grid.n)


#: pre-processed tables of recent look-ups (steps that share a table object share the entry)
_LOOKUP_CACHE: dict[int, tuple[StageTable, tuple[float, int], _Prep]] = {}
_LOOKUP_CACHE_SIZE = 256


def _realised(table: StageTable, grid: DPGrid, j: int, x: float) -> tuple[float, float]:
    """Stage cost and state change of control ``j`` at state ``x`` (interpolated for 2-D)."""
    if not table.state_dependent:
        return float(table.cost[j]), float(table.dx[j])
    q0 = (x - grid.x_min) / grid.dx
    n_x = grid.n
    i0 = min(max(int(math.floor(q0)), 0), n_x - 1)
    t = q0 - i0
    if t <= SNAP_TOL or i0 == n_x - 1:
        return float(table.cost[i0, j]), float(table.dx[i0, j])
    if t >= 1.0 - SNAP_TOL:
        return float(table.cost[i0 + 1, j]), float(table.dx[i0 + 1, j])
    c = (1.0 - t) * table.cost[i0, j] + t * table.cost[i0 + 1, j]
    d = (1.0 - t) * table.dx[i0, j] + t * table.dx[i0 + 1, j]
    return float(c), float(d)


def forward(solution: DPSolution, stages: Stages, grid: DPGrid, terminal: TerminalWindow,
            x0: float) -> Trajectory:
    """Simulate the policy from ``x0`` with continuous (off-grid) state.

    At every step the Bellman minimisation is re-evaluated at the actual state with the
    stored ``V_{k+1}`` (:func:`lookup`), the chosen control is applied with its table values
    (interpolated in ``x`` for state-dependent tables) and the state is advanced exactly.

    Parameters
    ----------
    solution : DPSolution
        Result of :func:`solve` on the same ``stages``, ``grid`` and ``terminal``.
    stages : sequence of StageTable or StageProvider
        The stage tables (each ``stage(k)`` is called once).
    grid, terminal
        Must equal the solution's.
    x0 : float
        Initial state.

    Returns
    -------
    Trajectory

    Raises
    ------
    InfeasibleError
        If the solution is infeasible, or no control is feasible at some step (e.g. ``x0``
        outside the feasible interval of step 0); the message names the step and state.
    DPError
        If ``grid``/``terminal`` differ from the solution's or the number of steps differs.
    """
    if grid != solution.grid:
        raise DPError(f'grid = {grid!r} differs from the solution grid {solution.grid!r}')
    if terminal != solution.terminal:
        raise DPError(f'terminal = {terminal!r} differs from the solution window '
                      f'{solution.terminal!r}')
    solution.raise_for_status()
    if not math.isfinite(x0):
        raise DPError(f'x0 = {x0!r}: must be finite')
    N, get = _stage_source(stages)
    if N != solution.n_steps:
        raise DPError(f'stages has {N} steps, the solution {solution.n_steps}')
    xs = np.empty(N + 1)
    ctrl = np.full(N, -1, dtype=np.int32)
    cost = np.zeros(N)
    ctg = np.zeros(N)
    xs[0] = x0
    x = float(x0)
    for k in range(N):
        table = get(k)
        j, v = lookup(solution, table, k, x)
        if j < 0:
            interval = solution.feasible_interval(k)
            where = (f'the feasible interval of step {k} is [{interval[0]:.6g}, '
                     f'{interval[1]:.6g}]' if interval else f'step {k} has no feasible state')
            raise InfeasibleError(
                f'forward: at step {k} no control from x = {x!r} reaches a finite cost-to-go '
                f'({where})', step=k, solution=solution)
        c, d = _realised(table, grid, j, x)
        ctrl[k] = j
        cost[k] = c
        ctg[k] = v
        x = x + d
        xs[k + 1] = x
    return Trajectory(
        x=xs, control=ctrl, stage_cost=cost, cost_to_go=ctg, total_cost=float(cost.sum()),
        expected_cost=solution.value_at(0, x0),
        in_window=terminal.contains(x, SNAP_TOL * grid.dx))
