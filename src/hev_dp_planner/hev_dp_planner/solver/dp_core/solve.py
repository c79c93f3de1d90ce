"""The backward pass (:mod:`hev_dp_planner.solver.dp_core`, whose docstring explains the method)."""

from __future__ import annotations

import copy
import math
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator
from typing import Literal

import numpy as np

from hev_dp_planner.solver import dp_kernel
from hev_dp_planner.errors import DPError, TableError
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
    N, get = _checked_inputs(stages, grid, terminal, method, on_infeasible)
    bw = _Backward(N, grid, method == 'boundary_line')
    bw.terminal_condition(terminal)
    make = _Preparer(get, N, grid, bw)
    source: Iterator[_Prep]
    prefetcher: _Prefetcher | None = None
    if prefetch and N > 1:
        prefetcher = _Prefetcher(N, make)
        source = iter(prefetcher)
    else:
        source = (make(k) for k in range(N - 1, -1, -1))
    try:
        for p in source:
            bw.step(p)
            if progress is not None:
                progress(N - p.k, N)
    finally:
        if prefetcher is not None:
            prefetcher.close()
    solution = bw.solution(terminal, method, time.perf_counter() - t_start)
    if on_infeasible == 'raise':
        solution.raise_for_status()
    return solution


def _checked_inputs(stages: Stages, grid: DPGrid, terminal: TerminalWindow, method: str,
                    on_infeasible: str) -> tuple[int, Callable[[int], StageTable]]:
    """Phase 1: the arguments checked; the number of steps and the stage source."""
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
    return N, get


class _Backward:
    """The backward pass's arrays and its phases: the terminal condition, one update per
    step (with the boundary lines and the infeasibility report), and the solution."""

    def __init__(self, N: int, grid: DPGrid, boundary: bool) -> None:
        n_x = grid.n
        self.N, self.grid, self.boundary, self.n_x, self.h = N, grid, boundary, n_x, grid.dx
        self.V = np.full((N + 1, n_x), np.inf)
        self.pol = np.full((N, n_x), -1, dtype=np.int32)
        self.node_lo = np.full(N + 1, np.nan)
        self.node_hi = np.full(N + 1, np.nan)
        self.v_lo = np.full(N + 1, np.nan)
        self.v_hi = np.full(N + 1, np.nan)
        self.n_controls = np.zeros(N, dtype=np.int64)
        self.no_control: list[int] = []
        self.infeasible_from: int | None = None
        self.reason = ''
        self.st = _Stats()
        self.pos = np.arange(n_x, dtype=np.float64)

    @property
    def light(self) -> bool:
        """After infeasibility only the no-control report is kept (no hulls needed)."""
        return self.infeasible_from is not None

    def _fail(self, k: int, reason: str) -> None:
        self.infeasible_from, self.reason = k, reason

    def terminal_condition(self, terminal: TerminalWindow) -> None:
        """Phase 2: V_N exact, 0 inside the window (its ends the first boundary nodes)."""
        grid, h, n_x, N, pos = self.grid, self.h, self.n_x, self.N, self.pos
        aN = (terminal.lo - grid.x_min) / h
        bN = (terminal.hi - grid.x_min) / h
        if self.boundary:
            a, b = max(aN, 0.0), min(bN, float(n_x - 1))
            if a > b + SNAP_TOL:
                self._fail(N, f'the terminal window [{terminal.lo!r}, {terminal.hi!r}] does not '
                           f'intersect the state range [{grid.x_min!r}, {grid.x_last!r}]; move '
                           'the window or widen the grid')
            else:
                if a > b:
                    a = b = 0.5 * (a + b)
                self.V[N] = np.where((pos >= a - SNAP_TOL) & (pos <= b + SNAP_TOL), 0.0, np.inf)
                self.node_lo[N], self.node_hi[N], self.v_lo[N], self.v_hi[N] = a, b, 0.0, 0.0
        else:
            self.V[N] = np.where((pos >= aN - SNAP_TOL) & (pos <= bN + SNAP_TOL), 0.0, np.inf)
            self.node_lo[N], self.node_hi[N] = 0.0, n_x - 1.0
            self.v_lo[N], self.v_hi[N] = self.V[N, 0], self.V[N, -1]
            if not bool(np.isfinite(self.V[N]).any()):
                self._fail(N, f'naive method: no grid point lies inside the terminal window '
                           f'[{terminal.lo!r}, {terminal.hi!r}] (grid spacing {h!r}), so the '
                           'terminal cost is +inf at every grid state')

    def step(self, p: _Prep) -> None:
        """Phase 3, once per step from N-1 down: V_k and the policy on the grid, then the
        boundary lines of step k (or the report of why it cannot reach the window)."""
        k, n_x, h, grid = p.k, self.n_x, self.h, self.grid
        self.st.steps += 1
        self.n_controls[k] = p.n_u
        if p.empty:
            self.no_control.append(k)
            if self.infeasible_from is None:
                self._fail(k, f'step {k} has no feasible control (all {p.n_u} controls have '
                           'cost +inf): no trajectory can pass it')
        if self.infeasible_from is not None:
            return
        nodes = _Nodes(self.node_lo[k + 1], self.v_lo[k + 1], self.node_hi[k + 1],
                       self.v_hi[k + 1], self.V[k + 1])
        if p.two_d:
            self.st.two_d_steps += 1
            Vk, arg = _apply_2d(p, nodes, n_x)
        elif p.flat:
            self.st.flat_steps += 1
            Vk, arg = _apply_flat(p, nodes, n_x)
        else:
            Vk, arg = _apply_groups(p, nodes, n_x, self.st)
        self.V[k] = Vk
        self.pol[k] = arg.astype(np.int32)
        if not self.boundary:
            self.node_lo[k], self.node_hi[k], self.v_lo[k], self.v_hi[k] = \
                0.0, n_x - 1.0, Vk[0], Vk[-1]
            if not bool(np.isfinite(Vk).any()):
                self._fail(k, f'naive method: at step {k} no grid state has a control landing '
                           'on a finite interpolated cost-to-go')
            return
        a1, b1 = float(self.node_lo[k + 1]), float(self.node_hi[k + 1])
        ab = (_boundaries_2d(p, a1, b1, n_x) if p.two_d else
              (max(a1 - p.umax, 0.0), min(b1 - p.umin, float(n_x - 1))))
        if ab is None or ab[0] > ab[1] + SNAP_TOL:
            self._fail(k, _empty_interval_reason(k, grid, p, ab, a1, b1))
            return
        a, b = ab
        if a > b:
            a = b = 0.5 * (a + b)
        self.node_lo[k], self.node_hi[k] = a, b
        self.v_lo[k] = _boundary_value(p, nodes, a, Vk, n_x, p.top)
        self.v_hi[k] = _boundary_value(p, nodes, b, Vk, n_x, p.bot)
        if not (np.isfinite(Vk).any() or math.isfinite(self.v_lo[k])
                or math.isfinite(self.v_hi[k])):
            self._fail(k, f'at step {k} no state in the boundary-line interval '
                       f'[{grid.x_min + a * h:.6g}, {grid.x_min + b * h:.6g}] has a control '
                       'that lands on a finite cost-to-go (the controls are too coarse for the '
                       'window)')

    def solution(self, terminal: TerminalWindow, method: Method, seconds: float) -> DPSolution:
        """Phase 4: the steps that cannot reach the window cleared, the report."""
        f = self.infeasible_from
        if f is not None:
            self.V[:f + 1] = np.inf
            self.pol[:f + 1] = -1
            for arr in (self.node_lo, self.node_hi, self.v_lo, self.v_hi):
                arr[:f + 1] = np.nan
        x_low, x_high = _report_intervals(self.grid, self.V, self.node_lo, self.node_hi,
                                          self.boundary)
        no_control_steps = tuple(sorted(self.no_control))
        if f is None:
            message = 'optimal'
        else:
            message = (f'infeasible from step {f} (steps 0..{f} have no feasible state): '
                       f'{self.reason}')
            if no_control_steps:
                message += f'; steps without any feasible control: {list(no_control_steps)}'
        return DPSolution(
            grid=self.grid, terminal=terminal, method=method, value=self.V, policy=self.pol,
            x_low=x_low, x_high=x_high, node_low=self.node_lo, node_high=self.node_hi,
            value_low=self.v_lo, value_high=self.v_hi, no_control_steps=no_control_steps,
            infeasible_from=f, message=message, solve_seconds=seconds,
            n_controls=self.n_controls, stats=self.st.as_dict())


