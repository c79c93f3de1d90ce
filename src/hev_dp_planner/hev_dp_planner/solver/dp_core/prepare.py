"""Per-step preparation of a stage table (independent of the cost-to-go).

Part of :mod:`hev_dp_planner.solver.dp_core`, whose docstring explains the method.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hev_dp_planner.solver import dp_kernel
from hev_dp_planner.errors import TableError
from ._base import (_BOUNDARY_CANDIDATE_TOL, _FLAT_MAX_CONTROLS, _MAX_GROUPS, _PY_CHAIN_MAX,
                    _SMALL_HULL, SNAP_TOL, FloatArray, IntArray)
from .inputs import StageTable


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
