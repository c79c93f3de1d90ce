"""The value update at the grid states (offset groups, hulls, brute force).

Part of :mod:`hev_dp_planner.solver.dp_core`, whose docstring explains the method.
"""

from __future__ import annotations

import numpy as np

from hev_dp_planner.solver import dp_kernel
from ._base import (_CHUNK_ELEMENTS, _DIRECT_MAX_STATES, _HULL_MIN_POINTS, SNAP_TOL, FloatArray,
                    IntArray)
from .nodes import _interp, _Nodes
from .prepare import _Group, _Prep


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
