"""Generic, exact and fast one-dimensional dynamic programming on stage tables.

The solver knows nothing about vehicles. A problem is a sequence of ``N`` stage tables,
one per step ``k = 0..N-1``: for every candidate control ``j`` of the step, the stage cost
``cost[j]`` (``+inf`` where the control is infeasible) and the state change ``dx[j]`` over
the step, so that ``x(k+1) = x(k) + dx[j]``. Tables of shape ``(n_u,)`` do not depend on the
state; tables of shape ``(n_x, n_u)`` are given at the grid states and are evaluated in
between by linear interpolation in ``x`` (an entry is infeasible between two grid states
unless it is feasible at both). The number of controls may differ from step to step.

Problem (the paper's (38)-(39) with ``x = SoC``)::

    V_N(x) = 0 if lo <= x <= hi else +inf                        (terminal window)
    V_k(x) = min_j  cost_k[j](x) + V_{k+1}(x + dx_k[j](x)),   k = N-1..0

on a uniform grid ``x_i = x_min + i h`` (:class:`DPGrid`); the state must stay in
``[x_min, x_last]`` with ``x_last`` the last grid point.

Interpolation of the cost-to-go, and the boundary-line method
--------------------------------------------------------------
``V_{k+1}`` is known at a set of *nodes* and interpolated linearly between them. With
``method='naive'`` the nodes are the grid points (the terminal cost is ``+inf`` at grid
points outside the window): when the window (width 0.01) is narrower than the spacing
(0.1) no grid point lies in it and every state is infeasible; on a finer grid the
interpolation between a finite node and a ``+inf`` node is ``+inf``, which shrinks the
feasible set by a cell at each step near the boundary and biases the solution. It is kept
to show that failure.

``method='boundary_line'`` (default) implements the boundary-line method of DPM
(Sundstrom, Ambuhl, Guzzella 2010, "On implementation of dynamic programming for optimal
control problems with final state constraints", Oil Gas Sci. Technol. 65(1)):

1. Backwards from ``x_low(N) = max(lo, x_min)``, ``x_high(N) = min(hi, x_last)``, compute the
   lowest and highest states from which the window can still be reached. For
   state-independent tables (extremes over the feasible controls of step k)::

       x_low(k)  = max(x_min,  x_low(k+1)  - max_j dx_j)
       x_high(k) = min(x_last, x_high(k+1) - min_j dx_j)

   For state-dependent tables ``x_low(k)`` is the lowest ``x`` with
   ``max_j x + dx_j(x) >= x_low(k+1)``; with tables linear in ``x`` between grid states it is
   found exactly, cell by cell, as the root of a linear equation (``x_high`` likewise).
   An empty interval (``x_low > x_high``) makes the problem infeasible from that step on.
2. The cost-to-go along the boundary lines, ``V_low(k) = V_k(x_low(k))`` and
   ``V_high(k) = V_k(x_high(k))``, is the same Bellman minimisation evaluated at that
   (off-grid) state.
3. Interpolating ``V_{k+1}`` at a target ``x + dx_j`` uses as nodes the two boundary nodes
   ``(x_low(k+1), V_low)``, ``(x_high(k+1), V_high)`` and the grid points strictly inside
   ``(x_low(k+1), x_high(k+1))``; outside the interval the cost is ``+inf``. At the last
   step the nodes carry the exact terminal condition ``V_N = 0`` inside the window.

Exact rules shared by every evaluation (fast path, off-grid look-up, reference solver),
in grid-position units ``p = (x - x_min) / h`` and with ``SNAP_TOL = 1e-9``:
a target farther than ``SNAP_TOL`` outside ``[p_low, p_high]`` costs ``+inf``; a target within
``SNAP_TOL`` of a node takes the node value (so trajectories that ride a boundary line, or
land on a grid point, are not lost to round-off); otherwise the value is linear between the
two neighbouring nodes and ``+inf`` if either node is ``+inf`` (no ``0 * inf``).
Ties between controls of equal total cost go to the lower control index.

Fast exact reduction (state-independent tables)
-----------------------------------------------
With uniform spacing, the target of grid state ``i`` under control ``j`` is the grid position
``i + n_j + f_j`` with ``n_j = floor(dx_j / h)`` and ``f_j in [0, 1)`` independent of ``i``.
Controls are grouped by ``n_j``. For a state whose targets in group ``n`` all fall in one
linear piece of the interpolant (always the case for a cell between two grid nodes, since
``f < 1``), the value is ``a_i + cost_j + f_j beta_i`` with ``beta_i`` the slope of that piece,
so ``min_j (cost_j + f_j beta_i)`` is attained on the lower convex hull of the points
``(f_j, cost_j)`` of the group. A group's hull is built once per step, when first needed:
a few vectorised quickhull levels drop every point above the chain of vertices found so
far, the survivors are sorted, reduced to Pareto records and closed by a monotone chain
(typically 10-30 points out of thousands). All states are then answered by a binary
search of ``-beta_i`` in the hull's edge slopes. The few states whose targets straddle a
boundary node are evaluated by brute force over their group. A group queried for at most
16 states (always on the coarse grid, and near the end of a route where the feasible
interval is narrow) is minimised directly instead, which is cheaper than building its hull
(about 0.3 ms for 8 500 points); both are exact. State-dependent tables use a vectorised
``(n_x, n_u)`` evaluation in cache-sized blocks.

The stage tables are requested lazily: ``stage(k)`` is called exactly once per step and
solve, from ``k = N-1`` down to 0 (with ``prefetch=True`` from one background thread, one
step ahead). Only the ``(N+1, n_x)`` cost-to-go and the ``(N, n_x)`` policy are stored.

Measured with ``benchmarks/bench_dp_core.py`` (2 cores, numpy 2.4, N = 1181 steps,
n_u = 17 000 controls per step, table building not counted): about 2 s for n_x = 99 and
1 s for n_x = 10; state-dependent tables about 50-70 ms per step at n_x = 99.

Closed loop: :func:`lookup` re-evaluates the Bellman minimisation at a measured, off-grid
state with the stored ``V_{k+1}`` (about a millisecond for 17 000 controls);
:func:`forward` simulates with continuous state by calling it at every step.
"""

from __future__ import annotations

import copy
from collections import OrderedDict

import bisect
import math
import queue
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, Union, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from . import dp_kernel
from .errors import DPError, GridError, InfeasibleError, TableError

