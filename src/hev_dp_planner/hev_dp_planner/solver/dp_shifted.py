"""The Bellman update of a modal stage whose switch prices move the state before the step.

A compact :class:`~hev_dp_planner.solver.dp_modal.ModalStage` with ``shifted=True`` has a one-
dimensional base table (cost and ``dx`` of every control, the same in every state) and, per
from-state ``d`` and class (slot) ``s`` of controls, a constant price: a cost ``c[d, s]``
and a change of the state ``delta[d, s]``. For a 1-D table that is the same stage as
``base + extra`` (the jump may come before the step or be added to its ``dx``); what the flag
changes is how the solver evaluates it, so that many discrete states cost little more than
a few:

    W_g(x)    = min_{j in g} cost_j + V_{k+1}(x + dx_j, t_g)          (one 1-D update per group)
    V_k(x, d) = min_g  c[d, s_g] + W_g(x + delta[d, s_g])

where a group ``g`` is the set of controls of one slot ``s_g`` leading to one to-state
``t_g``. ``W_g`` is evaluated on the grid (with its boundary-line nodes) by the 1-D update of
:mod:`hev_dp_planner.solver.dp_core`, and read between its nodes by the same piecewise-linear rule
that reads ``V_{k+1}`` (:func:`interp_rows`). Where ``delta`` is not a whole number of grid
steps this is one more interpolation than the exact update (which would prepare every
(from-state, group) pair over shifted offsets): ``W_g`` interpolated lies at or below the
exact minimum, by the grid's interpolation error. The number of groups, not the number of
discrete states squared, sets the work: G 1-D updates and one (D, G, n_x) array per step.
The state bounds hold after the jump as well as after the step: a from-state whose jump
leaves the grid cannot take that group (the exact update would only ask the end of the step
to be inside; the two differ only within one jump of the grid's ends).

A price of ``+inf`` marks a switch that is not possible from that state. Look-ups
(:func:`lookup_shifted`) evaluate the exact minimum at the measured state.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from hev_dp_planner.solver import dp_kernel
from hev_dp_planner.solver.dp_core import SNAP_TOL, StageTable, _boundary_value, _Nodes, _Prep

__all__ = ['interp_rows', 'step_shifted', 'lookup_shifted']

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def interp_rows(lo: FloatArray, vlo: FloatArray, hi: FloatArray, vhi: FloatArray,
                W: FloatArray, row: IntArray, q: FloatArray) -> FloatArray:
    """The interpolants of several value functions at once.

    Row ``r`` of ``W`` (R, n_x) holds a value function on the grid, with the boundary-line
    nodes ``(lo[r], vlo[r])`` and ``(hi[r], vhi[r])`` (grid positions; NaN: empty). Returns the
    value of row ``row[i]`` at position ``q[i]`` (``row`` and ``q`` broadcast): linear between
    the nodes, the boundary nodes replacing the grid points they lie on or beyond, ``+inf``
    outside ``[lo, hi]`` or next to an infinite node (the rules of ``dp_core._interp``).
    """
    n = W.shape[1]
    row, q = np.broadcast_arrays(np.asarray(row), np.asarray(q, dtype=np.float64))
    ok = np.isfinite(lo) & np.isfinite(hi)
    lo_r = np.where(ok, lo, 0.0)[row]
    hi_r = np.where(ok, hi, -1.0)[row]
    inside = (q >= lo_r - SNAP_TOL) & (q <= hi_r + SNAP_TOL)
    qc = np.minimum(np.maximum(q, lo_r), np.maximum(hi_r, lo_r))
    s = np.floor(qc).astype(np.int64)
    np.minimum(np.maximum(s, 0, out=s), max(n - 2, 0), out=s)
    lpos = s.astype(np.float64)
    rpos = lpos + 1.0
    lval = W[row, s]
    rval = W[row, np.minimum(s + 1, n - 1)]
    use_lo = lpos < lo_r + SNAP_TOL
    lpos = np.where(use_lo, lo_r, lpos)
    lval = np.where(use_lo, vlo[row], lval)
    use_hi = rpos > hi_r - SNAP_TOL
    rpos = np.where(use_hi, hi_r, rpos)
    rval = np.where(use_hi, vhi[row], rval)
    dl = qc - lpos
    dr = rpos - qc
    fin = np.isfinite(lval) & np.isfinite(rval)
    l0 = np.where(fin, lval, 0.0)
    r0 = np.where(fin, rval, 0.0)
    span = np.where(rpos - lpos > SNAP_TOL, rpos - lpos, 1.0)
    out = np.where(fin, l0 + (dl / span) * (r0 - l0), np.inf)
    out = np.where(dr <= SNAP_TOL, rval, out)
    out = np.where(dl <= SNAP_TOL, lval, out)
    return np.where(inside, out, np.inf)


class _Groups:
    """The (slot, to-state) groups of a stage's controls; ``index`` (optional): each
    control's index in a longer list, which the policy gives (``out``, ``out_all``)."""

    __slots__ = ('slot', 'to', 'idx', 'of', 'idx_all', 'ioff', 'out', 'out_all')

    def __init__(self, slot: IntArray, to_state: IntArray,
                 index: IntArray | None = None) -> None:
        key = slot.astype(np.int64) * (int(to_state.max(initial=0)) + 1) + to_state
        uniq, inverse = np.unique(key, return_inverse=True)
        order = np.argsort(inverse, kind='stable')
        bounds = np.searchsorted(inverse[order], np.arange(uniq.size + 1))
        self.idx: list[IntArray] = [order[bounds[g]:bounds[g + 1]] for g in range(uniq.size)]
        self.slot = np.array([int(slot[i[0]]) for i in self.idx], dtype=np.int64)
        self.to = np.array([int(to_state[i[0]]) for i in self.idx], dtype=np.int64)
        #: the group of every control
        self.of: IntArray = inverse.reshape(-1).astype(np.int64)
        #: the groups' controls one after the other (group g: idx_all[ioff[g]:ioff[g+1]])
        self.idx_all: IntArray = order.astype(np.int64)
        self.ioff: IntArray = bounds.astype(np.int64)
        #: the policy's index of the groups' controls (``idx`` in the longer list)
        self.out: list[IntArray] = self.idx if index is None else [index[i] for i in self.idx]
        self.out_all: IntArray = (self.idx_all if index is None
                                  else np.asarray(index, dtype=np.int64)[self.idx_all])

    def with_any(self, mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """Per group, whether some of its controls has ``mask`` set."""
        return np.bincount(self.of[mask], minlength=len(self.idx)) > 0


class _Layout:
    """A stage's prepared groups as the flat arrays of the compiled step
    (``dp_kernel_numba.step_shifted_all``), every group prepared in one compiled call
    (``dp_kernel_numba.prepare_stage``: the preparation of ``dp_core._prepare_gathered`` of
    each group's controls): per group its kind (0 no feasible control, 1 flat, 2 offset
    groups), to-state, position-change range; its feasible controls (table indices ``J``
    into the group, costs, position changes), boundary candidates, the base-table index of
    each of the group's controls, and the offset-group layout of
    :class:`~hev_dp_planner.solver.dp_kernel.KernelGroups` (with room for the hulls, kept from step
    to step). Packed (``dp_kernel_numba.prepare_stage_packed``): one integer and one float
    array and their offsets."""

    __slots__ = ('arrays', 'any_live')

    def __init__(self, base: StageTable, groups: _Groups, h: float) -> None:
        # packed: (ints, floats, their offsets), the kinds first
        ints, floats, io, fo = dp_kernel.prepare_stage(base.cost, base.dx, groups.idx_all,
                                                       groups.ioff, groups.of, h)
        self.any_live = bool((ints[io[0]:io[1]] > 0).any())
        self.arrays = (ints, floats, io, fo, groups.to, groups.out_all, groups.ioff)


def no_feasible_control(preps: list[_Prep] | _Layout) -> bool:
    """Whether no group of a stage's preparation has a feasible control."""
    if isinstance(preps, _Layout):
        return not preps.any_live
    return all(p.empty for p in preps)


def step_shifted(preps: list[_Prep] | _Layout, groups: _Groups, extra_cost: FloatArray,
                 extra_dx: FloatArray, h: float, n_x: int, nodes_next: list[_Nodes],
                 lo_next: FloatArray, hi_next: FloatArray,
                 apply: Callable[[_Prep, _Nodes], tuple[FloatArray, IntArray]],
                 V_next: FloatArray | None = None, vlo_next: FloatArray | None = None,
                 vhi_next: FloatArray | None = None, stats: object | None = None
                 ) -> tuple[FloatArray, IntArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """One backward step: ``(V_k, policy, node_lo, node_hi, value_lo, value_high)``, the
    first two (D, n_x), the others (D,).

    With the groups prepared for the compiled kernel (a :class:`_Layout`) and the next step's
    values (``V_next`` (D, n_x), ``vlo_next``, ``vhi_next``), the whole step is one compiled
    call (the same operations); with a list of preparations the groups are updated one by
    one with ``apply`` (the numpy path)."""
    D = extra_cost.shape[0]
    if isinstance(preps, _Layout):
        assert V_next is not None and vlo_next is not None and vhi_next is not None
        return dp_kernel.step_shifted_all(preps.arrays, V_next, lo_next, hi_next, vlo_next,
                                          vhi_next, groups.slot, extra_cost, extra_dx, h, n_x,
                                          stats)
    G = len(preps)
    W = np.full((G, n_x), np.inf)
    J = np.full((G, n_x), -1, dtype=np.int64)
    glo = np.full(G, np.nan)
    ghi = np.full(G, np.nan)
    gvlo = np.full(G, np.inf)
    gvhi = np.full(G, np.inf)
    for g, p in enumerate(preps):
        t = int(groups.to[g])
        nd = nodes_next[t]
        if p.empty or nd.P.size == 0:
            continue
        vk, loc = apply(p, nd)
        idx = groups.out[g]
        W[g] = vk
        J[g] = np.where(loc >= 0, idx[np.maximum(loc, 0)], -1)
        a1, b1 = float(lo_next[t]), float(hi_next[t])
        a, b = max(a1 - p.umax, 0.0), min(b1 - p.umin, float(n_x - 1))
        if not a <= b + SNAP_TOL:
            continue
        if a > b - SNAP_TOL:
            a = b = 0.5 * (a + b)
            va = vb = _boundary_value(p, nd, a, vk, n_x, None)
        else:
            va = _boundary_value(p, nd, a, vk, n_x, p.top)
            vb = _boundary_value(p, nd, b, vk, n_x, p.bot)
        glo[g], ghi[g], gvlo[g], gvhi[g] = a, b, va, vb
    live = np.flatnonzero(np.isfinite(glo))
    W, J, glo, ghi, gvlo, gvhi = W[live], J[live], glo[live], ghi[live], gvlo[live], gvhi[live]
    G = live.size
    if G == 0:              # no control reaches the next step's feasible states
        nan = np.full(D, np.nan)
        return (np.full((D, n_x), np.inf), np.full((D, n_x), -1, dtype=np.int64), nan,
                nan.copy(), nan.copy(), nan.copy())
    if dp_kernel.enabled():     # the same operations, state by state, compiled
        return dp_kernel.shifted_combine(W, J, glo, ghi, gvlo, gvhi, groups.slot[live],
                                         extra_cost, extra_dx, h, n_x)
    c = extra_cost[:, groups.slot[live]]                            # (D, G)
    sh = extra_dx[:, groups.slot[live]] / h
    c = np.where(np.isfinite(c) & np.isfinite(sh), c, np.inf)
    sh = np.where(np.isfinite(c), sh, 0.0)
    pos = np.arange(n_x, dtype=np.float64)
    vals = _shifted_values(glo, gvlo, ghi, gvhi, W, sh, n_x) + c[:, :, None]
    g_best = np.argmin(vals, axis=1)                                 # (D, n_x)
    V = np.take_along_axis(vals, g_best[:, None, :], axis=1)[:, 0, :]
    sh_best = np.take_along_axis(sh, g_best, axis=1)
    qn = np.clip(np.rint(pos[None, :] + sh_best), 0, n_x - 1).astype(np.int64)
    pol = np.where(np.isfinite(V), J[g_best, qn], -1)
    # boundary lines: the hull of every group's interval seen from each from-state
    fin = np.isfinite(c)
    lo_dg = np.where(fin, np.maximum(glo[None, :] - sh, 0.0), np.inf)
    hi_dg = np.where(fin, np.minimum(ghi[None, :] - sh, float(n_x - 1)), -np.inf)
    nonempty = lo_dg <= hi_dg + SNAP_TOL
    lo_d = np.where(nonempty, lo_dg, np.inf).min(axis=1)
    hi_d = np.where(nonempty, hi_dg, -np.inf).max(axis=1)
    has = lo_d <= hi_d
    collapsed = has & (lo_d > hi_d - SNAP_TOL)
    with np.errstate(invalid='ignore'):     # (inf - inf where no group is reachable)
        mid = 0.5 * (lo_d + hi_d)
    lo_d = np.where(collapsed, mid, lo_d)
    hi_d = np.where(collapsed, mid, hi_d)
    rows2 = np.arange(G)[None, :]
    ends = []
    for e in (lo_d, hi_d):
        e0 = np.where(has, e, 0.0)
        v = interp_rows(glo, gvlo, ghi, gvhi, W, rows2, e0[:, None] + sh) + c
        ends.append(np.where(has, v.min(axis=1), np.nan))
    node_lo = np.where(has, lo_d, np.nan)
    node_hi = np.where(has, hi_d, np.nan)
    # a boundary node on a grid point takes the grid value (as dp_core does)
    for arr, e in ((ends[0], node_lo), (ends[1], node_hi)):
        on = has & (e == np.floor(e))
        if on.any():
            ii = np.flatnonzero(on)
            arr[ii] = V[ii, e[ii].astype(np.int64)]
    return V, pol, node_lo, node_hi, ends[0], ends[1]


def _shifted_values(lo: FloatArray, vlo: FloatArray, hi: FloatArray, vhi: FloatArray,
                    W: FloatArray, sh: FloatArray, n_x: int) -> FloatArray:
    """``W_g(x + sh[d, g])`` for every grid state x: (D, G, n_x).

    :func:`interp_rows` at ``x + sh``, computed as two shifted windows of each row (the
    shift is the same for every x of a (d, g) pair) and the exact rule only in the two cells
    that hold a boundary-line node."""
    D, G = sh.shape
    i0 = np.floor(sh)
    f = sh - i0
    up = f > 1.0 - SNAP_TOL
    i0 = i0 + up
    f = np.where(up | (f < SNAP_TOL), 0.0, f)
    pad = int(np.abs(i0).max(initial=0.0)) + 2
    Wp = np.full((G, n_x + 2 * pad + 1), np.inf)
    Wp[:, pad:pad + n_x] = W
    win = np.lib.stride_tricks.sliding_window_view(Wp, n_x + 1, axis=1)
    start = (i0 + pad).astype(np.int64)
    seg = win[np.arange(G)[None, :], start]                          # (D, G, n_x + 1)
    left, right = seg[..., :n_x], seg[..., 1:]
    fb = f[:, :, None]
    with np.errstate(invalid='ignore'):
        inner = left + fb * (right - left)
    vals = np.where(fb == 0.0, left, np.where(np.isfinite(left) & np.isfinite(right),
                                               inner, np.inf))
    # the cells that hold lo and hi (and the one left of an integer hi): there the boundary
    # node is a node of the interpolant
    ok = np.isfinite(lo) & np.isfinite(hi)
    i0i = i0.astype(np.int64)
    lo0, hi0 = np.where(ok, lo, 0.0), np.where(ok, hi, 0.0)
    cells = np.stack([np.floor(lo0), np.floor(hi0), np.ceil(hi0) - 1.0]).astype(np.int64)
    xs = cells[:, None, :] - i0i[None, :, :]                         # (3, D, G)
    valid = ok[None, None, :] & (xs >= 0) & (xs < n_x)
    if valid.any():
        _, dd, gg = np.nonzero(valid)
        x = xs[valid]
        vals[dd, gg, x] = interp_rows(lo, vlo, hi, vhi, W, gg, x + sh[dd, gg])
    return vals


def lookup_shifted(base: StageTable, slot: IntArray, to_state: IntArray,
                   extra_cost: FloatArray, extra_dx: FloatArray, d: int, q0: float, h: float,
                   lo: FloatArray, vlo: FloatArray, hi: FloatArray, vhi: FloatArray,
                   W: FloatArray, outside_penalty: float | None) -> tuple[int, float]:
    """The exact minimum at grid position ``q0`` from ``d``: ``cost_j + c[d, s_j] +
    V_{k+1}(q0 + (dx_j + delta[d, s_j]) / h, t_j)`` over every control (the lowest index on
    ties); with ``outside_penalty`` (cost per grid step) a target outside ``V_{k+1}``'s
    interval takes the value at its nearest end plus the penalty times the distance."""
    if dp_kernel.enabled():     # the same operations, control by control, compiled
        return dp_kernel.lookup_shifted(base.cost, base.dx, slot, to_state, extra_cost[d],
                                        extra_dx[d], q0, h, lo, vlo, hi, vhi, W,
                                        outside_penalty)
    cost = base.cost + extra_cost[d][slot]
    jump = q0 + extra_dx[d][slot] / h
    q = jump + base.dx / h
    n = W.shape[1]
    # the state bounds hold after the jump too (as in the backward pass)
    ok = np.isfinite(cost) & (jump >= -SNAP_TOL) & (jump <= n - 1 + SNAP_TOL)
    if outside_penalty is None:
        vals = np.where(ok, cost + interp_rows(lo, vlo, hi, vhi, W, to_state, q), np.inf)
    else:
        fin = np.isfinite(lo) & np.isfinite(hi)
        lo_t = np.where(fin, lo, np.nan)[to_state]
        hi_t = np.where(fin, hi, np.nan)[to_state]
        qc = np.where(np.isfinite(lo_t), np.clip(q, lo_t, hi_t), q)
        vals = np.where(ok & np.isfinite(lo_t), cost
                        + interp_rows(lo, vlo, hi, vhi, W, to_state, qc)
                        + outside_penalty * np.abs(q - qc), np.inf)
    j = int(np.argmin(vals))
    v = float(vals[j])
    return (j, v) if v < math.inf else (-1, math.inf)
