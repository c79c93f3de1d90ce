"""Reference DP solver, written for clarity, not speed: the yardstick of :mod:`dp_core`.

It solves the same problem as :func:`hev_dp_planner.solver.dp_core.solve` with plain loops over
every step, every grid state and every control, and an explicit scalar linear
interpolation over the same nodes (boundary-line nodes, or the grid for ``'naive'``), with
the same rules (see :mod:`hev_dp_planner.solver.dp_core`):

* a target farther than ``SNAP_TOL`` grid spacings outside the node range costs ``+inf``;
* a target within ``SNAP_TOL`` of a node takes the node value;
* otherwise linear interpolation between the two neighbouring nodes, ``+inf`` if either
  is ``+inf``;
* ties go to the lower control index (strict ``<`` while scanning ``j`` upwards).

The boundary lines are computed in state units, independently of the fast solver's
grid-position arithmetic. Only the data classes are shared with :mod:`dp_core`.
Cost: ``O(N n_x n_u log n_x)`` Python operations; use it for tests and small benchmarks.
"""

from __future__ import annotations

import bisect
import math
import time
from collections.abc import Callable

import numpy as np

from hev_dp_planner.solver.dp_core import (SNAP_TOL, DPGrid, DPSolution, Method, StageTable, Stages,
                                           TerminalWindow, _stage_source)
from hev_dp_planner.errors import DPError, TableError

__all__ = ['reference_solve', 'reference_q_values', 'reference_nodes', 'interp_nodes']

INF = math.inf


def interp_nodes(P: list[float], W: list[float], q: float) -> float:
    """Linear interpolation of node values ``W`` at positions ``P`` (ascending) at ``q``.

    Args:
        P, W (list of float):
            Node positions (grid-position units) and values (``inf`` allowed).
        q (float):
            Query position.

    Returns:
        float:
            The interpolated value with the module's exact rules.
    """
    if not P:
        return INF
    if q < P[0] - SNAP_TOL or q > P[-1] + SNAP_TOL:
        return INF
    # The node just left of q (or the first), and the one right of it.
    s = bisect.bisect_right(P, q) - 1
    s = min(max(s, 0), max(len(P) - 2, 0))
    if abs(q - P[s]) <= SNAP_TOL or q <= P[s]:
        return W[s]
    if len(P) == 1:
        return INF
    if P[s + 1] - q <= SNAP_TOL:
        return W[s + 1]
    left, right = W[s], W[s + 1]
    if math.isinf(left) or math.isinf(right):
        return INF
    w = (q - P[s]) / (P[s + 1] - P[s])
    return left + w * (right - left)


def _nodes(x_low: float, v_low: float, x_high: float, v_high: float, V_next: list[float],
           grid: DPGrid) -> tuple[list[float], list[float]]:
    """Nodes of V_{k+1}: the boundary nodes and the grid points strictly between them."""
    if math.isnan(x_low) or math.isnan(x_high) or x_low > x_high:
        return [], []
    a = (x_low - grid.x_min) / grid.dx
    b = (x_high - grid.x_min) / grid.dx
    if a == b:
        return [a], [v_low]
    P = [a]
    W = [v_low]
    for i in range(grid.n):
        if a + SNAP_TOL < i < b - SNAP_TOL:
            P.append(float(i))
            W.append(V_next[i])
    P.append(b)
    W.append(v_high)
    return P, W


def reference_nodes(solution: DPSolution, k: int) -> tuple[list[float], list[float]]:
    """Interpolation nodes ``(P, W)`` of ``V_k`` of a solution, built as this module does."""
    return _nodes(float(solution.grid.x_min + solution.node_low[k] * solution.grid.dx),
                  float(solution.value_low[k]),
                  float(solution.grid.x_min + solution.node_high[k] * solution.grid.dx),
                  float(solution.value_high[k]), list(solution.value[k]), solution.grid)


def _table_at(table: StageTable, grid: DPGrid, x: float, j: int) -> tuple[float, float]:
    """Cost and state change of control j at state x (linear in x between grid states)."""
    if not table.state_dependent:
        return float(table.cost[j]), float(table.dx[j])
    q = (x - grid.x_min) / grid.dx
    if q < -SNAP_TOL or q > grid.n - 1 + SNAP_TOL:
        return INF, 0.0
    i0 = min(max(int(math.floor(q)), 0), grid.n - 1)
    t = q - i0
    if t <= SNAP_TOL or i0 == grid.n - 1:
        c, d = float(table.cost[i0, j]), float(table.dx[i0, j])
    elif t >= 1.0 - SNAP_TOL:
        c, d = float(table.cost[i0 + 1, j]), float(table.dx[i0 + 1, j])
    else:
        c0, c1 = float(table.cost[i0, j]), float(table.cost[i0 + 1, j])
        if math.isinf(c0) or math.isinf(c1):
            return INF, 0.0
        c = (1.0 - t) * c0 + t * c1
        d = (1.0 - t) * float(table.dx[i0, j]) + t * float(table.dx[i0 + 1, j])
    if math.isinf(c):
        return INF, 0.0
    return c, d


