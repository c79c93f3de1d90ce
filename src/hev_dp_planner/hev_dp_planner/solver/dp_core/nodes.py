"""Interpolation nodes of the cost-to-go and the interpolation rules.

Part of :mod:`hev_dp_planner.solver.dp_core`, whose docstring explains the method.
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from ._base import SNAP_TOL, FloatArray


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
