"""Dynamic programming with a discrete state beside the continuous one.

The state is ``(x, d)``: ``x`` continuous on a :class:`~hev_dp_planner.solver.dp_core.DPGrid` (the
SoC), ``d`` one of ``n_discrete`` labels (for the HEV: the mode of the previous step). The
solver knows nothing about vehicles. A step is a :class:`ModalStage`: for every from-state
``d`` a :class:`~hev_dp_planner.solver.dp_core.StageTable` over the same ``n_u`` candidate controls
(cost and change of ``x`` of each control when the step starts in ``d``, so a switch cost
sits in the table of the state it leaves), and for every control the discrete state it leads
to, ``to_state[j]``. In table form that is a stage with from-state and to-state dimensions,
each control belonging to exactly one to-state. The recursion::

    V_N(x, d) = 0 if lo <= x <= hi else +inf                              (every d)
    V_k(x, d) = min_j  cost_k[d][j](x) + V_{k+1}(x + dx_k[d][j](x), to_state_k[j])

For each pair (from ``d``, to ``d'``) the minimisation over the controls leading to ``d'`` is
the one-dimensional Bellman update of :mod:`hev_dp_planner.solver.dp_core` with the interpolant of
``V_{k+1}(., d')`` (same nodes, snapping, tie and boundary-line rules, the same fast offset-
group reduction); ``V_k(., d)`` is the minimum over ``d'`` (ties: lower control index).
A pair whose tables are the same object for several ``d`` is prepared and evaluated once.

Boundary lines: for each ``d`` the feasible interval is the hull of the intervals reachable
through each ``d'``, ``x_low(k, d) = min_d' max(x_min, x_low(k+1, d') - max_j dx_j)`` (and
``x_high`` likewise), and the boundary values are the Bellman minimum at those states over
every pair. A grid state inside the hull that reaches no ``d'`` gets ``+inf``, which the
interpolation rules already handle. The window itself is the same for every ``d``.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol, Union, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from hev_dp_planner.solver import dp_kernel
from hev_dp_planner.solver.dp_core import (
    _BOUNDARY_CANDIDATE_TOL,
    SNAP_TOL,
    DPGrid,
    SolutionStatus,
    _interp,
    _row_tables,
    StageTable,
    TerminalWindow,
    _apply_2d,
    _apply_flat,
    _apply_groups,
    _bellman_at,
    _boundaries_2d,
    _coerce_table,
    _Nodes,
    _Prep,
    _prepare,
    _prepare_gathered,
    _realised,
    _Stats,
)
from hev_dp_planner.solver.dp_shifted import (_Groups, _Layout, lookup_shifted, no_feasible_control,
                         step_shifted)
from hev_dp_planner.errors import DPError, InfeasibleError, TableError

__all__ = ['ModalStage', 'ListedControls', 'ModalStageProvider', 'ModalSolution', 'ModalTrajectory',
           'solve_modal', 'lookup_modal', 'forward_modal']

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


class ModalStage:
    """One step of a problem with a discrete state.

    Parameters
    ----------
    tables : sequence of StageTable, length n_discrete
        ``tables[d]``: cost and ``dx`` of every control when the step starts in ``d``. All
        have the same number of controls ``n_u`` (and all are state-independent, or all
        state-dependent). The same object may stand for several ``d``.
    to_state : ndarray of int, shape (n_u,)
        The discrete state each control leads to, in ``0..n_discrete-1``.

    :meth:`switched` builds the compact form of a stage whose from-state tables differ
    from one base table by a few values per class of controls (switch costs): the solver
    then prepares a (from-state, to-state) pair once for every from-state whose prices on
    that to-state's controls are one constant, and adds the constant afterwards.
    """

    __slots__ = ('_tables', 'to_state', '_base', 'slot', 'extra_cost', 'extra_dx', 'aliases',
                 '_n_discrete', 'shifted', 'listed', '_listed_table')

    def __init__(self, tables: Sequence[StageTable], to_state: IntArray) -> None:
        tables = tuple(_coerce_table(t, None) for t in tables)
        if not tables:
            raise TableError('tables', 'no from-state table; give one per discrete state')
        n_u = tables[0].n_controls
        for d, t in enumerate(tables):
            if t.n_controls != n_u or t.state_dependent != tables[0].state_dependent:
                raise TableError('tables', f'table {d} has {t.n_controls} controls '
                                 f'({"state-dependent" if t.state_dependent else "1-D"}), table 0 '
                                 f'{n_u}: every from-state table lists the same controls')
        self._tables: tuple[StageTable, ...] | None = tables
        self._n_discrete = len(tables)
        self.to_state = _check_to_state(to_state, n_u, len(tables))
        self._base: StageTable | None = None
        self.listed: ListedControls | None = None
        self._listed_table: StageTable | None = None
        self.slot: IntArray | None = None
        self.extra_cost: FloatArray | None = None
        self.extra_dx: FloatArray | None = None
        self.aliases: dict[tuple[int, int], tuple[int, float]] = {}
        self.shifted = False

    @classmethod
    def switched(cls, base: StageTable, to_state: IntArray, slot: IntArray,
                 extra_cost: FloatArray, extra_dx: FloatArray,
                 aliases: dict[tuple[int, int], tuple[int, float]] | None = None,
                 shifted: bool = False) -> ModalStage:
        """The compact form: ``tables[d] = base + (extra_cost[d][slot], extra_dx[d][slot])``.

        ``slot`` (n_u,) gives each control's class, ``extra_cost`` and ``extra_dx``
        (n_discrete, n_slots) the price of each class from each from-state. ``aliases``
        ``{(d, t): (d0, c)}`` declares that from ``d`` the controls leading to ``t`` cost
        what they cost from ``d0`` plus the constant ``c`` (with the same ``dx``); the
        tables are materialised that way too. ``slot`` and ``to_state`` are best shared
        between steps (the solver caches what it derives from them by identity).

        ``shifted`` (a 1-D base table, no aliases): the solver evaluates the prices as a
        jump of the state before the step (:mod:`hev_dp_planner.solver.dp_shifted`), so that many
        discrete states cost one 1-D update per class of controls; a price of ``+inf``
        then marks a switch that is impossible from that state."""
        self = object.__new__(cls)
        base = _coerce_table(base, None)
        xc = np.asarray(extra_cost, dtype=np.float64)
        xd = np.asarray(extra_dx, dtype=np.float64)
        slot = np.asarray(slot)
        n_u = base.n_controls
        if xc.ndim != 2 or xd.shape != xc.shape:
            raise TableError('extra_cost', f'shapes {xc.shape}, {xd.shape}: expected two '
                             '(n_discrete, n_slots) arrays')
        if slot.shape != (n_u,) or (n_u and (int(slot.min()) < 0
                                            or int(slot.max()) >= xc.shape[1])):
            raise TableError('slot', f'shape {slot.shape}: expected one class in '
                             f'0..{xc.shape[1] - 1} per control ({n_u},)')
        if shifted:
            if base.state_dependent or aliases:
                raise TableError('shifted', 'a shifted stage needs a 1-D base table and no '
                                 'aliases')
            if np.isnan(xc).any() or (xc == -np.inf).any() or not np.isfinite(
                    xd[np.isfinite(xc)]).all():
                raise TableError('extra_cost', 'shifted prices: cost finite or +inf (an '
                                 'impossible switch), dx finite where the cost is')
            xd = np.where(np.isfinite(xc), xd, 0.0)
        elif not (np.isfinite(xc).all() and np.isfinite(xd).all()):
            raise TableError('extra_cost', 'switch prices must be finite (mark an infeasible '
                             'control with +inf in the base table)')
        self._tables = None
        self._n_discrete = int(xc.shape[0])
        self.to_state = _check_to_state(to_state, n_u, self._n_discrete)
        self._base, self.slot, self.extra_cost, self.extra_dx = base, slot, xc, xd
        self.listed = None
        self._listed_table = None
        self.aliases = dict(aliases or {})
        self.shifted = bool(shifted)
        return self

    @classmethod
    def switched_listed(cls, listed: ListedControls, cost: FloatArray, dx: FloatArray,
                        extra_cost: FloatArray, extra_dx: FloatArray) -> ModalStage:
        """A shifted compact stage (:meth:`switched` with ``shifted=True``) whose base
        table lists only the controls ``listed.index`` (``cost``, ``dx`` of those, in that
        order): every other control of ``listed.slot`` is infeasible from every from-state.
        The solver works on the listed controls alone and answers in the full list's
        indices; :attr:`base` (the table of every control) is widened on first use. The
        arrays are taken as :meth:`_trusted_switched` takes them (the batch builder's)."""
        self = cls._trusted_switched(StageTable._trusted(cost, dx), listed.to_listed,
                                     listed.slot_listed, extra_cost, extra_dx, shifted=True)
        self._listed_table = self._base
        self._base = None
        self.listed = listed
        self.to_state = listed.to_state
        self.slot = listed.slot
        return self

    @property
    def base(self) -> StageTable | None:
        """The compact form's base table (every control; widened from the listed controls
        on first use for :meth:`switched_listed`), None for the tables form."""
        if self._base is None and self.listed is not None:
            assert self._listed_table is not None
            self._base = self.listed.widen(self._listed_table)
        return self._base

    def solver_view(self) -> tuple[StageTable, IntArray, IntArray, IntArray | None]:
        """What the solver works on for a compact stage: the base table, slots and
        to-states of the controls it lists, and their indices in the full list (None: it
        lists every control)."""
        if self.listed is not None:
            assert self._listed_table is not None
            return (self._listed_table, self.listed.slot_listed, self.listed.to_listed,
                    self.listed.index)
        assert self._base is not None and self.slot is not None
        return self._base, self.slot, self.to_state, None

    @classmethod
    def _trusted_switched(cls, base: StageTable, to_state: IntArray, slot: IntArray,
                          extra_cost: FloatArray, extra_dx: FloatArray,
                          aliases: dict[tuple[int, int], tuple[int, float]] | None = None,
                          shifted: bool = False) -> ModalStage:
        """:meth:`switched` from arrays a producer already guarantees valid: ``base`` a
        :class:`StageTable` (1-D when ``shifted``), ``to_state`` int64 and ``slot`` integer
        of shape (n_u,) in range, ``extra_cost`` and ``extra_dx`` float64 (n_discrete,
        n_slots), the prices finite (``shifted``: cost finite or ``+inf``, ``dx`` finite
        where the cost is). No checks and no copies (the HEV problem's batch builder, whose
        tests compare it with the checked path); the same stage as :meth:`switched`."""
        self = object.__new__(cls)
        if shifted:
            extra_dx = np.where(np.isfinite(extra_cost), extra_dx, 0.0)
        self._tables = None
        self._n_discrete = int(extra_cost.shape[0])
        self.to_state = to_state
        self._base, self.slot, self.extra_cost, self.extra_dx = base, slot, extra_cost, extra_dx
        self.listed = None
        self._listed_table = None
        self.aliases = dict(aliases) if aliases else {}
        self.shifted = bool(shifted)
        return self

    @property
    def compact(self) -> bool:
        return self._base is not None or self.listed is not None

    @property
    def tables(self) -> tuple[StageTable, ...]:
        """Every from-state's table (materialised on each access for the compact form)."""
        if self._tables is not None:
            return self._tables
        return tuple(self.table(d) for d in range(self._n_discrete))

    def table(self, d: int) -> StageTable:
        """The table of from-state ``d``."""
        if self._tables is not None:
            return self._tables[d]
        assert self.base is not None and self.slot is not None
        assert self.extra_cost is not None and self.extra_dx is not None
        b = self.base
        cost = b.cost + self.extra_cost[d][self.slot]
        dx = b.dx + self.extra_dx[d][self.slot]
        for (dd, t), (d0, c) in self.aliases.items():
            if dd != d:
                continue
            idx = self.to_state == t
            cost[..., idx] = (b.cost[..., idx] + self.extra_cost[d0][self.slot[idx]]) + c
            dx[..., idx] = b.dx[..., idx] + self.extra_dx[d0][self.slot[idx]]
        return StageTable._trusted(cost, dx)

    @property
    def n_discrete(self) -> int:
        return self._n_discrete

    @property
    def n_controls(self) -> int:
        return int(self.to_state.size)

    @property
    def state_dependent(self) -> bool:
        if self.compact:
            return self.solver_view()[0].state_dependent
        return self.tables[0].state_dependent

    def any_finite(self) -> bool:
        """Whether some control is feasible from some from-state."""
        if self.compact:
            return bool(np.isfinite(self.solver_view()[0].cost).any())
        return any(bool(np.isfinite(t.cost).any()) for t in self.tables)


class ListedControls:
    """The controls the stages of :meth:`ModalStage.switched_listed` list, out of a full list
    of ``slot.size`` (the others are infeasible in every from-state of those stages), shared
    by those stages.

    Args:
        index: the listed controls' indices in the full list, increasing.
        slot, to_state: every control's slot and to-state (the full list's).
    """

    __slots__ = ('index', 'slot', 'to_state', 'slot_listed', 'to_listed')

    def __init__(self, index: IntArray, slot: IntArray, to_state: IntArray) -> None:
        idx = np.asarray(index, dtype=np.int64)
        n = int(np.asarray(slot).size)
        if idx.ndim != 1 or (idx.size and (idx[0] < 0 or idx[-1] >= n
                                           or bool((np.diff(idx) <= 0).any()))):
            raise TableError('index', f'listed controls must be increasing indices in '
                             f'0..{n - 1}')
        if np.asarray(to_state).shape != (n,):
            raise TableError('to_state', f'shape {np.asarray(to_state).shape}: expected ({n},)')
        self.index = idx
        self.slot = slot
        self.to_state = to_state
        self.slot_listed = np.asarray(slot)[idx].astype(np.int64)
        self.to_listed = np.asarray(to_state)[idx].astype(np.int64)

    def widen(self, table: StageTable) -> StageTable:
        """A table of the listed controls as one of every control (+inf, dx 0 elsewhere)."""
        cost = np.full(self.slot.size, np.inf)
        dx = np.zeros(self.slot.size)
        cost[self.index] = table.cost
        dx[self.index] = table.dx
        return StageTable._trusted(cost, dx)

    def position(self, j: int) -> int:
        """Where control ``j`` of the full list is listed; -1 if it is not."""
        i = int(np.searchsorted(self.index, j))
        return i if i < self.index.size and int(self.index[i]) == j else -1


def _check_to_state(to_state: IntArray, n_u: int, n_discrete: int) -> IntArray:
    to = np.asarray(to_state)
    if to.shape != (n_u,) or not np.issubdtype(to.dtype, np.integer):
        raise TableError('to_state', f'shape {to.shape}, dtype {to.dtype}: expected one '
                         f'integer discrete state per control ({n_u},)')
    if n_u and (int(to.min()) < 0 or int(to.max()) >= n_discrete):
        raise TableError('to_state', f'values in [{int(to.min())}, {int(to.max())}] must lie '
                         f'in 0..{n_discrete - 1} (one table per discrete state)')
    return to.astype(np.int64, copy=False)


@runtime_checkable
class ModalStageProvider(Protocol):
    """Lazy source of modal stages: ``n_steps`` and ``stage(k)``, called once per step from
    ``N-1`` down to 0."""

    @property
    def n_steps(self) -> int:
        ...

    def stage(self, k: int) -> ModalStage:
        ...


ModalStages = Union[Sequence[ModalStage], ModalStageProvider]


@dataclass(frozen=True, eq=False)
class ModalSolution(SolutionStatus):
    """Result of :func:`solve_modal`; arrays carry the discrete state as their second axis.

    Attributes
    ----------
    value : ndarray, shape (N+1, n_discrete, n_x)
    policy : ndarray of int32, shape (N, n_discrete, n_x)
        Optimal control index (into the step's controls), ``-1`` where none is feasible.
    node_low, node_high, value_low, value_high : ndarray, shape (N+1, n_discrete)
        Boundary nodes (grid positions) and their values; NaN where the interval is empty.
    infeasible_from : int or None
        The last step at which no ``(x, d)`` has a finite cost-to-go; None when feasible.
    """

    grid: DPGrid
    terminal: TerminalWindow
    n_discrete: int
    value: FloatArray
    policy: NDArray[np.int32]
    node_low: FloatArray
    node_high: FloatArray
    value_low: FloatArray
    value_high: FloatArray
    no_control_steps: tuple[int, ...]
    infeasible_from: int | None
    message: str
    solve_seconds: float
    stats: dict[str, float] = field(default_factory=dict)

    def feasible_interval(self, k: int, d: int) -> tuple[float, float] | None:
        """Feasible interval of ``x`` at step ``k`` in discrete state ``d`` (None if empty)."""
        a, b = float(self.node_low[k, d]), float(self.node_high[k, d])
        if math.isnan(a) or math.isnan(b):
            return None
        g = self.grid
        return g.x_min + a * g.dx, g.x_min + b * g.dx

    def nodes(self, k: int, d: int) -> _Nodes:
        return _Nodes(float(self.node_low[k, d]), float(self.value_low[k, d]),
                      float(self.node_high[k, d]), float(self.value_high[k, d]),
                      self.value[k, d])

    def value_at(self, k: int, x: float, d: int) -> float:
        """``V_k(x, d)`` interpolated with the boundary-line nodes."""
        q = np.array([(x - self.grid.x_min) / self.grid.dx])
        return float(_interp(self.nodes(k, d), q)[0])

    def raise_for_status(self) -> None:
        if self.infeasible_from is not None:
            raise InfeasibleError(self.message, step=self.infeasible_from)


@dataclass(frozen=True, eq=False)
class ModalTrajectory:
    """Forward simulation of the policy (:func:`forward_modal`): ``x`` and ``d`` have N+1
    entries, the others N."""

    x: FloatArray
    d: IntArray
    control: NDArray[np.int32]
    stage_cost: FloatArray
    cost_to_go: FloatArray
    total_cost: float
    in_window: bool


class _Pair:
    """The controls of one (from-table, to-state) pair, prepared for the 1-D update."""

    __slots__ = ('idx', 'prep')

    def __init__(self, idx: IntArray, prep: _Prep) -> None:
        self.idx = idx
        self.prep = prep


#: a pair and the constant its from-state adds to every cost of it
_Entry = tuple[_Pair, float]


class _PrepCache:
    """Prepared pairs of recent stages, bounded by the numbers they hold (steps that share
    a stage object share its pairs; a route without repeated steps gains nothing from
    keeping them all, and they would fill the memory)."""

    def __init__(self, max_elements: int = 24_000_000) -> None:
        self._d: OrderedDict[tuple[int, int, int], tuple[object, _Pair, int]] = OrderedDict()
        self._size = 0
        self._max = max_elements

    def get(self, key: tuple[int, int, int]) -> _Pair | None:
        hit = self._d.get(key)
        if hit is None:
            return None
        self._d.move_to_end(key)
        return hit[1]

    def put(self, key: tuple[int, int, int], owner: object, pair: _Pair) -> None:
        n = int(pair.idx.size) * 6
        self._d[key] = (owner, pair, n)
        self._size += n
        while self._size > self._max and len(self._d) > 1:
            _, (_, _, m) = self._d.popitem(last=False)
            self._size -= m


_STATIC: dict[tuple[int, ...], tuple[tuple[object, ...], object]] = {}


def _static(key_objs: tuple[object, ...], make: Callable[[], object]) -> object:
    """What is derived from arrays shared by many stages (to-state lists, slots), by id."""
    key = tuple(id(o) for o in key_objs)
    hit = _STATIC.get(key)
    if hit is not None and all(a is b for a, b in zip(hit[0], key_objs)):
        return hit[1]
    if len(_STATIC) > 64:
        _STATIC.clear()
    val = make()
    _STATIC[key] = (key_objs, val)
    return val


def _by_to(stage: ModalStage) -> list[IntArray]:
    to, D = stage.to_state, stage.n_discrete
    return _static((to,), lambda: [np.flatnonzero(to == t) for t in range(D)])  # type: ignore


def _slot_mask(slot: IntArray, by_to: list[IntArray], n_slots: int) -> NDArray[np.bool_]:
    used = np.zeros((len(by_to), n_slots), dtype=bool)
    for t, idx in enumerate(by_to):
        used[t, np.unique(slot[idx])] = True
    return used


def _pairs_of(stage: ModalStage, k: int, h: float, n_x: int, groups: bool,
              cache: _PrepCache, rows: Sequence[int] | None = None
              ) -> list[list[_Entry | None]]:
    """``pairs[d][t]``: the prepared sub-table and its constant, or None when no control
    leads to ``t`` (rows not asked for stay None)."""
    D = stage.n_discrete
    want = range(D) if rows is None else rows
    out: list[list[_Entry | None]] = [[None] * D for _ in range(D)]
    by_to = _by_to(stage)

    def prepared(key: tuple[int, int, int], idx: IntArray, sub: Callable[[], StageTable]
                 ) -> _Pair:
        pair = cache.get(key)
        if pair is None:
            pair = _Pair(idx, _prepare(k, sub(), h, n_x, groups))
            cache.put(key, stage, pair)
        return pair

    def gathered(key: tuple[int, int, int], idx: IntArray, d: int | None) -> _Pair:
        # a compact stage's sub-table (with from-state d's prices), gathered in the kernel
        pair = cache.get(key)
        if pair is None:
            assert base is not None and slot is not None and xc is not None and xd is not None
            p = (_prepare_gathered(k, base, idx, h, n_x, groups) if d is None else
                 _prepare_gathered(k, base, idx, h, n_x, groups, slot, xc[d], xd[d]))
            pair = _Pair(idx, p)
            cache.put(key, stage, pair)
        return pair

    if not stage.compact:
        tables = stage.tables
        for d in want:
            table = tables[d]
            for t, idx in enumerate(by_to):
                if idx.size == 0:
                    continue
                if table.state_dependent:
                    sub = lambda: StageTable(table.cost[:, idx], table.dx[:, idx])  # noqa: E731
                else:
                    sub = lambda: StageTable(table.cost[idx], table.dx[idx])  # noqa: E731
                out[d][t] = (prepared((id(table), t, -2), idx, sub), 0.0)
        return out
    base, slot = stage.base, stage.slot
    xc, xd = stage.extra_cost, stage.extra_dx
    assert base is not None and slot is not None and xc is not None and xd is not None
    # which slots each to-state's controls use (shared by every stage with these arrays)
    used: NDArray[np.bool_] = np.asarray(
        _static((stage.to_state, slot), lambda: _slot_mask(slot, by_to, xc.shape[1])), dtype=bool)
    # per (from-state, to-state): no dx price and one constant cost price on its controls
    masked = np.where(used[None, :, :], xc[:, None, :], np.inf)           # (D, T, n_slots)
    c_lo = masked.min(axis=2)
    c_hi = np.where(used[None, :, :], xc[:, None, :], -np.inf).max(axis=2)
    no_dx = ~((xd != 0.0).astype(np.int64) @ used.T.astype(np.int64)).astype(bool)
    shared = no_dx & (c_lo == c_hi)
    need = set(want)
    for (d, t), (d0, _c) in stage.aliases.items():
        if d in need:
            need.add(d0)
    for t, idx in enumerate(by_to):
        if idx.size == 0:
            continue
        for d in sorted(need):
            if (d, t) in stage.aliases:
                continue
            if shared[d, t]:
                # the base table's controls plus one constant: prepared once for every d
                out[d][t] = (gathered((id(stage), t, -1), idx, None), float(c_lo[d, t]))
            else:
                out[d][t] = (gathered((id(stage), t, d), idx, d), 0.0)
        for (d, tt), (d0, c) in stage.aliases.items():
            if tt == t and d in need:
                e = out[d0][t]
                out[d][t] = None if e is None else (e[0], e[1] + c)
    if rows is not None:
        for d in range(D):
            if d not in rows:
                out[d] = [None] * D
    return out


def _apply(p: _Prep, nodes: _Nodes, n_x: int, st: _Stats) -> tuple[FloatArray, IntArray]:
    if p.two_d:
        return _apply_2d(p, nodes, n_x)
    if p.flat:
        return _apply_flat(p, nodes, n_x)
    return _apply_groups(p, nodes, n_x, st)


def _merge(best: FloatArray, arg: IntArray, v: FloatArray, j: IntArray) -> None:
    """Keep the lower value per state; on equal values the lower control index."""
    upd = (v < best) | ((v == best) & (j >= 0) & ((arg < 0) | (j < arg)))
    best[upd] = v[upd]
    arg[upd] = j[upd]


def _stage_source(stages: ModalStages) -> tuple[int, Callable[[int], ModalStage]]:
    if isinstance(stages, Sequence):
        seq = stages
        return len(seq), lambda k: seq[k]
    if isinstance(stages, ModalStageProvider):
        prov = stages
        return int(prov.n_steps), prov.stage
    raise TableError('stages', f'got {type(stages).__name__}; expected a sequence of '
                     'ModalStage or an object with n_steps and stage(k)')


def solve_modal(stages: ModalStages, grid: DPGrid, terminal: TerminalWindow,
                progress: Callable[[int, int], None] | None = None, *,
                on_infeasible: str = 'return') -> ModalSolution:
    """Solve the DP with the discrete state backwards (boundary-line method).

    Parameters
    ----------
    stages : sequence of ModalStage or ModalStageProvider
        One stage per step; every stage has the same ``n_discrete``.
    grid, terminal
        As for :func:`hev_dp_planner.solver.dp_core.solve`.
    progress : callable(done, total), optional
    on_infeasible : {'return', 'raise'}

    Returns
    -------
    ModalSolution
    """
    t_start = time.perf_counter()
    if on_infeasible not in ('return', 'raise'):
        raise DPError(f"on_infeasible = {on_infeasible!r}: use 'return' or 'raise'")
    N, get = _stage_source(stages)
    if N < 1:
        raise TableError('stages', 'no steps (N = 0); give at least one stage')
    n_x, h = grid.n, grid.dx
    first = get(N - 1)
    D = first.n_discrete
    V = np.full((N + 1, D, n_x), np.inf)
    pol = np.full((N, D, n_x), -1, dtype=np.int32)
    node_lo = np.full((N + 1, D), np.nan)
    node_hi = np.full((N + 1, D), np.nan)
    v_lo = np.full((N + 1, D), np.nan)
    v_hi = np.full((N + 1, D), np.nan)
    pos = np.arange(n_x, dtype=np.float64)
    st = _Stats()
    infeasible_from: int | None = None
    reason = ''
    no_control: list[int] = []

    a, b = max((terminal.lo - grid.x_min) / h, 0.0), min((terminal.hi - grid.x_min) / h, n_x - 1.0)
    if a > b + SNAP_TOL:
        infeasible_from = N
        reason = (f'the terminal window [{terminal.lo!r}, {terminal.hi!r}] does not intersect '
                  f'the state range [{grid.x_min!r}, {grid.x_last!r}]')
    else:
        if a > b:
            a = b = 0.5 * (a + b)
        V[N] = np.where((pos >= a - SNAP_TOL) & (pos <= b + SNAP_TOL), 0.0, np.inf)
        node_lo[N], node_hi[N], v_lo[N], v_hi[N] = a, b, 0.0, 0.0

    # pairs prepared once per stage object (steps with equal route speeds share stages)
    cache = _PrepCache()
    rows_cache: OrderedDict[int, tuple[ModalStage, list[list[_Entry | None]]]] = OrderedDict()
    shifted_cache: OrderedDict[int, tuple[ModalStage, list[_Prep] | _Layout, _Groups]] = \
        OrderedDict()

    def nodes_of(kk: int, used: set[int] | None = None) -> list[_Nodes]:
        # (only the to-states ``used`` when given, the others empty)
        return [_Nodes(node_lo[kk, t], v_lo[kk, t], node_hi[kk, t], v_hi[kk, t], V[kk, t])
                if used is None or t in used else _NO_NODES for t in range(D)]
    for k in range(N - 1, -1, -1):
        stage = first if k == N - 1 else get(k)
        if not isinstance(stage, ModalStage):
            raise TableError('stages', f'got {type(stage).__name__}, expected a ModalStage',
                             step=k)
        if stage.n_discrete != D:
            raise TableError('stages', f'{stage.n_discrete} discrete states, step {N - 1} has '
                             f'{D}: every step has the same discrete states', step=k)
        st.steps += 1
        if infeasible_from is not None:
            if not stage.any_finite():
                no_control.append(k)
            if progress is not None:
                progress(N - k, N)
            continue
        if stage.shifted:
            preps, groups = _shifted_preps(stage, k, h, n_x, shifted_cache)
            if no_feasible_control(preps):
                no_control.append(k)
                infeasible_from, reason = k, _NO_CONTROL.format(k=k, n=stage.n_controls)
                continue
            # (the compiled step builds the nodes itself)
            nodes_next = [] if isinstance(preps, _Layout) else nodes_of(
                k + 1, {int(groups.to[g]) for g, p in enumerate(preps) if not p.empty})
            assert stage.extra_cost is not None and stage.extra_dx is not None
            (V[k], pk, node_lo[k], node_hi[k], v_lo[k], v_hi[k]) = step_shifted(
                preps, groups, stage.extra_cost, stage.extra_dx, h, n_x, nodes_next,
                node_lo[k + 1], node_hi[k + 1], lambda p, nd: _apply(p, nd, n_x, st),
                V[k + 1], v_lo[k + 1], v_hi[k + 1], st)
            pol[k] = pk.astype(np.int32)
            if _unreachable(V[k], v_lo[k], v_hi[k]):
                infeasible_from, reason = k, _UNREACHABLE.format(k=k)
            if progress is not None:
                progress(N - k, N)
            continue
        hit = rows_cache.get(id(stage))
        if hit is not None and hit[0] is stage:
            pairs = hit[1]
        else:
            pairs = _pairs_of(stage, k, h, n_x, True, cache)
            rows_cache[id(stage)] = (stage, pairs)
            if len(rows_cache) > 256:
                rows_cache.popitem(last=False)
        if all(e is None or e[0].prep.empty for row in pairs for e in row):
            no_control.append(k)
            infeasible_from, reason = k, _NO_CONTROL.format(k=k, n=stage.n_controls)
            continue
        nodes_next = nodes_of(k + 1)
        done: dict[tuple[int, int], tuple[FloatArray, IntArray]] = {}
        for d in range(D):
            best = np.full(n_x, np.inf)
            arg = np.full(n_x, -1, dtype=np.int64)
            lo_d, hi_d = math.inf, -math.inf
            ends: list[tuple[float, float] | None] = [None] * D
            for t in range(D):
                e = pairs[d][t]
                if e is None:
                    continue
                pr, shift = e
                if pr.prep.empty or nodes_next[t].P.size == 0:
                    continue
                key = (id(pr), t)
                res = done.get(key)
                if res is None:
                    vk, loc = _apply(pr.prep, nodes_next[t], n_x, st)
                    glob = np.where(loc >= 0, pr.idx[np.maximum(loc, 0)], -1)
                    res = (vk, glob)
                    done[key] = res
                _merge(best, arg, res[0] + shift if shift else res[0], res[1])
                a1, b1 = float(node_lo[k + 1, t]), float(node_hi[k + 1, t])
                p = pr.prep
                ab = (_boundaries_2d(p, a1, b1, n_x) if p.two_d else
                      (max(a1 - p.umax, 0.0), min(b1 - p.umin, float(n_x - 1))))
                if ab is not None and ab[0] <= ab[1] + SNAP_TOL:
                    lo_d, hi_d = min(lo_d, ab[0]), max(hi_d, ab[1])
                    ends[t] = ab
            V[k, d] = best
            pol[k, d] = arg.astype(np.int32)
            if lo_d > hi_d:
                continue            # (x, d) cannot reach the window from this step
            collapsed = lo_d > hi_d - SNAP_TOL
            if collapsed:
                lo_d = hi_d = 0.5 * (lo_d + hi_d)
            node_lo[k, d], node_hi[k, d] = lo_d, hi_d
            v_lo[k, d] = _modal_boundary_value(pairs[d], nodes_next, lo_d, best, n_x,
                                               None if collapsed else ends, 0)
            v_hi[k, d] = _modal_boundary_value(pairs[d], nodes_next, hi_d, best, n_x,
                                               None if collapsed else ends, 1)
        if _unreachable(V[k], v_lo[k], v_hi[k]):
            infeasible_from, reason = k, _UNREACHABLE.format(k=k)
        if progress is not None:
            progress(N - k, N)

    if infeasible_from is not None:
        V[:infeasible_from + 1] = np.inf
        pol[:infeasible_from + 1] = -1
        for arr in (node_lo, node_hi, v_lo, v_hi):
            arr[:infeasible_from + 1] = np.nan
        message = (f'infeasible from step {infeasible_from} (steps 0..{infeasible_from} have no '
                   f'feasible state): {reason}')
    else:
        message = 'optimal'
    sol = ModalSolution(grid, terminal, D, V, pol, node_lo, node_hi, v_lo, v_hi,
                        tuple(sorted(no_control)), infeasible_from, message,
                        time.perf_counter() - t_start, st.as_dict())
    if on_infeasible == 'raise':
        sol.raise_for_status()
    return sol


_NO_CONTROL = ('step {k} has no feasible control (all {n} controls have cost +inf in every '
               'discrete state): no trajectory can pass it')
_UNREACHABLE = ('at step {k} no state in any discrete state reaches the terminal window (the '
                'route needs more than the controls can give, or the window is too narrow)')


def _unreachable(v: FloatArray, v_lo: FloatArray, v_hi: FloatArray) -> bool:
    """Whether no (x, d) of a step has a finite cost-to-go."""
    return not (np.isfinite(v).any() or np.isfinite(v_lo).any() or np.isfinite(v_hi).any())


def _shifted_preps(stage: ModalStage, k: int, h: float, n_x: int,
                   memo: OrderedDict[int, tuple[ModalStage, list[_Prep] | _Layout, _Groups]]
                   ) -> tuple[list[_Prep] | _Layout, _Groups]:
    """The prepared (slot, to-state) groups of a shifted stage, once per stage object (the
    steps that share a stage share them); a group without a feasible control (power-split
    off the bands' centres, ...) is not prepared."""
    hit = memo.get(id(stage))
    if hit is not None and hit[0] is stage:
        return hit[1], hit[2]
    # (a stage listing some controls: its groups over those, the policy in full-list indices)
    base, slot, to, index = stage.solver_view()
    groups: _Groups = _static((slot, to, index), lambda: _Groups(slot, to, index))  # type: ignore[assignment]
    if dp_kernel.enabled():     # every group prepared and laid out in one compiled call
        lay = _Layout(base, groups, h)
        memo[id(stage)] = (stage, lay, groups)
        if len(memo) > 256:
            memo.popitem(last=False)
        return lay, groups
    live = groups.with_any(np.isfinite(base.cost))
    preps = [_prepare_gathered(k, base, idx, h, n_x, True) if ok else _NO_FEASIBLE_CONTROL
             for idx, ok in zip(groups.idx, live.tolist())]
    memo[id(stage)] = (stage, preps, groups)
    if len(memo) > 256:
        memo.popitem(last=False)
    return preps, groups


#: the nodes of a to-state no control of a step leads to (never read)
_NO_NODES = _Nodes(math.nan, math.nan, math.nan, math.nan, np.empty(0))


def _no_feasible_control() -> _Prep:
    p = _Prep()
    p.empty = True
    return p


#: the preparation of a group without a feasible control
_NO_FEASIBLE_CONTROL = _no_feasible_control()


def _modal_boundary_value(row: list[_Entry | None], nodes_next: list[_Nodes], a: float,
                          best: FloatArray, n_x: int,
                          ends: list[tuple[float, float] | None] | None = None,
                          side: int = 0) -> float:
    """The Bellman minimum at a boundary node ``a`` (the grid value on a grid point).

    With ``ends`` (each to-state's reachable interval, whose hull the node is an end of),
    only the to-states whose interval ends there count, each with its extreme controls
    (``top`` at the low end, ``bot`` at the high end): from the low end of an interval only
    the controls of largest dx land inside it (as in :func:`dp_core.solve`); a to-state whose
    interval starts above the node is out of reach."""
    if a == math.floor(a) and 0 <= a <= n_x - 1:
        return float(best[int(a)])
    if ends is None:
        return _bellman_modal(row, nodes_next, a, n_x)[1]
    tol = _BOUNDARY_CANDIDATE_TOL
    best_j, best_v = -1, math.inf
    for t, e in enumerate(row):
        if e is None or e[0].prep.empty or ends[t] is None:
            continue
        pr, shift = e
        p = pr.prep
        end = ends[t][side]  # type: ignore[index]
        if p.two_d:
            j, v = _bellman_at(p, nodes_next[t], a, n_x)
        elif abs(end - a) <= tol:
            j, v = _bellman_at(p, nodes_next[t], a, n_x, p.top if side == 0 else p.bot)
        elif (side == 0 and end > a) or (side == 1 and end < a):
            continue            # the node lies outside this to-state's interval
        else:                   # pragma: no cover - the node is the hull's end
            j, v = _bellman_at(p, nodes_next[t], a, n_x)
        if j < 0:
            continue
        v += shift
        jg = int(pr.idx[j])
        if v < best_v or (v == best_v and jg < best_j):
            best_j, best_v = jg, v
    return best_v


def _bellman_modal(row: list[_Entry | None], nodes_next: list[_Nodes], q0: float,
                   n_x: int) -> tuple[int, float]:
    """``min`` over every to-state of the Bellman minimum at grid position ``q0``."""
    best_j, best_v = -1, math.inf
    for t, e in enumerate(row):
        if e is None or e[0].prep.empty:
            continue
        pr, shift = e
        j, v = _bellman_at(pr.prep, nodes_next[t], q0, n_x)
        if j < 0:
            continue
        v += shift
        jg = int(pr.idx[j])
        if v < best_v or (v == best_v and jg < best_j):
            best_j, best_v = jg, v
    return best_j, best_v


def lookup_modal(solution: ModalSolution, stage: ModalStage, k: int, x: float,
                 d: int, outside_penalty: float | None = None) -> tuple[int, float]:
    """Optimal control at step ``k`` for a measured (off-grid) ``x`` in discrete state ``d``.

    ``outside_penalty`` (cost per unit of ``x``) makes the look-up soft: a target outside the
    feasible interval of ``V_{k+1}`` takes the value at the nearest end of the interval plus
    the penalty times the distance, so a state that has left the feasible tube (a plant that
    did not do what the model said) still gets the control that leads back towards it.

    Returns ``(control index, expected cost-to-go)``; ``(-1, inf)`` when no control keeps the
    window reachable.
    """
    if not 0 <= k < solution.n_steps:
        raise DPError(f'k = {k!r}: must be an integer step in 0..{solution.n_steps - 1}')
    if not 0 <= d < solution.n_discrete:
        raise DPError(f'd = {d!r}: must be a discrete state in 0..{solution.n_discrete - 1}')
    if not math.isfinite(x):
        raise DPError(f'x = {x!r}: the state must be finite')
    if outside_penalty is not None and not (math.isfinite(outside_penalty)
                                            and outside_penalty > 0.0):
        raise DPError(f'outside_penalty = {outside_penalty!r}: must be a positive number')
    g = solution.grid
    if stage.compact and stage.shifted:
        assert stage.extra_cost is not None and stage.extra_dx is not None
        base, slot, to, index = stage.solver_view()
        j, v = lookup_shifted(
            base, slot, to, stage.extra_cost, stage.extra_dx, d,
            (x - g.x_min) / g.dx, g.dx, solution.node_low[k + 1], solution.value_low[k + 1],
            solution.node_high[k + 1], solution.value_high[k + 1], solution.value[k + 1],
            None if outside_penalty is None else outside_penalty * g.dx)
        # (the listed controls keep the full list's order: the same tie rule)
        return (int(index[j]) if index is not None and j >= 0 else j), v
    row = _lookup_pairs(stage, k, g, d)
    nodes_next = [solution.nodes(k + 1, t) for t in range(solution.n_discrete)]
    q0 = (x - g.x_min) / g.dx
    if outside_penalty is None:
        return _bellman_modal(row, nodes_next, q0, g.n)
    best_j, best_v = -1, math.inf
    for t, e in enumerate(row):
        if e is None:
            continue
        pr, shift = e
        p = pr.prep
        if p.empty or nodes_next[t].P.size == 0:
            continue
        if p.two_d:
            rt = _row_tables(p, q0, g.n)
            if rt is None:
                continue
            cost, du = rt
            glob = pr.idx
        else:
            cost, du, glob = p.c, p.u, pr.idx[p.J]
        q = q0 + du
        nd = nodes_next[t]
        qc = np.clip(q, nd.P[0], nd.P[-1])
        vals = cost + _interp(nd, qc) + outside_penalty * g.dx * np.abs(q - qc) + shift
        a = int(np.argmin(vals))
        v = float(vals[a])
        if v < best_v or (v == best_v and int(glob[a]) < best_j):
            best_j, best_v = int(glob[a]), v
    return (best_j, best_v) if best_v < math.inf else (-1, math.inf)


_LOOKUP: OrderedDict[tuple[int, int], tuple[ModalStage, tuple[float, int], list[_Entry | None]]] \
    = OrderedDict()
_LOOKUP_SIZE = 256
_LOOKUP_PREPS = _PrepCache(8_000_000)


def _lookup_pairs(stage: ModalStage, k: int, g: DPGrid, d: int) -> list[_Entry | None]:
    key = (id(stage), d)
    hit = _LOOKUP.get(key)
    if hit is not None and hit[0] is stage and hit[1] == (g.dx, g.n):
        return hit[2]
    row = _pairs_of(stage, k, g.dx, g.n, False, _LOOKUP_PREPS, rows=[d])[d]
    if len(_LOOKUP) >= _LOOKUP_SIZE:
        _LOOKUP.popitem(last=False)
    _LOOKUP[key] = (stage, (g.dx, g.n), row)
    return row


def _realised_modal(stage: ModalStage, g: DPGrid, d: int, j: int, x: float
                    ) -> tuple[float, float]:
    """Stage cost and change of x of control ``j`` from ``d`` at state ``x``."""
    if stage.compact and not stage.state_dependent:
        assert stage.slot is not None
        assert stage.extra_cost is not None and stage.extra_dx is not None
        s = int(stage.slot[j])
        dd, c = d, 0.0
        alias = stage.aliases.get((d, int(stage.to_state[j])))
        if alias is not None:
            dd, c = alias
        base, _slot, _to, index = stage.solver_view()
        i = j if index is None else stage.listed.position(j)  # type: ignore[union-attr]
        # (a control the stage does not list: +inf and dx 0 in its base table)
        cost_j, dx_j = (float(base.cost[i]), float(base.dx[i])) if i >= 0 else (math.inf, 0.0)
        cost = (cost_j + float(stage.extra_cost[dd, s])) + c
        return cost, dx_j + float(stage.extra_dx[dd, s])
    return _realised(stage.table(d), g, j, x)


def forward_modal(solution: ModalSolution, stages: ModalStages, x0: float,
                  d0: int) -> ModalTrajectory:
    """Simulate the policy from ``(x0, d0)`` with continuous ``x``: at every step the Bellman
    minimum is re-evaluated at the actual state (:func:`lookup_modal`), the chosen control's
    table values are applied and ``d`` becomes its to-state."""
    solution.raise_for_status()
    N, get = _stage_source(stages)
    if N != solution.n_steps:
        raise DPError(f'stages has {N} steps, the solution {solution.n_steps}')
    xs = np.empty(N + 1)
    ds = np.empty(N + 1, dtype=np.int64)
    ctrl = np.full(N, -1, dtype=np.int32)
    cost = np.zeros(N)
    ctg = np.zeros(N)
    x, d = float(x0), int(d0)
    xs[0], ds[0] = x, d
    g = solution.grid
    for k in range(N):
        stage = get(k)
        j, v = lookup_modal(solution, stage, k, x, d)
        if j < 0:
            interval = solution.feasible_interval(k, d)
            where = (f'the feasible interval of step {k} in discrete state {d} is '
                     f'[{interval[0]:.6g}, {interval[1]:.6g}]' if interval
                     else f'discrete state {d} has no feasible x at step {k}')
            raise InfeasibleError(f'forward: at step {k} no control from x = {x!r} reaches a '
                                  f'finite cost-to-go ({where})', step=k)
        c, dx = _realised_modal(stage, g, d, j, x)
        ctrl[k], cost[k], ctg[k] = j, c, v
        x += dx
        d = int(stage.to_state[j])
        xs[k + 1], ds[k + 1] = x, d
    return ModalTrajectory(xs, ds, ctrl, cost, ctg, float(cost.sum()),
                           solution.terminal.contains(x, SNAP_TOL * g.dx))