def reference_q_values(table: StageTable, grid: DPGrid, P: list[float], W: list[float],
                       x: float) -> list[float]:
    """``cost_j(x) + V_{k+1}(x + dx_j(x))`` for every control ``j`` (``inf`` if infeasible)."""
    out = []
    for j in range(table.n_controls):
        c, d = _table_at(table, grid, x, j)
        if math.isinf(c):
            out.append(INF)
            continue
        q = (x + d - grid.x_min) / grid.dx
        out.append(c + interp_nodes(P, W, q))
    return out


def _bellman(table: StageTable, grid: DPGrid, P: list[float], W: list[float],
             x: float) -> tuple[int, float]:
    best, arg = INF, -1
    for j, v in enumerate(reference_q_values(table, grid, P, W, x)):
        if v < best:
            best, arg = v, j
    return arg, best


def _lowest_reaching(table: StageTable, grid: DPGrid, target: float) -> float | None:
    """Lowest x in [x_min, x_last] with max_j x + dx_j(x) >= target (2-D tables)."""
    xs = grid.points
    n = grid.n
    first = None
    for i in range(n):
        best = -INF
        for j in range(table.n_controls):
            if math.isfinite(table.cost[i, j]):
                best = max(best, xs[i] + table.dx[i, j])
        if best >= target:
            first = i
            break
    if first is None:
        return None
    if first == 0:
        return float(xs[0])
    # Inside the cell below, x + dx_j(x) is linear for controls feasible at both ends.
    lowest = float(xs[first])
    for j in range(table.n_controls):
        if math.isfinite(table.cost[first - 1, j]) and math.isfinite(table.cost[first, j]):
            y0 = xs[first - 1] + table.dx[first - 1, j]
            y1 = xs[first] + table.dx[first, j]
            if y1 >= target:
                t = (target - y0) / (y1 - y0)
                lowest = min(lowest, float(xs[first - 1] + t * grid.dx))
    return lowest


def _highest_reaching(table: StageTable, grid: DPGrid, target: float) -> float | None:
    """Highest x in [x_min, x_last] with min_j x + dx_j(x) <= target (2-D tables)."""
    xs = grid.points
    n = grid.n
    last = None
    for i in range(n - 1, -1, -1):
        best = INF
        for j in range(table.n_controls):
            if math.isfinite(table.cost[i, j]):
                best = min(best, xs[i] + table.dx[i, j])
        if best <= target:
            last = i
            break
    if last is None:
        return None
    if last == n - 1:
        return float(xs[n - 1])
    highest = float(xs[last])
    for j in range(table.n_controls):
        if math.isfinite(table.cost[last, j]) and math.isfinite(table.cost[last + 1, j]):
            y0 = xs[last] + table.dx[last, j]
            y1 = xs[last + 1] + table.dx[last + 1, j]
            if y0 <= target:
                t = (target - y0) / (y1 - y0)
                highest = max(highest, float(xs[last] + t * grid.dx))
    return highest


