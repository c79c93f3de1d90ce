"""Off-grid Bellman evaluation and the boundary lines.

Part of :mod:`hev_dp_planner.solver.dp_core`, whose docstring explains the method.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hev_dp_planner.solver import dp_kernel
from ._base import _SMALL_SUBSET, SNAP_TOL, FloatArray, IntArray
from .nodes import _interp, _interp_scalar, _Nodes
from .prepare import _Prep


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
