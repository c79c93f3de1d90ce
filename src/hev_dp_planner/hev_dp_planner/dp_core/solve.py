"""The backward pass (:mod:`hev_dp_planner.dp_core`, whose docstring explains the method)."""

from __future__ import annotations

import copy
import math
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator
from typing import Literal

import numpy as np

from .. import dp_kernel
from ..errors import DPError, TableError
from ._base import _PREPARED_MAX_ELEMENTS, SNAP_TOL, FloatArray, IntArray, Method
from .bellman import _bellman_at, _boundaries_2d
from .inputs import DPGrid, Stages, StageTable, TerminalWindow
from .nodes import _Nodes
from .prepare import _Prep, _prepare
from .results import DPSolution
from .stages import _Prefetcher, _stage_source
from .update import _apply_2d, _apply_flat, _apply_groups, _Stats


def solve(stages: Stages, grid: DPGrid, terminal: TerminalWindow,
          method: Method = 'boundary_line',
          progress: Callable[[int, int], None] | None = None, *,
          on_infeasible: Literal['return', 'raise'] = 'return',
          prefetch: bool = False) -> DPSolution:
    """Solve the DP backwards on the grid.

    Parameters
    ----------
    stages : sequence of StageTable or StageProvider
        One table per step ``k = 0..N-1`` (``N >= 1``); ``stage(k)`` is called once per step.
    grid : DPGrid
        State grid.
    terminal : TerminalWindow
        Terminal constraint on ``x(N)``.
    method : {'boundary_line', 'naive'}, default 'boundary_line'
        ``'boundary_line'``: DPM's boundary-line method (exact terminal window for any grid
        spacing). ``'naive'``: ``+inf`` terminal cost at grid points outside the window and
        plain grid interpolation (kept to demonstrate its failure).
    progress : callable(done, total), optional
        Called after each step with the number of steps done and ``N``.
    on_infeasible : {'return', 'raise'}, default 'return'
        ``'raise'`` raises :class:`InfeasibleError` (carrying the solution) when no state at
        step 0 can reach the window; ``'return'`` reports it in the solution.
    prefetch : bool, default False
        Build (``stage(k)``) and pre-process the table of step ``k-1`` in one background
        thread while step ``k`` is updated. Only worth it for a provider whose ``stage(k)``
        spends its time in large numpy operations or I/O (which release the GIL); with
        17 000 controls per step it measured neither faster nor slower on 2 cores.

    Returns
    -------
    DPSolution
        Cost-to-go, policy, feasible intervals and the infeasibility report.

    Raises
    ------
    TableError
        A stage table is invalid or does not fit the grid (names the step).
    InfeasibleError
        Only with ``on_infeasible='raise'``.
    DPError
        For an unknown method or no steps.
    """
    t_start = time.perf_counter()
    if method not in ('boundary_line', 'naive'):
        raise DPError(f"method = {method!r}: use 'boundary_line' or 'naive'")
    if on_infeasible not in ('return', 'raise'):
        raise DPError(f"on_infeasible = {on_infeasible!r}: use 'return' or 'raise'")
    if not isinstance(grid, DPGrid):
        raise DPError(f'grid: got {type(grid).__name__}, expected DPGrid')
    if not isinstance(terminal, TerminalWindow):
        raise DPError(f'terminal: got {type(terminal).__name__}, expected TerminalWindow')
    N, get = _stage_source(stages)
    if N < 1:
        raise TableError('stages', 'no steps (N = 0); give at least one stage table')
    n_x = grid.n
    h = grid.dx
    boundary = method == 'boundary_line'

    V = np.full((N + 1, n_x), np.inf)
    pol = np.full((N, n_x), -1, dtype=np.int32)
    node_lo = np.full(N + 1, np.nan)
    node_hi = np.full(N + 1, np.nan)
    v_lo = np.full(N + 1, np.nan)
    v_hi = np.full(N + 1, np.nan)
    n_controls = np.zeros(N, dtype=np.int64)
    no_control: list[int] = []
    infeasible_from: int | None = None
    reason = ''
    st = _Stats()
    pos = np.arange(n_x, dtype=np.float64)

    # Terminal condition (exact: V_N = 0 inside the window).
    aN = (terminal.lo - grid.x_min) / h
    bN = (terminal.hi - grid.x_min) / h
    if boundary:
        a, b = max(aN, 0.0), min(bN, float(n_x - 1))
        if a > b + SNAP_TOL:
            infeasible_from = N
            reason = (f'the terminal window [{terminal.lo!r}, {terminal.hi!r}] does not '
                      f'intersect the state range [{grid.x_min!r}, {grid.x_last!r}]; move the '
                      'window or widen the grid')
        else:
            if a > b:
                a = b = 0.5 * (a + b)
            V[N] = np.where((pos >= a - SNAP_TOL) & (pos <= b + SNAP_TOL), 0.0, np.inf)
            node_lo[N], node_hi[N], v_lo[N], v_hi[N] = a, b, 0.0, 0.0
    else:
        V[N] = np.where((pos >= aN - SNAP_TOL) & (pos <= bN + SNAP_TOL), 0.0, np.inf)
        node_lo[N], node_hi[N], v_lo[N], v_hi[N] = 0.0, n_x - 1.0, V[N, 0], V[N, -1]
        if not bool(np.isfinite(V[N]).any()):
            infeasible_from = N
            reason = (f'naive method: no grid point lies inside the terminal window '
                      f'[{terminal.lo!r}, {terminal.hi!r}] (grid spacing {h!r}), so the '
                      'terminal cost is +inf at every grid state')

    light = [infeasible_from is not None]  # after infeasibility only the no-control report

    # a provider may return the same table object for several steps (the HEV problem does
    # for equal route-speed pairs): its pre-processing, hulls included, is then reused
    # (bounded by the numbers they hold: on a route without repeated steps they are never
    # used again, and 1800 preparations of 17 000 controls would fill the memory)
    prepared: OrderedDict[int, tuple[StageTable, bool, _Prep]] = OrderedDict()
    held = [0]

    first = [True]

    def make(k: int) -> _Prep:
        table = get(k)
        if first[0]:  # the compiled kernel, if the problem pays for loading it
            first[0] = False
            dp_kernel.consider(N, table.n_controls)
        groups = not light[0]
        hit = prepared.get(id(table))
        if hit is not None and hit[0] is table and hit[1] == groups:
            prepared.move_to_end(id(table))
            prep = copy.copy(hit[2])
            prep.k = k
            return prep
        prep = _prepare(k, table, h, n_x, groups)
        prepared[id(table)] = (table, groups, prep)
        held[0] += 6 * int(prep.J.size) + (table.cost.size if prep.two_d else 0)
        while held[0] > _PREPARED_MAX_ELEMENTS and len(prepared) > 1:
            _, (t_old, _, p_old) = prepared.popitem(last=False)
            held[0] -= 6 * int(p_old.J.size) + (t_old.cost.size if p_old.two_d else 0)
        return prep

    source: Iterator[_Prep]
    prefetcher: _Prefetcher | None = None
    if prefetch and N > 1:
        prefetcher = _Prefetcher(N, make)
        source = iter(prefetcher)
    else:
        source = (make(k) for k in range(N - 1, -1, -1))
    try:
        for p in source:
            k = p.k
            st.steps += 1
            n_controls[k] = p.n_u
            if p.empty:
                no_control.append(k)
            if infeasible_from is None and p.empty:
                infeasible_from = k
                reason = (f'step {k} has no feasible control (all {p.n_u} controls have cost '
                          '+inf): no trajectory can pass it')
            if infeasible_from is not None:
                light[0] = True
                if progress is not None:
                    progress(N - k, N)
                continue
            nodes = _Nodes(node_lo[k + 1], v_lo[k + 1], node_hi[k + 1], v_hi[k + 1], V[k + 1])
            if p.two_d:
                st.two_d_steps += 1
                Vk, arg = _apply_2d(p, nodes, n_x)
            elif p.flat:
                st.flat_steps += 1
                Vk, arg = _apply_flat(p, nodes, n_x)
            else:
                Vk, arg = _apply_groups(p, nodes, n_x, st)
            V[k] = Vk
            pol[k] = arg.astype(np.int32)
            if boundary:
                a1, b1 = float(node_lo[k + 1]), float(node_hi[k + 1])
                if p.two_d:
                    ab = _boundaries_2d(p, a1, b1, n_x)
                else:
                    ab = (max(a1 - p.umax, 0.0), min(b1 - p.umin, float(n_x - 1)))
                if ab is None or ab[0] > ab[1] + SNAP_TOL:
                    infeasible_from = k
                    reason = _empty_interval_reason(k, grid, p, ab, a1, b1)
                else:
                    a, b = ab
                    if a > b:
                        a = b = 0.5 * (a + b)
                    node_lo[k], node_hi[k] = a, b
                    v_lo[k] = _boundary_value(p, nodes, a, Vk, n_x, p.top)
                    v_hi[k] = _boundary_value(p, nodes, b, Vk, n_x, p.bot)
                    if not (np.isfinite(Vk).any() or math.isfinite(v_lo[k])
                            or math.isfinite(v_hi[k])):
                        infeasible_from = k
                        reason = (f'at step {k} no state in the boundary-line interval '
                                  f'[{grid.x_min + a * h:.6g}, {grid.x_min + b * h:.6g}] has a '
                                  'control that lands on a finite cost-to-go (the controls are '
                                  'too coarse for the window)')
            else:
                node_lo[k], node_hi[k], v_lo[k], v_hi[k] = 0.0, n_x - 1.0, Vk[0], Vk[-1]
                if not bool(np.isfinite(Vk).any()):
                    infeasible_from = k
                    reason = (f'naive method: at step {k} no grid state has a control landing '
                              'on a finite interpolated cost-to-go')
            if progress is not None:
                progress(N - k, N)
    finally:
        if prefetcher is not None:
            prefetcher.close()

    if infeasible_from is not None:
        V[:infeasible_from + 1] = np.inf
        pol[:infeasible_from + 1] = -1
        node_lo[:infeasible_from + 1] = np.nan
        node_hi[:infeasible_from + 1] = np.nan
        v_lo[:infeasible_from + 1] = np.nan
        v_hi[:infeasible_from + 1] = np.nan
    x_low, x_high = _report_intervals(grid, V, node_lo, node_hi, boundary)
    no_control_steps = tuple(sorted(no_control))
    if infeasible_from is None:
        message = 'optimal'
    else:
        message = (f'infeasible from step {infeasible_from} (steps 0..{infeasible_from} have '
                   f'no feasible state): {reason}')
        if no_control_steps:
            message += f'; steps without any feasible control: {list(no_control_steps)}'
    solution = DPSolution(
        grid=grid, terminal=terminal, method=method, value=V, policy=pol,
        x_low=x_low, x_high=x_high, node_low=node_lo, node_high=node_hi,
        value_low=v_lo, value_high=v_hi, no_control_steps=no_control_steps,
        infeasible_from=infeasible_from, message=message,
        solve_seconds=time.perf_counter() - t_start, n_controls=n_controls,
        stats=st.as_dict())
    if on_infeasible == 'raise':
        solution.raise_for_status()
    return solution