def reference_solve(stages: Stages, grid: DPGrid, terminal: TerminalWindow,
                    method: Method = 'boundary_line',
                    progress: Callable[[int, int], None] | None = None) -> DPSolution:
    """Solve the DP with explicit loops (same outputs as :func:`dp_core.solve`).

    Args:
        stages, grid, terminal, method, progress:
            As for :func:`hev_dp_planner.solver.dp_core.solve`.

    Returns:
        DPSolution:
            ``stats`` is empty; ``message`` is ``'optimal'`` or names the infeasible step.
    """
    t0 = time.perf_counter()
    if method not in ('boundary_line', 'naive'):
        raise DPError(f"method = {method!r}: use 'boundary_line' or 'naive'")
    N, get = _stage_source(stages)
    if N < 1:
        raise TableError('stages', 'no steps (N = 0)')
    n = grid.n
    h = grid.dx
    xs = [grid.x_min + i * h for i in range(n)]
    x_last = xs[-1]
    tol_x = SNAP_TOL * h
    V = np.full((N + 1, n), INF)
    pol = np.full((N, n), -1, dtype=np.int32)
    x_lo = np.full(N + 1, np.nan)
    x_hi = np.full(N + 1, np.nan)
    v_lo = np.full(N + 1, np.nan)
    v_hi = np.full(N + 1, np.nan)
    n_controls = np.zeros(N, dtype=np.int64)
    no_control: list[int] = []
    infeasible_from: int | None = None

    # Terminal step: V_N = 0 inside the window.
    if method == 'boundary_line':
        lo = max(terminal.lo, grid.x_min)
        hi = min(terminal.hi, x_last)
        if lo > hi + tol_x:
            infeasible_from = N
        else:
            if lo > hi:
                lo = hi = 0.5 * (lo + hi)
            for i in range(n):
                if lo - tol_x <= xs[i] <= hi + tol_x:
                    V[N, i] = 0.0
            x_lo[N], x_hi[N], v_lo[N], v_hi[N] = lo, hi, 0.0, 0.0
    else:
        for i in range(n):
            if terminal.lo - tol_x <= xs[i] <= terminal.hi + tol_x:
                V[N, i] = 0.0
        x_lo[N], x_hi[N], v_lo[N], v_hi[N] = grid.x_min, x_last, V[N, 0], V[N, n - 1]
        if not np.isfinite(V[N]).any():
            infeasible_from = N

    for k in range(N - 1, -1, -1):
        table = get(k)
        if table.state_dependent and table.cost.shape[0] != n:
            raise TableError('cost', f'{table.cost.shape[0]} rows for {n} grid states', step=k)
        n_controls[k] = table.n_controls
        if not np.isfinite(table.cost).any():
            no_control.append(k)
            if infeasible_from is None:
                infeasible_from = k
        if infeasible_from is not None:
            if progress is not None:
                progress(N - k, N)
            continue
        P, W = _nodes(x_lo[k + 1], v_lo[k + 1], x_hi[k + 1], v_hi[k + 1], list(V[k + 1]), grid)
        for i in range(n):
            pol[k, i], V[k, i] = _bellman(table, grid, P, W, xs[i])
        if method == 'boundary_line':
            if table.state_dependent:
                low = _lowest_reaching(table, grid, x_lo[k + 1])
                high = _highest_reaching(table, grid, x_hi[k + 1])
            else:
                feasible = np.isfinite(table.cost)
                dmax = float(table.dx[feasible].max())
                dmin = float(table.dx[feasible].min())
                low = max(grid.x_min, x_lo[k + 1] - dmax)
                high = min(x_last, x_hi[k + 1] - dmin)
            if low is None or high is None or low > high + tol_x:
                infeasible_from = k
            else:
                if low > high:
                    low = high = 0.5 * (low + high)
                x_lo[k], x_hi[k] = low, high
                v_lo[k] = _bellman(table, grid, P, W, low)[1]
                v_hi[k] = _bellman(table, grid, P, W, high)[1]
                if not (np.isfinite(V[k]).any() or math.isfinite(v_lo[k])
                        or math.isfinite(v_hi[k])):
                    infeasible_from = k
        else:
            x_lo[k], x_hi[k], v_lo[k], v_hi[k] = grid.x_min, x_last, V[k, 0], V[k, n - 1]
            if not np.isfinite(V[k]).any():
                infeasible_from = k
        if progress is not None:
            progress(N - k, N)

    node_lo = (x_lo - grid.x_min) / h
    node_hi = (x_hi - grid.x_min) / h
    if infeasible_from is not None:
        V[:infeasible_from + 1] = INF
        pol[:infeasible_from + 1] = -1
        for arr in (x_lo, x_hi, v_lo, v_hi, node_lo, node_hi):
            arr[:infeasible_from + 1] = np.nan
    if method == 'naive':  # report the span of finite cost-to-go, as dp_core does
        x_lo = np.full(N + 1, np.nan)
        x_hi = np.full(N + 1, np.nan)
        for k in range(N + 1):
            fin = [i for i in range(n) if math.isfinite(V[k, i])]
            if fin:
                x_lo[k], x_hi[k] = xs[fin[0]], xs[fin[-1]]
    message = 'optimal' if infeasible_from is None else f'infeasible from step {infeasible_from}'
    return DPSolution(
        grid=grid, terminal=terminal, method=method, value=V, policy=pol,
        x_low=x_lo, x_high=x_hi, node_low=node_lo, node_high=node_hi,
        value_low=v_lo, value_high=v_hi, no_control_steps=tuple(sorted(no_control)),
        infeasible_from=infeasible_from, message=message,
        solve_seconds=time.perf_counter() - t0, n_controls=n_controls, stats={})
