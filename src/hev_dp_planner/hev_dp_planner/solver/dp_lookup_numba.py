"""The numba-compiled look-up of a shifted modal stage (the planner's per-step policy look-up).

:func:`hev_dp_planner.solver.dp_shifted.lookup_shifted` evaluates, at one measured state, every
control of the stage (a few thousand) with some twenty numpy passes of
:func:`~hev_dp_planner.solver.dp_shifted.interp_rows`: about 0.15 ms per look-up, a fifth of the
in-process closed loop (issue 12). :func:`lookup_shifted` here is the same minimum in one
loop over the controls: control by control, the floating-point operations of the numpy path
in the same order (no fast math), so the values, and the control chosen (the lowest index on
ties), are the same to the bit; ``test_dp_lookup_numba.py`` compares the two.

Imported by :mod:`dp_shifted` only once the DP's kernel has loaded numba
(:mod:`hev_dp_planner.solver.dp_kernel`); importing this module compiles the function, or loads it
from numba's disk cache, with one call on a tiny stage.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

SNAP_TOL = 1e-9  # dp_core.SNAP_TOL (a literal here: a global of the jitted function)


@njit(cache=True, nogil=True)
def _interp_row(lo, vlo, hi, vhi, W, r, q):  # type: ignore[no-untyped-def]
    """dp_shifted.interp_rows for one (row, position): the same operations and rules."""
    n = W.shape[1]
    lo_r = lo[r]
    hi_r = hi[r]
    if not (math.isfinite(lo_r) and math.isfinite(hi_r)):
        lo_r = 0.0
        hi_r = -1.0
    if not (q >= lo_r - SNAP_TOL and q <= hi_r + SNAP_TOL):
        return math.inf
    qc = min(max(q, lo_r), max(hi_r, lo_r))
    s = int(math.floor(qc))
    if s < 0:
        s = 0
    top = n - 2 if n - 2 > 0 else 0
    if s > top:
        s = top
    lpos = float(s)
    rpos = lpos + 1.0
    lval = W[r, s]
    rval = W[r, s + 1 if s + 1 < n - 1 else n - 1]
    if lpos < lo_r + SNAP_TOL:
        lpos = lo_r
        lval = vlo[r]
    if rpos > hi_r - SNAP_TOL:
        rpos = hi_r
        rval = vhi[r]
    dl = qc - lpos
    dr = rpos - qc
    if dl <= SNAP_TOL:
        return lval
    if dr <= SNAP_TOL:
        return rval
    if not (math.isfinite(lval) and math.isfinite(rval)):
        return math.inf
    span = rpos - lpos if rpos - lpos > SNAP_TOL else 1.0
    return lval + (dl / span) * (rval - lval)


@njit(cache=True, nogil=True)
def lookup_shifted(base_cost, base_dx, slot, to_state, extra_cost, extra_dx, d, q0, h,  # type: ignore[no-untyped-def]
                   lo, vlo, hi, vhi, W, soft, outside_penalty):
    """dp_shifted.lookup_shifted (``soft``: with ``outside_penalty``): (control, value), the
    control -1 when every value is infinite."""
    n = W.shape[1]
    best_j = -1
    best_v = math.inf
    for j in range(base_cost.size):
        s = slot[j]
        t = to_state[j]
        cost = base_cost[j] + extra_cost[d, s]
        jump = q0 + extra_dx[d, s] / h
        q = jump + base_dx[j] / h
        if not (math.isfinite(cost) and jump >= -SNAP_TOL and jump <= n - 1 + SNAP_TOL):
            continue
        if not soft:
            v = cost + _interp_row(lo, vlo, hi, vhi, W, t, q)
        else:
            lo_t = lo[t]
            hi_t = hi[t]
            if not (math.isfinite(lo_t) and math.isfinite(hi_t)):
                continue
            qc = min(max(q, lo_t), hi_t)   # np.clip(q, lo_t, hi_t)
            v = (cost + _interp_row(lo, vlo, hi, vhi, W, t, qc)
                 + outside_penalty * abs(q - qc))
        if v < best_v:
            best_j = j
            best_v = v
    if best_v < math.inf:
        return best_j, best_v
    return -1, math.inf


def _warm() -> None:
    """Compile (or load from the cache) for the argument types the planner passes: the
    table's slot and to-state arrays are read-only, the value arrays writeable."""
    cost = np.array([1.0, 0.5, np.inf])
    dx = np.array([0.1, -0.2, 0.0])
    slot = np.zeros(3, dtype=np.int64)
    to = np.array([0, 1, 0], dtype=np.int64)
    for a in (slot, to):
        a.setflags(write=False)
    extra = np.zeros((2, 1))
    lo, hi = np.array([0.0, 0.5]), np.array([3.0, np.nan])
    vlo, vhi = np.array([1.0, 1.0]), np.array([2.0, np.nan])
    W = np.array([[0.0, 1.0, 2.0, 3.0], [0.0, np.inf, 1.0, 1.0]])
    for soft in (False, True):
        lookup_shifted(cost, dx, slot, to, extra, extra, 0, 1.5, 0.1, lo, vlo, hi, vhi, W,
                       soft, 1.0)


_warm()