def _boundary_value(p: _Prep, nodes: _Nodes, a: float, Vk: FloatArray, n_x: int,
                    subset: IntArray) -> float:
    """Cost-to-go at a boundary position (the grid value when it is a grid point)."""
    if a == math.floor(a) and 0 <= a <= n_x - 1:
        return float(Vk[int(a)])
    if p.two_d:
        return _bellman_at(p, nodes, a, n_x)[1]
    # Only the extreme controls (subset) can keep a boundary state inside the interval.
    return _bellman_at(p, nodes, a, n_x, subset)[1]


def _empty_interval_reason(k: int, grid: DPGrid, p: _Prep, ab: tuple[float, float] | None,
                           a1: float, b1: float) -> str:
    h = grid.dx
    nxt = (f'from step {k + 1} the window is reachable only from '
           f'[{grid.x_min + a1 * h:.6g}, {grid.x_min + b1 * h:.6g}]')
    if p.two_d:
        return (f'no state in [{grid.x_min!r}, {grid.x_last!r}] can reach the terminal window '
                f'from step {k}: {nxt}, and no control of step {k} gets there')
    lo = grid.x_min + (a1 - p.umax) * h
    hi = grid.x_min + (b1 - p.umin) * h
    return (f'no state in [{grid.x_min!r}, {grid.x_last!r}] can reach the terminal window from '
            f'step {k}: {nxt}, and the controls of step {k} change the state by '
            f'[{p.umin * h:.6g}, {p.umax * h:.6g}], which needs x(k) in [{lo:.6g}, {hi:.6g}]')


def _report_intervals(grid: DPGrid, V: FloatArray, node_lo: FloatArray, node_hi: FloatArray,
                      boundary: bool) -> tuple[FloatArray, FloatArray]:
    n_rows = V.shape[0]
    x_low = np.full(n_rows, np.nan)
    x_high = np.full(n_rows, np.nan)
    if boundary:
        ok = ~np.isnan(node_lo)
        x_low[ok] = grid.x_min + node_lo[ok] * grid.dx
        x_high[ok] = grid.x_min + node_hi[ok] * grid.dx
        return x_low, x_high
    pts = grid.points
    for k in range(n_rows):
        fin = np.flatnonzero(np.isfinite(V[k]))
        if fin.size:
            x_low[k] = pts[fin[0]]
            x_high[k] = pts[fin[-1]]
    return x_low, x_high