class _Preparer:
    """``make(k)``: step k's table built and pre-processed. A provider may return the same
    table object for several steps (the HEV problem does for equal route-speed pairs): its
    pre-processing, hulls included, is then reused, bounded by the numbers the kept ones
    hold (on a route without repeated steps they are never used again, and 1800
    preparations of 17 000 controls would fill the memory)."""

    def __init__(self, get: Callable[[int], StageTable], N: int, grid: DPGrid,
                 bw: _Backward) -> None:
        self.get, self.N, self.h, self.n_x, self.bw = get, N, grid.dx, grid.n, bw
        self.prepared: OrderedDict[int, tuple[StageTable, bool, _Prep]] = OrderedDict()
        self.held = 0
        self.first = True

    def __call__(self, k: int) -> _Prep:
        table = self.get(k)
        if self.first:  # the compiled kernel, if the problem pays for loading it
            self.first = False
            dp_kernel.consider(self.N, table.n_controls)
        groups = not self.bw.light
        hit = self.prepared.get(id(table))
        if hit is not None and hit[0] is table and hit[1] == groups:
            self.prepared.move_to_end(id(table))
            prep = copy.copy(hit[2])
            prep.k = k
            return prep
        prep = _prepare(k, table, self.h, self.n_x, groups)
        self.prepared[id(table)] = (table, groups, prep)
        self.held += _held(table, prep)
        while self.held > _PREPARED_MAX_ELEMENTS and len(self.prepared) > 1:
            _, (t_old, _, p_old) = self.prepared.popitem(last=False)
            self.held -= _held(t_old, p_old)
        return prep


def _held(table: StageTable, prep: _Prep) -> int:
    return 6 * int(prep.J.size) + (table.cost.size if prep.two_d else 0)


def _boundary_value(p: _Prep, nodes: _Nodes, a: float, Vk: FloatArray, n_x: int,
                    subset: IntArray | None) -> float:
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