__all__ = [
    'SNAP_TOL',
    'Method',
    'StageTable',
    'StageProvider',
    'Stages',
    'DPGrid',
    'TerminalWindow',
    'DPSolution',
    'Trajectory',
    'solve',
    'lookup',
    'forward',
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

SNAP_TOL: float = 1e-9
"""Snap tolerance in grid-position units (a fraction of the grid spacing)."""

Method = Literal['boundary_line', 'naive']

_MAX_GRID_POINTS = 1_000_000
_DIRECT_MAX_STATES = 16  # up to this many states a direct minimum beats the hull
_HULL_MIN_POINTS = 48  # groups smaller than this are minimised directly
_MAX_GROUPS = 64  # more offset groups than this: flat brute force
_CHUNK_ELEMENTS = 1 << 16  # elements per brute-force block (cache-sized; 2x faster than 1M)
_BOUNDARY_CANDIDATE_TOL = 16.0 * SNAP_TOL
_SMALL_HULL = 48  # at most this many points: the hull is built by sorting
_PY_CHAIN_MAX = 192  # up to this many sorted points a Python monotone chain is fastest
_SMALL_SUBSET = 8  # boundary values over this few controls are evaluated in Python
_PREPARED_MAX_ELEMENTS = 24_000_000  # prepared tables kept for steps that share one
_FLAT_MAX_CONTROLS = 8  # this few feasible controls: one interpolation for every state


# ---------------------------------------------------------------------------------------
# Inputs
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class StageTable:
    """Cost and state change of every candidate control at one step.

    Parameters
    ----------
    cost : ndarray, shape (n_u,) or (n_x, n_u)
        Stage cost of each control (any unit, e.g. g); ``+inf`` marks an infeasible control.
        NaN and ``-inf`` are rejected. A 2-D table gives the cost at every grid state.
    dx : ndarray, same shape as ``cost``
        State change over the step (e.g. SoC(k+1) - SoC(k)). Must be finite where ``cost``
        is finite; ignored where ``cost`` is ``+inf``.

    Raises
    ------
    TableError
        On a shape mismatch, no controls, NaN / ``-inf`` cost or non-finite ``dx`` of a
        feasible control.

    Notes
    -----
    The arrays are converted to ``float64`` without copying when possible and must be
    treated as read-only afterwards.
    """

    cost: FloatArray
    dx: FloatArray

    def __post_init__(self) -> None:
        cost = np.asarray(self.cost, dtype=np.float64)
        dx = np.asarray(self.dx, dtype=np.float64)
        if cost.ndim not in (1, 2):
            raise TableError(
                'cost', f'shape {cost.shape}: expected (n_u,) for a state-independent table '
                'or (n_x, n_u) for a state-dependent one')
        if dx.shape != cost.shape:
            raise TableError(
                'dx', f'shape {dx.shape} differs from cost shape {cost.shape}; give one state '
                'change per cost entry')
        if cost.shape[-1] == 0:
            raise TableError(
                'cost', 'no controls (n_u = 0); give at least one control (an infeasible one '
                'has cost +inf)')
        if not bool((cost > -np.inf).all()):  # NaN or -inf
            flat = int(np.flatnonzero(~(cost.ravel() > -np.inf))[0])
            where = _format_index(np.unravel_index(flat, cost.shape))
            raise TableError(
                'cost', f'cost{where} = {float(cost.ravel()[flat])!r}; costs must be finite '
                'or +inf (mark an infeasible control with +inf)')
        finite = np.isfinite(cost)
        bad = finite & ~np.isfinite(dx)
        if bool(bad.any()):
            flat = int(np.flatnonzero(bad.ravel())[0])
            where = _format_index(np.unravel_index(flat, cost.shape))
            raise TableError(
                'dx', f'dx{where} = {float(dx.ravel()[flat])!r} for a control of finite cost '
                f'{float(cost.ravel()[flat])!r}; give a finite state change or set its cost '
                'to +inf')
        object.__setattr__(self, 'cost', cost)
        object.__setattr__(self, 'dx', dx)

    @classmethod
    def _trusted(cls, cost: FloatArray, dx: FloatArray) -> StageTable:
        """A table from float64 arrays a producer already guarantees valid (finite or
        ``+inf`` cost, finite ``dx`` where the cost is finite): no checks, no copies (the
        HEV problem's batch builder, whose tests compare it with the checked path)."""
        t = object.__new__(cls)
        object.__setattr__(t, 'cost', cost)
        object.__setattr__(t, 'dx', dx)
        return t

    @property
    def n_controls(self) -> int:
        """Number of candidate controls ``n_u`` (feasible or not)."""
        return int(self.cost.shape[-1])

    @property
    def state_dependent(self) -> bool:
        """True for a ``(n_x, n_u)`` table given at the grid states."""
        return self.cost.ndim == 2


def _format_index(idx: tuple[Any, ...]) -> str:
    return '[' + ', '.join(str(int(i)) for i in idx) + ']'


@runtime_checkable
class StageProvider(Protocol):
    """Lazy source of stage tables: ``n_steps`` and ``stage(k)`` for ``k = 0..n_steps-1``.

    :func:`solve` calls ``stage(k)`` exactly once per step, in the order ``N-1, ..., 0``,
    possibly from one background thread (``prefetch=True``), never concurrently.
    """

    @property
    def n_steps(self) -> int:
        """Number of steps ``N``."""
        ...

    def stage(self, k: int) -> StageTable:
        """The table of step ``k``."""
        ...


Stages = Union[Sequence[StageTable], StageProvider]
"""A sequence of :class:`StageTable` or a :class:`StageProvider`."""


def _finite_fields(obj: object, names: tuple[str, ...]) -> None:
    """Coerce the fields ``names`` of a frozen dataclass to finite floats, else GridError."""
    for name in names:
        raw = getattr(obj, name)
        try:
            value = float(raw)
        except (TypeError, ValueError):
            raise GridError(name, raw, 'must be a real number') from None
        if not math.isfinite(value):
            raise GridError(name, raw, 'must be finite')
        object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class DPGrid:
    """Uniform state grid ``x_min + i * dx`` for every ``i`` with the point ``<= x_max + 1e-12``.

    Parameters
    ----------
    x_min, x_max : float
        Range of the state (e.g. SoC 0.01 and 0.99).
    dx : float
        Grid spacing, ``0 < dx <= x_max - x_min`` (e.g. 0.1 or 0.01).

    Raises
    ------
    GridError
        Naming the field and its value, for non-finite values, ``dx <= 0``,
        ``x_max <= x_min``, ``dx > x_max - x_min`` or more than 1e6 grid points.

    Notes
    -----
    The state is constrained to ``[x_min, x_last]``, ``x_last`` the last grid point (0.91 for
    ``DPGrid(0.01, 0.99, 0.1)``, as the paper's ``[0.01:0.1:0.99]``).
    """

    x_min: float
    x_max: float
    dx: float
    n: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _finite_fields(self, ('x_min', 'x_max', 'dx'))
        if self.dx <= 0.0:
            raise GridError('dx', self.dx, 'the grid spacing must be > 0')
        span = self.x_max - self.x_min
        if span <= 0.0:
            raise GridError('x_max', self.x_max, f'must be greater than x_min = {self.x_min!r}')
        if self.dx > span + 1e-12:
            raise GridError(
                'dx', self.dx, f'is larger than the range x_max - x_min = {span!r}; the grid '
                f'needs at least two points: use dx <= {span!r}')
        n = int(math.floor((span + 1e-12) / self.dx)) + 1
        while n > 2 and self.x_min + (n - 1) * self.dx > self.x_max + 1e-12:
            n -= 1
        while self.x_min + n * self.dx <= self.x_max + 1e-12:
            n += 1
        if n > _MAX_GRID_POINTS:
            raise GridError(
                'dx', self.dx, f'gives {n} grid points (more than {_MAX_GRID_POINTS}); use a '
                'larger spacing')
        object.__setattr__(self, 'n', max(n, 2))

    @property
    def points(self) -> FloatArray:
        """Grid states ``x_min + i dx``, shape ``(n,)``."""
        return self.x_min + np.arange(self.n, dtype=np.float64) * self.dx

    @property
    def x_last(self) -> float:
        """Last grid point (upper state bound)."""
        return self.x_min + (self.n - 1) * self.dx

    def position(self, x: float) -> float:
        """Grid position ``(x - x_min) / dx`` of a state."""
        return (x - self.x_min) / self.dx


@dataclass(frozen=True)
class TerminalWindow:
    """Terminal constraint ``lo <= x(N) <= hi``.

    Parameters
    ----------
    lo, hi : float
        Bounds of the final state; ``|SoC(N) - SoC(0)| <= 0.005`` is
        ``TerminalWindow.around(soc0, 0.005)``.

    Raises
    ------
    GridError
        For non-finite bounds or ``lo > hi``.
    """

    lo: float
    hi: float

    def __post_init__(self) -> None:
        _finite_fields(self, ('lo', 'hi'))
        if self.lo > self.hi:
            raise GridError('hi', self.hi, f'must be >= lo = {self.lo!r}')

    @classmethod
    def around(cls, x0: float, half_width: float) -> TerminalWindow:
        """Window ``[x0 - half_width, x0 + half_width]``."""
        if not (math.isfinite(half_width) and half_width >= 0.0):
            raise GridError('half_width', half_width, 'must be finite and >= 0')
        return cls(x0 - half_width, x0 + half_width)

    def contains(self, x: float, tol: float = 0.0) -> bool:
        """True if ``lo - tol <= x <= hi + tol``."""
        return self.lo - tol <= x <= self.hi + tol


# ---------------------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------------------


class SolutionStatus:
    """What a solution says about feasibility (shared by :class:`DPSolution` and the
    discrete-state solver's :class:`~hev_dp_planner.dp_modal.ModalSolution`)."""

    policy: NDArray[np.int32]
    infeasible_from: int | None

    @property
    def n_steps(self) -> int:
        """Number of steps ``N``."""
        return int(self.policy.shape[0])

    @property
    def feasible(self) -> bool:
        """True when some state at step 0 can reach the terminal window."""
        return self.infeasible_from is None

    @property
    def infeasible_steps(self) -> tuple[int, ...]:
        """Steps at which no state is feasible: ``0..infeasible_from`` (empty if feasible)."""
        if self.infeasible_from is None:
            return ()
        return tuple(range(self.infeasible_from + 1))


@dataclass(frozen=True, eq=False)
class DPSolution(SolutionStatus):
    """Result of :func:`solve`.

    Attributes
    ----------
    grid, terminal, method
        The problem definition.
    value : ndarray, shape (N+1, n_x)
        Cost-to-go ``V_k`` at the grid states (``+inf`` where infeasible).
    policy : ndarray of int32, shape (N, n_x)
        Index of the optimal control of step ``k`` at grid state ``i`` in the step's table,
        ``-1`` where no control is feasible.
    x_low, x_high : ndarray, shape (N+1,)
        Feasible-state interval per step (state units). For ``'boundary_line'`` the boundary
        lines; for ``'naive'`` the span of the grid states with finite cost-to-go. NaN where
        empty.
    node_low, node_high, value_low, value_high : ndarray, shape (N+1,)
        Grid positions and values of the two end nodes of the interpolant of ``V_k`` (the
        boundary nodes; the grid ends for ``'naive'``). NaN where empty.
    no_control_steps : tuple of int
        Steps whose table has no feasible control (every cost ``+inf``).
    infeasible_from : int or None
        The last step at which no state has a finite cost-to-go, i.e. the problem is
        infeasible from this step back to step 0 (``N`` if the window misses the grid).
        None when feasible.
    message : str
        ``'optimal'`` or what makes the problem infeasible and from which step.
    solve_seconds : float
        Wall time of :func:`solve`.
    n_controls : ndarray of int64, shape (N,)
        Table width (feasible or not) per step.
    stats : dict
        Counters of the fast path (groups, hull sizes, brute-force states).
    """

    grid: DPGrid
    terminal: TerminalWindow
    method: Method
    value: FloatArray
    policy: NDArray[np.int32]
    x_low: FloatArray
    x_high: FloatArray
    node_low: FloatArray
    node_high: FloatArray
    value_low: FloatArray
    value_high: FloatArray
    no_control_steps: tuple[int, ...]
    infeasible_from: int | None
    message: str
    solve_seconds: float
    n_controls: IntArray
    stats: dict[str, float] = field(default_factory=dict)

    def feasible_interval(self, k: int) -> tuple[float, float] | None:
        """Feasible-state interval of step ``k`` (see ``x_low``), None if empty."""
        lo, hi = float(self.x_low[k]), float(self.x_high[k])
        if math.isnan(lo) or math.isnan(hi):
            return None
        return lo, hi

    def value_at(self, k: int, x: float) -> float:
        """Cost-to-go ``V_k`` interpolated at an (off-grid) state with the method's nodes."""
        if not 0 <= k <= self.n_steps:
            raise DPError(f'k = {k}: must be in 0..{self.n_steps}')
        nodes = self._nodes(k)
        q = np.array([(x - self.grid.x_min) / self.grid.dx])
        return float(_interp(nodes, q)[0])

    def raise_for_status(self) -> None:
        """Raise :class:`InfeasibleError` (with ``message``) if the problem is infeasible."""
        if self.infeasible_from is not None:
            raise InfeasibleError(self.message, step=self.infeasible_from, solution=self)

    def _nodes(self, k: int) -> _Nodes:
        return _Nodes(float(self.node_low[k]), float(self.value_low[k]),
                      float(self.node_high[k]), float(self.value_high[k]), self.value[k])


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Closed-loop simulation of the policy with continuous state (:func:`forward`).

    Attributes
    ----------
    x : ndarray, shape (N+1,)
        Realised states.
    control : ndarray of int32, shape (N,)
        Control index applied at each step.
    stage_cost : ndarray, shape (N,)
        Realised stage cost of each step.
    cost_to_go : ndarray, shape (N,)
        Expected cost-to-go from ``x[k]`` returned by :func:`lookup`.
    total_cost : float
        Sum of ``stage_cost``.
    expected_cost : float
        ``V_0`` interpolated at ``x0`` (:meth:`DPSolution.value_at`).
    in_window : bool
        ``x[N]`` inside the terminal window (to ``SNAP_TOL`` grid spacings).
    """

    x: FloatArray
    control: NDArray[np.int32]
    stage_cost: FloatArray
    cost_to_go: FloatArray
    total_cost: float
    expected_cost: float
    in_window: bool


# ---------------------------------------------------------------------------------------
# Interpolation nodes
# ---------------------------------------------------------------------------------------


class _Nodes:
    """Nodes of the interpolant of ``V_k``: ``(a, va)``, grid points strictly inside, ``(b, vb)``.

    Positions are grid-position units. Empty when ``a``/``b`` are NaN or ``a > b``. The
    interior nodes are the integers ``i_lo..i_hi``, so the segment of a position ``q`` is
    ``floor(q) - i_lo + 1`` clipped to ``[0, m-1]`` (what ``searchsorted`` would give).
    """

    __slots__ = ('P', 'W', 'i_lo')

    def __init__(self, a: float, va: float, b: float, vb: float, V: FloatArray) -> None:
        self.i_lo = 0
        if not (a <= b):  # also NaN
            self.P: FloatArray = np.empty(0)
            self.W: FloatArray = np.empty(0)
            return
        n = V.shape[0]
        i_lo = max(int(math.floor(a + SNAP_TOL)) + 1, 0)
        i_hi = min(int(math.ceil(b - SNAP_TOL)) - 1, n - 1)
        self.i_lo = i_lo
        if b > a:
            inner = np.arange(i_lo, i_hi + 1, dtype=np.float64)
            self.P = np.concatenate(([a], inner, [b]))
            self.W = np.concatenate(([va], V[i_lo:i_hi + 1], [vb]))
        else:
            self.P = np.array([a])
            self.W = np.array([va])


def _interp(nodes: _Nodes, q: FloatArray) -> FloatArray:
    """Interpolant at grid positions ``q`` (any shape) with the exact rules of the module."""
    P, W = nodes.P, nodes.W
    if P.size == 0:
        return np.full(q.shape, np.inf)
    if P.size == 1:
        return np.where(np.abs(q - P[0]) <= SNAP_TOL, W[0], np.inf)
    m = P.size - 1
    inside = (q >= P[0] - SNAP_TOL) & (q <= P[m] + SNAP_TOL)
    qc = np.minimum(np.maximum(q, P[0] - 1.0), P[m] + 1.0)
    s = np.floor(qc).astype(np.int64)
    s += 1 - nodes.i_lo
    np.minimum(np.maximum(s, 0, out=s), m - 1, out=s)
    Pl = P[s]
    Pr = P[s + 1]
    Wl = W[s]
    Wr = W[s + 1]
    dl = qc - Pl
    dr = Pr - qc
    fin = np.isfinite(Wl) & np.isfinite(Wr)
    Wl0 = np.where(fin, Wl, 0.0)
    Wr0 = np.where(fin, Wr, 0.0)
    out = np.where(fin, Wl0 + (dl / (Pr - Pl)) * (Wr0 - Wl0), np.inf)
    out = np.where(dr <= SNAP_TOL, Wr, out)
    out = np.where(dl <= SNAP_TOL, Wl, out)
    return np.where(inside, out, np.inf)


def _interp_scalar(P: list[float], W: list[float], q: float) -> float:
    """Scalar twin of :func:`_interp` (same operations, same rounding)."""
    if not P:
        return math.inf
    if len(P) == 1:
        return W[0] if abs(q - P[0]) <= SNAP_TOL else math.inf
    m = len(P) - 1
    if not (P[0] - SNAP_TOL <= q <= P[m] + SNAP_TOL):
        return math.inf
    s = min(max(bisect.bisect_right(P, q) - 1, 0), m - 1)
    dl = q - P[s]
    if dl <= SNAP_TOL:
        return W[s]
    dr = P[s + 1] - q
    if dr <= SNAP_TOL:
        return W[s + 1]
    wl = W[s]
    wr = W[s + 1]
    if math.isinf(wl) or math.isinf(wr):
        return math.inf
    return wl + (dl / (P[s + 1] - P[s])) * (wr - wl)


# ---------------------------------------------------------------------------------------
# Per-step preparation (independent of the cost-to-go: may run ahead in a thread)
# ---------------------------------------------------------------------------------------


class _Group:
    """Controls of one offset group ``n = floor(dx / h)`` (original index order).

    The lower hull of ``(f, c)`` is built on first use (only for many states).
    """

    __slots__ = ('n', 'f', 'c', 'J', 'fmin', 'fmax', 'i_fmin', '_hull', '_sig')

    def __init__(self, n: int, f: FloatArray, c: FloatArray, J: IntArray) -> None:
        self.n = n
        self.f = f
        self.c = c
        self.J = J
        self.fmin = float(f.min())
        self.fmax = float(f.max())
        at_min = (f == self.fmin).nonzero()[0]
        self.i_fmin = (int(at_min[0]) if at_min.size == 1
                       else int(at_min[int(np.argmin(c[at_min]))]))
        self._hull: IntArray | None = None
        self._sig: FloatArray | None = None

    def hull(self) -> tuple[IntArray, FloatArray]:
        """Hull vertices (local indices, by increasing f) and their edge slopes."""
        if self._hull is None or self._sig is None:
            hull = _lower_hull(self.f, self.c)
            hF = self.f[hull]
            self._sig = np.diff(self.c[hull]) / np.diff(hF)
            self._hull = hull
        return self._hull, self._sig


def _lower_hull(f: FloatArray, c: FloatArray) -> IntArray:
    """Vertices of the lower convex hull of the points ``(f, c)``, sorted by ``f``.

    Returns local indices. Among points of equal ``f`` only the lowest cost (then the lowest
    index) is kept; collinear points are dropped. Large sets are first pruned without
    sorting by a few levels of quickhull (every point on or above the chain of hull
    vertices found so far is dropped), the rest is sorted and closed by a monotone chain.
    """
    m = f.size
    if m <= _SMALL_HULL:
        return _hull_sorted(f, c, np.arange(m))
    fL = float(f.min())
    at = (f == fL).nonzero()[0]
    iL = int(at[np.argmin(c[at])]) if at.size > 1 else int(at[0])
    fR = float(f.max())
    at = (f == fR).nonzero()[0]
    iR = int(at[np.argmin(c[at])]) if at.size > 1 else int(at[0])
    if fL == fR:
        return np.array([iL])
    cL = float(c[iL])
    cR = float(c[iR])
    # level 0: depth below the chord L-R, scalar end points (no gathers)
    d = (f - fL) * (cR - cL) - (c - cL) * (fR - fL)
    cand = (d > 0.0).nonzero()[0]
    if cand.size <= _SMALL_HULL:
        return _hull_sorted(f, c, np.concatenate(([iL, iR], cand)))
    iP = int(np.argmax(d))  # farthest below the chord: a hull vertex
    vf = [fL, float(f[iP]), fR]
    vc = [cL, float(c[iP]), cR]
    vi = [iL, iP, iR]
    fc = f[cand]
    cc = c[cand]
    for _level in range(12):
        F = np.array(vf)
        C = np.array(vc)
        seg = np.searchsorted(F, fc, side='right')
        seg -= 1
        np.minimum(np.maximum(seg, 0, out=seg), F.size - 2, out=seg)
        fA = F[seg]
        cA = C[seg]
        d = (fc - fA) * (C[seg + 1] - cA) - (cc - cA) * (F[seg + 1] - fA)
        below = (d > 0.0).nonzero()[0]
        cand = cand[below]
        if cand.size <= _SMALL_HULL:
            break
        fc = fc[below]
        cc = cc[below]
        seg = seg[below]
        d = d[below]
        if F.size - 1 <= 8:
            picks = []
            for sgm in range(F.size - 1):
                ms = (seg == sgm).nonzero()[0]
                if ms.size:
                    picks.append(int(ms[np.argmax(d[ms])]))
        else:  # many segments: per-segment maxima through a sort of the segment ids
            order = np.argsort(seg, kind='stable')
            ss = seg[order]
            starts = np.concatenate(([0], (ss[1:] != ss[:-1]).nonzero()[0] + 1))
            dmax = np.maximum.reduceat(d[order], starts)
            run = np.repeat(np.arange(starts.size), np.diff(np.append(starts, ss.size)))
            at_max = (d[order] == dmax[run]).nonzero()[0]
            first = np.concatenate(([True], run[at_max[1:]] != run[at_max[:-1]]))
            picks = order[at_max[first]].tolist()
        for t in picks:
            vf.append(float(fc[t]))
            vc.append(float(cc[t]))
            vi.append(int(cand[t]))
        srt = sorted(range(len(vf)), key=vf.__getitem__)
        vf = [vf[t] for t in srt]
        vc = [vc[t] for t in srt]
        vi = [vi[t] for t in srt]
    return _hull_sorted(f, c, np.concatenate((np.array(vi, dtype=np.int64), cand)))


def _hull_sorted(f: FloatArray, c: FloatArray, pts: IntArray) -> IntArray:
    """Lower hull of the subset ``pts`` (local indices): sort, prune records, chain."""
    order = pts[np.lexsort((pts, c[pts], f[pts]))]
    fs = f[order]
    if fs.size > 1:
        keep = np.empty(fs.size, dtype=bool)
        keep[0] = True
        np.not_equal(fs[1:], fs[:-1], out=keep[1:])
        if not keep.all():
            order = order[keep]
            fs = fs[keep]
    cs = c[order]
    r = fs.size
    if r <= 2:
        return order
    # Every strict hull vertex minimises c + f s for some s; s >= 0 makes it a strict
    # prefix-minimum record of c (sorted by f), s <= 0 a strict suffix-minimum record.
    pm = np.minimum.accumulate(cs)
    sm = np.minimum.accumulate(cs[::-1])[::-1]
    keep = np.empty(r, dtype=bool)
    keep[0] = True
    keep[-1] = True
    keep[1:-1] = (cs[1:-1] < pm[:-2]) | (cs[1:-1] < sm[2:])
    order = order[keep]
    fs = fs[keep]
    cs = cs[keep]
    r = fs.size
    if r <= 2:
        return order
    if r <= _PY_CHAIN_MAX:
        H = _monotone_chain(fs.tolist(), cs.tolist())
    else:
        H = _sorted_quickhull(fs, cs)
    # Round-off clean-up: edge slopes strictly increasing.
    while H.size >= 3:
        sig = np.diff(cs[H]) / np.diff(fs[H])
        bad = sig[:-1] >= sig[1:]
        if not bool(bad.any()):
            break
        keep = np.ones(H.size, dtype=bool)
        keep[1:-1] = ~bad
        H = H[keep]
    return order[H]


def _monotone_chain(F: list[float], C: list[float]) -> IntArray:
    """Andrew's monotone chain (lower part) of points sorted by strictly increasing F."""
    hull: list[int] = []
    for i in range(len(F)):
        fi = F[i]
        ci = C[i]
        while len(hull) >= 2:
            o = hull[-2]
            a = hull[-1]
            if (F[a] - F[o]) * (ci - C[o]) - (C[a] - C[o]) * (fi - F[o]) <= 0.0:
                hull.pop()
            else:
                break
        hull.append(i)
    return np.array(hull, dtype=np.int64)


def _sorted_quickhull(fs: FloatArray, cs: FloatArray) -> IntArray:
    """Level-synchronous quickhull of points sorted by strictly increasing ``fs``."""
    r = fs.size
    H = np.array([0, r - 1])
    cand = np.arange(1, r - 1)
    while cand.size:
        seg = np.searchsorted(H, cand) - 1
        A = H[seg]
        B = H[seg + 1]
        fA = fs[A]
        cA = cs[A]
        d = (fs[cand] - fA) * (cs[B] - cA) - (cs[cand] - cA) * (fs[B] - fA)
        below = d > 0.0
        if not bool(below.any()):
            break
        cand = cand[below]
        seg = seg[below]
        d = d[below]
        new_run = np.empty(seg.size, dtype=bool)
        new_run[0] = True
        new_run[1:] = seg[1:] != seg[:-1]
        starts = np.flatnonzero(new_run)
        run = np.cumsum(new_run) - 1
        dmax = np.maximum.reduceat(d, starts)
        at_max = np.flatnonzero(d == dmax[run])
        first = np.empty(at_max.size, dtype=bool)
        first[0] = True
        first[1:] = run[at_max[1:]] != run[at_max[:-1]]
        pick = at_max[first]
        H = np.sort(np.concatenate((H, cand[pick])))
        rest = np.ones(cand.size, dtype=bool)
        rest[pick] = False
        cand = cand[rest]
    return H


def _read_only(a: NDArray[Any]) -> NDArray[Any]:
    a.flags.writeable = False
    return a


_EMPTY_I: IntArray = _read_only(np.empty(0, dtype=np.int64))
_EMPTY_F: FloatArray = _read_only(np.empty(0))
_EMPTY_F2: FloatArray = _read_only(np.empty((0, 0)))
_EMPTY_B2: NDArray[np.bool_] = _read_only(np.empty((0, 0), dtype=bool))


class _Prep:
    """A validated stage table, pre-processed for the value update."""

    __slots__ = ('k', 'n_u', 'empty', 'two_d', 'J', 'c', 'u', 'umin', 'umax', 'groups', 'flat',
                 'top', 'bot', 'cost2', 'U2', 'fin2', 'umax_row', 'umin_row', 'dx2', 'h', 'kg')

    def __init__(self) -> None:
        # (the empty arrays are shared, read-only placeholders: a step's preparation
        # replaces the ones it uses)
        self.k = 0
        self.n_u = 0
        self.empty = False
        self.two_d = False
        self.J: IntArray = _EMPTY_I
        self.c: FloatArray = _EMPTY_F
        self.u: FloatArray = _EMPTY_F
        self.umin = 0.0
        self.umax = 0.0
        self.groups: list[_Group] = []
        self.flat = False
        self.top: IntArray = _EMPTY_I
        self.bot: IntArray = _EMPTY_I
        self.cost2: FloatArray = _EMPTY_F2
        self.U2: FloatArray = _EMPTY_F2
        self.fin2: NDArray[np.bool_] = _EMPTY_B2
        self.umax_row: FloatArray = _EMPTY_F
        self.umin_row: FloatArray = _EMPTY_F
        self.dx2: FloatArray = _EMPTY_F2
        self.h = 1.0
        # the groups as the compiled kernel's layout (dp_kernel), instead of ``groups``
        self.kg: dp_kernel.KernelGroups | None = None


def _coerce_table(table: object, k: int | None) -> StageTable:
    if isinstance(table, StageTable):
        return table
    cost = getattr(table, 'cost', None)
    dx = getattr(table, 'dx', None)
    if cost is None or dx is None:
        raise TableError('stages', f'got {type(table).__name__}, expected a StageTable', step=k)
    try:
        return StageTable(cost, dx)
    except TableError as exc:
        raise TableError(exc.field, exc.reason, step=k) from None


def _snapped_floor(u: float) -> int:
    n = math.floor(u)
    return int(n) + 1 if u - n >= 1.0 - SNAP_TOL else int(n)


def _prepare(k: int, table: StageTable, h: float, n_x: int, groups: bool) -> _Prep:
    """Validate a table against the grid and pre-process it (no cost-to-go needed)."""
    p = _Prep()
    p.k = k
    p.n_u = table.n_controls
    if table.state_dependent:
        if table.cost.shape[0] != n_x:
            raise TableError(
                'cost', f'state-dependent table has {table.cost.shape[0]} rows, the grid has '
                f'{n_x} states; give one row per grid state', step=k)
        p.two_d = True
        fin = np.isfinite(table.cost)
        p.fin2 = fin
        p.cost2 = table.cost
        with np.errstate(over='ignore', invalid='ignore'):
            p.U2 = np.where(fin, table.dx / h, np.inf)
        p.empty = not bool(fin.any())
        if not p.empty:
            p.umax_row = np.where(fin, p.U2, -np.inf).max(axis=1)
            p.umin_row = p.U2.min(axis=1)
        return p
    if dp_kernel.enabled():  # the same preparation in one compiled call
        kind, p.J, p.c, p.u, p.umin, p.umax, p.top, p.bot, p.kg = dp_kernel.prepare_1d(
            table.cost, table.dx, h, groups, _FLAT_MAX_CONTROLS, _MAX_GROUPS,
            _BOUNDARY_CANDIDATE_TOL)
        p.empty = kind == 0
        p.flat = kind == 1
        return p
    cost = table.cost
    fin = np.isfinite(cost)
    if bool(fin.all()):
        J = np.arange(cost.size)
        p.c = cost
        u = table.dx / h
    else:
        J = fin.nonzero()[0]
        if J.size == 0:
            p.empty = True
            return p
        p.c = cost[J]
        u = table.dx[J] / h
    p.J = J
    p.u = u
    p.umin = umin = float(u.min())
    p.umax = umax = float(u.max())
    p.top = (u >= umax - _BOUNDARY_CANDIDATE_TOL).nonzero()[0]
    p.bot = (u <= umin + _BOUNDARY_CANDIDATE_TOL).nonzero()[0]
    if not groups or J.size <= _FLAT_MAX_CONTROLS:
        p.flat = True
        return p
    gmin = _snapped_floor(umin)  # the snapped floor is monotone in u
    gmax = _snapped_floor(umax)
    if gmax - gmin + 1 > _MAX_GROUPS:
        p.flat = True
        return p
    # offset n = floor(u) and fraction f in {0} U (SNAP_TOL, 1 - SNAP_TOL)
    nf = np.floor(u)
    f = u - nf
    hi_snap = f >= 1.0 - SNAP_TOL
    f[f <= SNAP_TOL] = 0.0
    if bool(hi_snap.any()):
        f[hi_snap] = 0.0
        nf[hi_snap] += 1.0
    if gmin == gmax:
        p.groups.append(_Group(gmin, f, p.c, np.arange(J.size)))
    elif gmax == gmin + 1:
        low = nf == gmin
        for g, sel in ((gmin, low.nonzero()[0]), (gmax, (~low).nonzero()[0])):
            p.groups.append(_Group(g, f[sel], p.c[sel], sel))
    elif gmax - gmin + 1 <= 8:
        for g in range(gmin, gmax + 1):
            sel = (nf == g).nonzero()[0]
            if sel.size:
                p.groups.append(_Group(g, f[sel], p.c[sel], sel))
    else:
        n_int = nf.astype(np.int64)
        order = np.argsort(n_int, kind='stable')
        ns = n_int[order]
        cuts = (ns[1:] != ns[:-1]).nonzero()[0] + 1
        for sel in np.split(order, cuts):
            p.groups.append(_Group(int(n_int[sel[0]]), f[sel], p.c[sel], sel))
    return p


def _prepare_gathered(k: int, base: StageTable, idx: IntArray, h: float, n_x: int,
                      groups: bool, slot: IntArray | None = None,
                      extra_cost: FloatArray | None = None,
                      extra_dx: FloatArray | None = None) -> _Prep:
    """:func:`_prepare` of the sub-table of the controls ``idx`` of ``base`` plus, when
    given, the prices ``extra_cost[slot[idx]]`` and ``extra_dx[slot[idx]]`` (one from-state
    row of a compact discrete-state stage): the same result as preparing
    ``StageTable(base.cost[idx] + extra_cost[slot[idx]], base.dx[idx] + extra_dx[slot[idx]])``,
    the sub-table gathered inside the compiled kernel when it runs (one call instead of the
    gathers, the sums and the preparation)."""
    if (slot is None) != (extra_cost is None) or (extra_cost is None) != (extra_dx is None):
        raise TableError('extra_cost', 'give slot, extra_cost and extra_dx together, or none')
    if base.state_dependent or not dp_kernel.enabled():
        if extra_cost is None or extra_dx is None or slot is None:
            sub = StageTable._trusted(base.cost[..., idx], base.dx[..., idx])
        else:
            s_idx = slot[idx]
            sub = StageTable._trusted(base.cost[..., idx] + extra_cost[s_idx],
                                      base.dx[..., idx] + extra_dx[s_idx])
        return _prepare(k, sub, h, n_x, groups)
    p = _Prep()
    p.k = k
    p.n_u = int(idx.size)
    kind, p.J, p.c, p.u, p.umin, p.umax, p.top, p.bot, p.kg = dp_kernel.prepare_1d_gathered(
        base.cost, base.dx, idx, slot, extra_cost, extra_dx, h, groups, _FLAT_MAX_CONTROLS,
        _MAX_GROUPS, _BOUNDARY_CANDIDATE_TOL)
    p.empty = kind == 0
    p.flat = kind == 1
    return p


# ---------------------------------------------------------------------------------------
# Value update at the grid states
# ---------------------------------------------------------------------------------------


class _Stats:
    __slots__ = ('groups', 'hulls', 'hull_points', 'hull_queries', 'direct_queries',
                 'brute_states', 'flat_steps', 'two_d_steps', 'steps')

    def __init__(self) -> None:
        self.groups = 0
        self.hulls = 0
        self.hull_points = 0
        self.hull_queries = 0
        self.direct_queries = 0
        self.brute_states = 0
        self.flat_steps = 0
        self.two_d_steps = 0
        self.steps = 0

    def as_dict(self) -> dict[str, float]:
        steps = max(self.steps, 1)
        return {
            'steps': float(self.steps),
            'groups_per_step': self.groups / steps,
            'hulls_per_step': self.hulls / steps,
            'hull_points_per_hull': self.hull_points / max(self.hulls, 1),
            'hull_queries': float(self.hull_queries),
            'direct_queries': float(self.direct_queries),
            'brute_force_states': float(self.brute_states),
            'flat_steps': float(self.flat_steps),
            'state_dependent_steps': float(self.two_d_steps),
        }


def _select_in_group(g: _Group, beta: FloatArray, st: _Stats) -> IntArray:
    """Local index minimising ``c + f * beta`` for every slope (ties: lower control index)."""
    if beta.size > _DIRECT_MAX_STATES and g.f.size >= _HULL_MIN_POINTS:
        hull, sig = g.hull()
        st.hull_queries += beta.size
        st.hulls += 1
        st.hull_points += hull.size
        if sig.size == 0:
            return np.full(beta.size, hull[0], dtype=np.int64)
        p = np.searchsorted(sig, -beta, side='left')
        pc = np.minimum(p, sig.size - 1)
        tie = (p < sig.size) & (sig[pc] == -beta)
        if bool(tie.any()):
            alt = np.minimum(p + 1, hull.size - 1)
            swap = tie & (g.J[hull[alt]] < g.J[hull[p]])
            p = np.where(swap, alt, p)
        return hull[p]
    st.direct_queries += beta.size
    out = np.empty(beta.size, dtype=np.int64)
    rows = max(1, _CHUNK_ELEMENTS // max(g.f.size, 1))
    for r0 in range(0, beta.size, rows):
        # outer product then in-place add: same numbers as c + f * b, fewer fresh pages
        vals = np.multiply.outer(beta[r0:r0 + rows], g.f)
        vals += g.c
        out[r0:r0 + rows] = vals.argmin(axis=1)
    return out


def _apply_groups(p: _Prep, nodes: _Nodes, n_x: int, st: _Stats) -> tuple[FloatArray, IntArray]:
    if p.kg is not None:  # prepared for the compiled kernel
        return dp_kernel.apply_groups(p.kg, p.J, nodes.P, nodes.W, nodes.i_lo, n_x, st)
    best = np.full(n_x, np.inf)
    arg = np.full(n_x, -1, dtype=np.int64)
    P, W = nodes.P, nodes.W
    if P.size == 0:
        return best, arg
    m = P.size - 1
    p_first = P[0] - SNAP_TOL
    p_last = P[m] + SNAP_TOL
    states = np.arange(n_x, dtype=np.float64)
    for g in p.groups:
        st.groups += 1
        cpos = states + g.n
        lo_q = cpos + g.fmin
        hi_q = cpos + g.fmax
        live = (hi_q >= p_first) & (lo_q <= p_last)
        if not bool(live.any()):
            continue
        # States whose targets in this group all lie in one linear piece [P_s, P_s+1]:
        # exactly on the left node (f = 0 hits of a grid node) or strictly inside.
        if m >= 1:
            s = np.searchsorted(P, lo_q, side='right')
            s -= 1
            sc = np.minimum(np.maximum(s, 0), m - 1)
            Ps = P[sc]
            Ps1 = P[sc + 1]
            exact_hit = (lo_q == Ps) & (g.fmin == 0.0)
            single = (live & (s >= 0) & (s < m) & (exact_hit | (lo_q > Ps + SNAP_TOL))
                      & (hi_q < Ps1 - SNAP_TOL))
            idx = single.nonzero()[0]
        else:
            single = np.zeros(n_x, dtype=bool)
            idx = np.empty(0, dtype=np.int64)
        if idx.size:
            si = sc[idx]
            Wl = W[si]
            Wr = W[si + 1]
            both = np.isfinite(Wl) & np.isfinite(Wr)
            if bool(both.all()):
                a_idx, wl, wr, pl, pr = idx, Wl, Wr, Ps[idx], Ps1[idx]
            else:
                a_idx = idx[both]
                wl, wr, pl, pr = Wl[both], Wr[both], Ps[a_idx], Ps1[a_idx]
                # right node +inf: only exact hits of a finite left node count
                hit = idx[np.isfinite(Wl) & ~both & exact_hit[idx]]
                if hit.size:
                    _update(best, arg, hit, g.c[g.i_fmin] + W[sc[hit]],
                            np.full(hit.size, g.J[g.i_fmin]))
            if a_idx.size:
                L = pr - pl
                loc = _select_in_group(g, (wr - wl) / L, st)
                q = cpos[a_idx] + g.f[loc]
                # the value, with the same operations as _interp (rule 3; rule 2 at q == P_s)
                v = g.c[loc] + (wl + ((q - pl) / L) * (wr - wl))
                _update(best, arg, a_idx, v, g.J[loc])
        brute = (live & ~single).nonzero()[0]
        if brute.size:
            st.brute_states += brute.size
            rows = max(1, _CHUNK_ELEMENTS // g.f.size)
            for r0 in range(0, brute.size, rows):
                bi = brute[r0:r0 + rows]
                vals = _interp(nodes, np.add.outer(cpos[bi], g.f))
                vals += g.c
                loc = vals.argmin(axis=1)
                _update(best, arg, bi, vals[np.arange(bi.size), loc], g.J[loc])
    arg[~np.isfinite(best)] = -1
    return best, _map_local(p, arg)


def _update(best: FloatArray, arg: IntArray, idx: IntArray, v: FloatArray, j: IntArray) -> None:
    """Keep the lower value at states ``idx``; on equal values the lower control index."""
    b0 = best[idx]
    upd = (v < b0) | ((v == b0) & (j < arg[idx]))
    if bool(upd.any()):
        best[idx[upd]] = v[upd]
        arg[idx[upd]] = j[upd]


def _map_local(p: _Prep, arg: IntArray) -> IntArray:
    """Map indices into the feasible-control arrays to original table indices."""
    out = np.full(arg.shape, -1, dtype=np.int64)
    ok = arg >= 0
    out[ok] = p.J[arg[ok]]
    return out


def _apply_flat(p: _Prep, nodes: _Nodes, n_x: int) -> tuple[FloatArray, IntArray]:
    if dp_kernel.enabled():
        return dp_kernel.apply_flat(p.c, p.u, p.J, nodes.P, nodes.W, nodes.i_lo, n_x)
    best = np.full(n_x, np.inf)
    arg = np.full(n_x, -1, dtype=np.int64)
    rows = max(1, _CHUNK_ELEMENTS // p.u.size)
    states = np.arange(n_x, dtype=np.float64)
    for r0 in range(0, n_x, rows):
        vals = _interp(nodes, np.add.outer(states[r0:r0 + rows], p.u))
        vals += p.c
        a = vals.argmin(axis=1)
        best[r0:r0 + rows] = vals[np.arange(a.size), a]
        arg[r0:r0 + rows] = a
    arg = np.where(np.isfinite(best), arg, -1)
    return best, _map_local(p, arg)


def _apply_2d(p: _Prep, nodes: _Nodes, n_x: int) -> tuple[FloatArray, IntArray]:
    best = np.full(n_x, np.inf)
    arg = np.full(n_x, -1, dtype=np.int64)
    n_u = p.n_u
    rows = max(1, _CHUNK_ELEMENTS // n_u)
    for r0 in range(0, n_x, rows):
        r1 = min(n_x, r0 + rows)
        q = p.U2[r0:r1] + np.arange(r0, r1, dtype=np.float64)[:, None]
        vals = _interp(nodes, q)
        vals += p.cost2[r0:r1]
        a = vals.argmin(axis=1)
        best[r0:r1] = vals[np.arange(a.size), a]
        arg[r0:r1] = a
    arg = np.where(np.isfinite(best), arg, -1)
    return best, arg


# ---------------------------------------------------------------------------------------
# Off-grid Bellman evaluation and boundary lines
# ---------------------------------------------------------------------------------------


def _row(p: _Prep, i: int) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Cost, position change and feasibility of row ``i`` of a 2-D table."""
    if p.U2.size:
        return p.cost2[i], p.U2[i], p.fin2[i]
    # look-up: rows of the raw table, converted as _prepare does
    cost = p.cost2[i]
    fin = np.isfinite(cost)
    with np.errstate(over='ignore', invalid='ignore'):
        u = np.where(fin, p.dx2[i] / p.h, np.inf)
    return cost, u, fin


def _row_tables(p: _Prep, q0: float, n_x: int) -> tuple[FloatArray, FloatArray] | None:
    """Cost and position change of every control of a 2-D table at grid position ``q0``."""
    if q0 < -SNAP_TOL or q0 > (n_x - 1) + SNAP_TOL:
        return None
    i0 = min(max(int(math.floor(q0)), 0), n_x - 1)
    t = q0 - i0
    if t <= SNAP_TOL or i0 == n_x - 1:
        cost, u, _ = _row(p, i0)
        return cost, u
    if t >= 1.0 - SNAP_TOL:
        cost, u, _ = _row(p, i0 + 1)
        return cost, u
    cost_a, u_a, fin_a = _row(p, i0)
    cost_b, u_b, fin_b = _row(p, i0 + 1)
    fin = fin_a & fin_b
    c0 = np.where(fin, cost_a, 0.0)
    c1 = np.where(fin, cost_b, 0.0)
    u0 = np.where(fin, u_a, 0.0)
    u1 = np.where(fin, u_b, 0.0)
    cost = np.where(fin, (1.0 - t) * c0 + t * c1, np.inf)
    du = np.where(fin, (1.0 - t) * u0 + t * u1, np.inf)
    return cost, du


def _bellman_at(p: _Prep, nodes: _Nodes, q0: float, n_x: int,
                subset: IntArray | None = None) -> tuple[int, float]:
    """``min_j cost_j + V_{k+1}(x + dx_j)`` at grid position ``q0``: (table index, value)."""
    if p.empty or nodes.P.size == 0:
        return -1, math.inf
    if p.two_d:
        rt = _row_tables(p, q0, n_x)
        if rt is None:
            return -1, math.inf
        cost, du = rt
        vals = cost + _interp(nodes, q0 + du)
        a = int(np.argmin(vals))
        v = float(vals[a])
        return (a, v) if v < math.inf else (-1, math.inf)
    if subset is None:
        c, u, J = p.c, p.u, p.J
    else:
        if subset.size <= _SMALL_SUBSET:
            Pl = nodes.P.tolist()
            Wl = nodes.W.tolist()
            best, arg = math.inf, -1
            for t in subset.tolist():
                v = p.c.item(t) + _interp_scalar(Pl, Wl, q0 + p.u.item(t))
                if v < best:
                    best, arg = v, t
            return (int(p.J[arg]), best) if arg >= 0 else (-1, math.inf)
        if dp_kernel.enabled():
            return dp_kernel.bellman_1d(p.c, p.u, p.J, subset, nodes.P, nodes.W, nodes.i_lo,
                                        q0)
        c, u, J = p.c[subset], p.u[subset], p.J[subset]
    if subset is None and dp_kernel.enabled():
        return dp_kernel.bellman_1d(p.c, p.u, p.J, None, nodes.P, nodes.W, nodes.i_lo, q0)
    vals = c + _interp(nodes, q0 + u)
    a = int(np.argmin(vals))
    v = float(vals[a])
    return (int(J[a]), v) if v < math.inf else (-1, math.inf)


def _boundaries_2d(p: _Prep, a1: float, b1: float, n_x: int) -> tuple[float, float] | None:
    """Exact boundary lines for a state-dependent table (tables linear between grid states)."""
    idx = np.arange(n_x, dtype=np.float64)
    reach_hi = idx + p.umax_row  # highest target from each grid state
    hits = np.flatnonzero(reach_hi >= a1)
    if hits.size == 0:
        return None
    i = int(hits[0])
    a = float(i)
    if i > 0:
        both = p.fin2[i - 1] & p.fin2[i]
        L0 = (i - 1) + p.U2[i - 1, both]
        L1 = i + p.U2[i, both]
        ok = L1 >= a1
        if bool(ok.any()):
            t = (a1 - L0[ok]) / (L1[ok] - L0[ok])
            a = (i - 1) + min(max(float(t.min()), 0.0), 1.0)
    reach_lo = idx + p.umin_row
    hits = np.flatnonzero(reach_lo <= b1)
    if hits.size == 0:
        return None
    i = int(hits[-1])
    b = float(i)
    if i < n_x - 1:
        both = p.fin2[i] & p.fin2[i + 1]
        L0 = i + p.U2[i, both]
        L1 = (i + 1) + p.U2[i + 1, both]
        ok = L0 <= b1
        if bool(ok.any()):
            t = (b1 - L0[ok]) / (L1[ok] - L0[ok])
            b = i + min(max(float(t.max()), 0.0), 1.0)
    return a, b


# ---------------------------------------------------------------------------------------
# Stage sources
# ---------------------------------------------------------------------------------------


def _stage_source(stages: Stages) -> tuple[int, Callable[[int], StageTable]]:
    if isinstance(stages, Sequence):
        seq = stages
        return len(seq), lambda k: _coerce_table(seq[k], k)
    if isinstance(stages, StageProvider):
        prov = stages
        n = prov.n_steps
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise TableError('stages', f'n_steps = {n!r}: must be a non-negative integer')
        return int(n), lambda k: _coerce_table(prov.stage(k), k)
    raise TableError(
        'stages', f'got {type(stages).__name__}; expected a sequence of StageTable or an '
        'object with n_steps and stage(k)')


class _Prefetcher:
    """Runs ``make(k)`` for ``k = N-1..0`` in one background thread, one step ahead."""

    def __init__(self, n: int, make: Callable[[int], _Prep], depth: int = 2) -> None:
        self._q: queue.Queue[tuple[int, _Prep | None, BaseException | None]] = queue.Queue(depth)
        self._stop = threading.Event()
        self._n = n
        self._make = make
        self._thread = threading.Thread(target=self._run, name='dp-stage-prefetch', daemon=True)
        self._thread.start()

    def _put(self, item: tuple[int, _Prep | None, BaseException | None]) -> bool:
        while not self._stop.is_set():
            try:
                self._q.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def _run(self) -> None:
        for k in range(self._n - 1, -1, -1):
            if self._stop.is_set():
                return
            try:
                item: tuple[int, _Prep | None, BaseException | None] = (k, self._make(k), None)
            except BaseException as exc:  # forwarded to the consumer
                self._put((k, None, exc))
                return
            if not self._put(item):
                return

    def __iter__(self) -> Iterator[_Prep]:
        for _ in range(self._n):
            _, prep, exc = self._q.get()
            if exc is not None:
                raise exc
            if prep is None:  # pragma: no cover - internal invariant
                raise RuntimeError('prefetch thread returned no table')
            yield prep

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


# ---------------------------------------------------------------------------------------
# Solve
# ---------------------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------------------
# Closed loop
# ---------------------------------------------------------------------------------------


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
