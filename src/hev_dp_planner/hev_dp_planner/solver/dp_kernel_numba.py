"""The numba-compiled functions of :mod:`hev_dp_planner.solver.dp_kernel` (imported by it on first
use, never directly: importing this module imports numba).

Every function repeats, state by state and control by control, the floating-point
operations of the numpy path of :mod:`hev_dp_planner.solver.dp_core` in the same order (no fast
math, so no reassociation or fused multiply-add), which is what makes the two paths agree
to the bit wherever they pick the same hull vertices; see :mod:`dp_kernel` for the one
place where they may differ (round-off ties between hull vertices).

Compiled with ``cache=True``: the machine code is written beside this file (or to
``NUMBA_CACHE_DIR``) by the first process and loaded by the next ones.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

SNAP_TOL = 1e-9  # dp_core.SNAP_TOL (a literal here: a global of the jitted functions)
_DIRECT_MAX_STATES = 16  # dp_core._DIRECT_MAX_STATES
_HULL_MIN_POINTS = 48  # dp_core._HULL_MIN_POINTS

# stats slots (dp_kernel.STATS)
_S_GROUPS, _S_HULLS, _S_HULL_POINTS, _S_HULL_Q, _S_DIRECT_Q, _S_BRUTE = 0, 1, 2, 3, 4, 5


@njit(cache=True, nogil=True)
def interp1(P, W, i_lo, q):  # type: ignore[no-untyped-def]
    """dp_core._interp at one position (the same operations and rules)."""
    n = P.size
    if n == 0:
        return math.inf
    if n == 1:
        return W[0] if abs(q - P[0]) <= SNAP_TOL else math.inf
    m = n - 1
    if not (q >= P[0] - SNAP_TOL and q <= P[m] + SNAP_TOL):
        return math.inf
    qc = min(max(q, P[0] - 1.0), P[m] + 1.0)
    s = int(math.floor(qc)) + (1 - i_lo)
    if s < 0:
        s = 0
    if s > m - 1:
        s = m - 1
    Pl = P[s]
    Pr = P[s + 1]
    Wl = W[s]
    Wr = W[s + 1]
    dl = qc - Pl
    if dl <= SNAP_TOL:
        return Wl
    dr = Pr - qc
    if dr <= SNAP_TOL:
        return Wr
    if math.isinf(Wl) or math.isinf(Wr):
        return math.inf
    return Wl + (dl / (Pr - Pl)) * (Wr - Wl)


@njit(cache=True, nogil=True)
def _search_right(P, x):  # type: ignore[no-untyped-def]
    """np.searchsorted(P, x, side='right')."""
    lo = 0
    hi = P.size
    while lo < hi:
        mid = (lo + hi) >> 1
        if P[mid] <= x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True)
def _search_left(a, n, x):  # type: ignore[no-untyped-def]
    """np.searchsorted(a[:n], x, side='left')."""
    lo = 0
    hi = n
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True)
def apply_flat(c, u, J, P, W, i_lo, n_x, best, arg):  # type: ignore[no-untyped-def]
    """dp_core._apply_flat: every state against every control; ``arg`` gets table indices."""
    n_u = u.size
    for i in range(n_x):
        x = float(i)
        b = math.inf
        a = 0
        for j in range(n_u):
            v = interp1(P, W, i_lo, x + u[j]) + c[j]
            if v < b:
                b = v
                a = j
        best[i] = b
        arg[i] = J[a] if b < math.inf else -1


@njit(cache=True, nogil=True)
def prepare_groups(u, gmin, n_slots, F, C, LJ, gstart, gn, gfmin, gfmax, gifmin, c):  # type: ignore[no-untyped-def]
    """The offset groups of dp_core._prepare (``n = floor(u)`` snapped, fraction ``f``), as
    one layout: the points of group ``g`` are ``F[gstart[g]:gstart[g+1]]`` (fractions),
    ``C`` (costs), ``LJ`` (indices into the feasible controls, increasing). Returns the
    number of groups (the empty offsets are left out)."""
    m = u.size
    nf = np.empty(m, dtype=np.int64)
    f = np.empty(m)
    count = np.zeros(n_slots, dtype=np.int64)
    for j in range(m):
        fl = math.floor(u[j])
        fr = u[j] - fl
        if fr >= 1.0 - SNAP_TOL:
            fr = 0.0
            fl += 1.0
        elif fr <= SNAP_TOL:
            fr = 0.0
        g = int(fl) - gmin
        nf[j] = g
        f[j] = fr
        count[g] += 1
    pos = np.empty(n_slots, dtype=np.int64)
    G = 0
    acc = 0
    for s in range(n_slots):
        pos[s] = acc
        if count[s] > 0:
            gn[G] = s + gmin
            gstart[G] = acc
            G += 1
        acc += count[s]
    gstart[G] = acc
    for j in range(m):
        s = nf[j]
        t = pos[s]
        pos[s] = t + 1
        F[t] = f[j]
        C[t] = c[j]
        LJ[t] = j
    for g in range(G):
        lo = gstart[g]
        hi = gstart[g + 1]
        fmin = F[lo]
        fmax = F[lo]
        im = 0
        for t in range(lo + 1, hi):
            ft = F[t]
            if ft < fmin or (ft == fmin and C[t] < C[lo + im]):
                if ft < fmin:
                    fmin = ft
                im = t - lo
            if ft > fmax:
                fmax = ft
        gfmin[g] = fmin
        gfmax[g] = fmax
        gifmin[g] = im
    return G


@njit(cache=True, nogil=True)
def _cross_below(fA, cA, fB, cB, f, c):  # type: ignore[no-untyped-def]
    """Depth of (f, c) below the line A-B (> 0: strictly below), as dp_core computes it."""
    return (f - fA) * (cB - cA) - (c - cA) * (fB - fA)


@njit(cache=True, nogil=True)
def lower_hull(F, C, lo, hi, HI, HS):  # type: ignore[no-untyped-def]
    """Vertices of the lower convex hull of the points ``lo..hi-1`` (local indices into
    ``HI[0:h]``, by increasing f) and the edge slopes ``HS[0:h-1]``; returns ``h``.

    Quickhull with the strict test of dp_core (a point on or above the chain is dropped;
    among equal f the lowest cost, then the lowest index), then dp_core's round-off
    clean-up (edge slopes strictly increasing)."""
    m = hi - lo
    iL = 0
    iR = 0
    for j in range(1, m):
        fj = F[lo + j]
        cj = C[lo + j]
        if fj < F[lo + iL] or (fj == F[lo + iL] and cj < C[lo + iL]):
            iL = j
        if fj > F[lo + iR] or (fj == F[lo + iR] and cj < C[lo + iR]):
            iR = j
    if F[lo + iL] == F[lo + iR]:
        HI[0] = iL
        return 1
    buf = np.empty(m, dtype=np.int64)
    tmp = np.empty(m, dtype=np.int64)
    fL = F[lo + iL]
    cL = C[lo + iL]
    fR = F[lo + iR]
    cR = C[lo + iR]
    nc = 0
    for j in range(m):
        if _cross_below(fL, cL, fR, cR, F[lo + j], C[lo + j]) > 0.0:
            buf[nc] = j
            nc += 1
    verts = np.empty(m + 2, dtype=np.int64)
    verts[0] = iL
    verts[1] = iR
    nv = 2
    # stack of (A, B, start, end) over buf
    stA = np.empty(m + 1, dtype=np.int64)
    stB = np.empty(m + 1, dtype=np.int64)
    st0 = np.empty(m + 1, dtype=np.int64)
    st1 = np.empty(m + 1, dtype=np.int64)
    sp = 0
    if nc > 0:
        stA[0] = iL
        stB[0] = iR
        st0[0] = 0
        st1[0] = nc
        sp = 1
    while sp > 0:
        sp -= 1
        A = stA[sp]
        B = stB[sp]
        s0 = st0[sp]
        s1 = st1[sp]
        fA = F[lo + A]
        cA = C[lo + A]
        fB = F[lo + B]
        cB = C[lo + B]
        dbest = 0.0
        Pk = -1
        for t in range(s0, s1):
            j = buf[t]
            d = _cross_below(fA, cA, fB, cB, F[lo + j], C[lo + j])
            if d > dbest:
                dbest = d
                Pk = j
        if Pk < 0:
            continue
        verts[nv] = Pk
        nv += 1
        fP = F[lo + Pk]
        cP = C[lo + Pk]
        w = s0
        nr = 0
        for t in range(s0, s1):
            j = buf[t]
            if j == Pk:
                continue
            fj = F[lo + j]
            cj = C[lo + j]
            if _cross_below(fA, cA, fP, cP, fj, cj) > 0.0:
                buf[w] = j
                w += 1
            elif _cross_below(fP, cP, fB, cB, fj, cj) > 0.0:
                tmp[nr] = j
                nr += 1
        for t in range(nr):
            buf[w + t] = tmp[t]
        if w > s0:
            stA[sp] = A
            stB[sp] = Pk
            st0[sp] = s0
            st1[sp] = w
            sp += 1
        if nr > 0:
            stA[sp] = Pk
            stB[sp] = B
            st0[sp] = w
            st1[sp] = w + nr
            sp += 1
    # by increasing f (few vertices: insertion sort)
    for a in range(1, nv):
        v = verts[a]
        fv = F[lo + v]
        b = a - 1
        while b >= 0 and F[lo + verts[b]] > fv:
            verts[b + 1] = verts[b]
            b -= 1
        verts[b + 1] = v
    # round-off clean-up, as dp_core._hull_sorted: edge slopes strictly increasing
    h = nv
    sig = np.empty(max(h - 1, 1))
    keep = np.empty(h, dtype=np.bool_)
    while h >= 3:
        for t in range(h - 1):
            sig[t] = ((C[lo + verts[t + 1]] - C[lo + verts[t]])
                      / (F[lo + verts[t + 1]] - F[lo + verts[t]]))
        anybad = False
        keep[0] = True
        keep[h - 1] = True
        for t in range(h - 2):
            bad = sig[t] >= sig[t + 1]
            keep[t + 1] = not bad
            if bad:
                anybad = True
        if not anybad:
            break
        w = 0
        for t in range(h):
            if keep[t]:
                verts[w] = verts[t]
                w += 1
        h = w
    for t in range(h):
        HI[t] = verts[t]
    for t in range(h - 1):
        HS[t] = ((C[lo + verts[t + 1]] - C[lo + verts[t]])
                 / (F[lo + verts[t + 1]] - F[lo + verts[t]]))
    return h


@njit(cache=True, nogil=True)
def _update(best, arg, i, v, j):  # type: ignore[no-untyped-def]
    b0 = best[i]
    if v < b0 or (v == b0 and j < arg[i]):
        best[i] = v
        arg[i] = j


@njit(cache=True, nogil=True)
def _direct_min(F, C, lo, size, P, W, kind, seg, n_x, slope, vmin, imin):  # type: ignore[no-untyped-def]
    """The direct minimum of :func:`apply_groups` for every kind-1 state at once: the
    point ``lo + imin[i]`` of the lowest ``slope_i * F + C`` (the first on ties), with the
    slope ``(W[s + 1] - W[s]) / (P[s + 1] - P[s])`` of the state's segment. The points
    outer and the states inner (the same products and sums per state, in the same order
    over the points), on slices indexed from 0 so that the compiler vectorises it."""
    i0 = n_x
    i1 = 0
    for i in range(n_x):
        if kind[i] == 1:
            sc = seg[i]
            slope[i] = (W[sc + 1] - W[sc]) / (P[sc + 1] - P[sc])
            if i < i0:
                i0 = i
            i1 = i + 1
        else:
            slope[i] = 0.0      # (a state of another kind: its minimum is not read)
        vmin[i] = math.inf
        imin[i] = 0
    n = i1 - i0
    if n <= 0:
        return
    sl = slope[i0:i1]
    vm = vmin[i0:i1]
    im = imin[i0:i1]
    for t in range(size):
        ft = F[lo + t]
        ct = C[lo + t]
        for y in range(n):
            v = sl[y] * ft + ct
            if v < vm[y]:
                vm[y] = v
                im[y] = t


@njit(cache=True, nogil=True)
def apply_groups(F, C, LJ, gstart, gn, gfmin, gfmax, gifmin, G, HI, HS, hoff, hlen, J,  # type: ignore[no-untyped-def]
                 P, W, i_lo, n_x, best, arg, stats):
    """dp_core._apply_groups for every group of a prepared table. A group's hull is built
    on first use and kept for the next call in ``HI``/``HS[hoff[g]:hoff[g+1]]`` (vertices,
    edge slopes; ``hlen[g] < 0``: not built yet, or more vertices than that room).
    ``arg`` gets table indices (``J``), -1 where infeasible."""
    for i in range(n_x):
        best[i] = math.inf
        arg[i] = -1
    np1 = P.size
    if np1 == 0:
        return
    m = np1 - 1
    p_first = P[0] - SNAP_TOL
    p_last = P[m] + SNAP_TOL
    kind = np.empty(n_x, dtype=np.int8)  # 0 none, 1 hull/direct, 2 exact hit, 3 brute
    seg = np.empty(n_x, dtype=np.int64)
    slope = np.empty(n_x)               # the direct minimum of the kind-1 states
    vmin = np.empty(n_x)
    imin = np.empty(n_x, dtype=np.int64)
    big = 0
    for g in range(G):
        big = max(big, gstart[g + 1] - gstart[g])
    qI = np.empty(big, dtype=np.int64)  # the hull of the group at hand, and its slopes
    qS = np.empty(big)
    for g in range(G):
        stats[_S_GROUPS] += 1
        lo = gstart[g]
        hi = gstart[g + 1]
        size = hi - lo
        gnf = float(gn[g])
        fmin = gfmin[g]
        fmax = gfmax[g]
        n_a = 0
        # np.searchsorted(P, lo_q, side='right') as a pointer: lo_q grows with i (the
        # nodes are sorted), so the count of nodes at or below it only moves up
        n_le = 0
        for i in range(n_x):
            cpos = float(i) + gnf
            lo_q = cpos + fmin
            hi_q = cpos + fmax
            if not (hi_q >= p_first and lo_q <= p_last):
                kind[i] = 0
                continue
            single = False
            sc = 0
            exact_hit = False
            if m >= 1:
                while n_le < np1 and P[n_le] <= lo_q:
                    n_le += 1
                s = n_le - 1
                sc = min(max(s, 0), m - 1)
                Ps = P[sc]
                Ps1 = P[sc + 1]
                exact_hit = (lo_q == Ps) and (fmin == 0.0)
                single = ((s >= 0) and (s < m) and (exact_hit or lo_q > Ps + SNAP_TOL)
                          and (hi_q < Ps1 - SNAP_TOL))
            if single:
                wl = W[sc]
                wr = W[sc + 1]
                if not (math.isinf(wl) or math.isinf(wr)):
                    kind[i] = 1
                    seg[i] = sc
                    n_a += 1
                elif (not math.isinf(wl)) and exact_hit:
                    kind[i] = 2
                    seg[i] = sc
                else:
                    kind[i] = 0
            else:
                kind[i] = 3
        use_hull = n_a > _DIRECT_MAX_STATES and size >= _HULL_MIN_POINTS
        h = 0
        if use_hull:
            h = hlen[g]
            o = hoff[g]
            if h >= 0:
                for t in range(h):
                    qI[t] = HI[o + t]
                    qS[t] = HS[o + t]
            else:
                h = lower_hull(F, C, lo, hi, qI, qS)
                if h <= hoff[g + 1] - o:
                    for t in range(h):
                        HI[o + t] = qI[t]
                        HS[o + t] = qS[t]
                    hlen[g] = h
            stats[_S_HULLS] += 1
            stats[_S_HULL_POINTS] += h
            stats[_S_HULL_Q] += n_a
        elif n_a > 0:
            stats[_S_DIRECT_Q] += n_a
        ifm = lo + gifmin[g]
        if n_a > 0 and not use_hull:
            _direct_min(F, C, lo, size, P, W, kind, seg, n_x, slope, vmin, imin)
        for i in range(n_x):
            k = kind[i]
            if k == 0:
                continue
            cpos = float(i) + gnf
            if k == 1:
                sc = seg[i]
                pl = P[sc]
                pr = P[sc + 1]
                wl = W[sc]
                wr = W[sc + 1]
                L = pr - pl
                beta = (wr - wl) / L
                if use_hull:
                    if h == 1:
                        loc = qI[0]
                    else:
                        ns = h - 1
                        nb = -beta
                        p = _search_left(qS, ns, nb)
                        pc = min(p, ns - 1)
                        if p < ns and qS[pc] == nb:
                            alt = min(p + 1, h - 1)
                            if LJ[lo + qI[alt]] < LJ[lo + qI[p]]:
                                p = alt
                        loc = qI[p]
                else:
                    loc = imin[i]
                q = cpos + F[lo + loc]
                v = C[lo + loc] + (wl + ((q - pl) / L) * (wr - wl))
                _update(best, arg, i, v, LJ[lo + loc])
            elif k == 2:
                _update(best, arg, i, C[ifm] + W[seg[i]], LJ[ifm])
            else:
                stats[_S_BRUTE] += 1
                vb = math.inf
                loc = 0
                for t in range(size):
                    v = interp1(P, W, i_lo, cpos + F[lo + t]) + C[lo + t]
                    if v < vb:
                        vb = v
                        loc = t
                _update(best, arg, i, vb, LJ[lo + loc])
    for i in range(n_x):
        if math.isinf(best[i]):
            arg[i] = -1
        else:
            arg[i] = J[arg[i]]


@njit(cache=True, nogil=True)
def _snapped_floor(x):  # type: ignore[no-untyped-def]
    n = math.floor(x)
    return int(n) + 1 if x - n >= 1.0 - SNAP_TOL else int(n)


@njit(cache=True, nogil=True)
def prepare_1d(cost, dx, h, groups, flat_max, max_groups, tol_b, cap):  # type: ignore[no-untyped-def]
    """dp_core._prepare of a state-independent table in one pass: the feasible controls
    ``J``, their costs ``c`` and position changes ``u = dx / h``, the extremes, the boundary
    candidates ``top``/``bot`` and (``kind == 2``) the offset groups as
    :func:`prepare_groups` lays them out, with room for ``min(size, cap)`` hull vertices per
    group (offsets ``hoff``; ``hlen`` -1: not built). ``kind``: 0 no feasible control, 1 flat,
    2 groups.
    """
    n = cost.size
    m = 0
    for j in range(n):
        if cost[j] < math.inf:
            m += 1
    J = np.empty(m, dtype=np.int64)
    c = np.empty(m)
    u = np.empty(m)
    t = 0
    for j in range(n):
        if cost[j] < math.inf:
            J[t] = j
            c[t] = cost[j]
            u[t] = dx[j] / h
            t += 1
    e_i = np.empty(0, dtype=np.int64)
    e_f = np.empty(0)
    if m == 0:
        return (0, J, c, u, 0.0, 0.0, e_i, e_i, e_f, e_f, e_i, e_i, e_i, e_f, e_f, e_i, 0,
                e_i, e_i, e_f, e_i)
    umin = u[0]
    umax = u[0]
    for j in range(1, m):
        if u[j] < umin:
            umin = u[j]
        if u[j] > umax:
            umax = u[j]
    nt = 0
    nb = 0
    hi_b = umax - tol_b
    lo_b = umin + tol_b
    for j in range(m):
        if u[j] >= hi_b:
            nt += 1
        if u[j] <= lo_b:
            nb += 1
    top = np.empty(nt, dtype=np.int64)
    bot = np.empty(nb, dtype=np.int64)
    nt = 0
    nb = 0
    for j in range(m):
        if u[j] >= hi_b:
            top[nt] = j
            nt += 1
        if u[j] <= lo_b:
            bot[nb] = j
            nb += 1
    if not groups or m <= flat_max:
        return (1, J, c, u, umin, umax, top, bot, e_f, e_f, e_i, e_i, e_i, e_f, e_f, e_i, 0,
                e_i, e_i, e_f, e_i)
    gmin = _snapped_floor(umin)
    gmax = _snapped_floor(umax)
    n_slots = gmax - gmin + 1
    if n_slots > max_groups:
        return (1, J, c, u, umin, umax, top, bot, e_f, e_f, e_i, e_i, e_i, e_f, e_f, e_i, 0,
                e_i, e_i, e_f, e_i)
    F = np.empty(m)
    C = np.empty(m)
    LJ = np.empty(m, dtype=np.int64)
    gstart = np.empty(n_slots + 1, dtype=np.int64)
    gn = np.empty(n_slots, dtype=np.int64)
    gfmin = np.empty(n_slots)
    gfmax = np.empty(n_slots)
    gifmin = np.empty(n_slots, dtype=np.int64)
    G = prepare_groups(u, gmin, n_slots, F, C, LJ, gstart, gn, gfmin, gfmax, gifmin, c)
    hoff = np.empty(G + 1, dtype=np.int64)
    hoff[0] = 0
    for g in range(G):
        hoff[g + 1] = hoff[g] + min(gstart[g + 1] - gstart[g], cap)
    HI = np.empty(hoff[G], dtype=np.int64)
    HS = np.empty(hoff[G])
    hlen = np.full(G, -1, dtype=np.int64)
    return (2, J, c, u, umin, umax, top, bot, F, C, LJ, gstart, gn, gfmin, gfmax, gifmin, G,
            hoff, HI, HS, hlen)


@njit(cache=True, nogil=True)
def bellman_1d(c, u, J, sub, use_sub, P, W, i_lo, q0):  # type: ignore[no-untyped-def]
    """dp_core._bellman_at of a state-independent table at grid position ``q0`` over every
    feasible control (or the local indices ``sub``): (table index, value), (-1, inf) when
    none lands on a finite cost-to-go."""
    n = sub.size if use_sub else u.size
    vb = math.inf
    a = -1
    for t in range(n):
        j = sub[t] if use_sub else t
        v = c[j] + interp1(P, W, i_lo, q0 + u[j])
        if v < vb:
            vb = v
            a = j
    if a < 0:
        return -1, math.inf
    return J[a], vb


@njit(cache=True, nogil=True)
def prepare_1d_gathered(base_cost, base_dx, idx, slot, xc, xd, use_extra, h, groups,  # type: ignore[no-untyped-def]
                        flat_max, max_groups, tol_b, cap):
    """:func:`prepare_1d` of the sub-table ``base[idx]`` plus, with ``use_extra``, the
    prices ``xc[slot[idx]]`` and ``xd[slot[idx]]`` (a discrete-state pair's controls), the
    sub-table gathered here (the same sums as numpy's ``base.cost[idx] + xc[slot[idx]]``)."""
    n = idx.size
    cost = np.empty(n)
    dx = np.empty(n)
    for t in range(n):
        j = idx[t]
        if use_extra:
            s = slot[j]
            cost[t] = base_cost[j] + xc[s]
            dx[t] = base_dx[j] + xd[s]
        else:
            cost[t] = base_cost[j]
            dx[t] = base_dx[j]
    return prepare_1d(cost, dx, h, groups, flat_max, max_groups, tol_b, cap)


@njit(cache=True, nogil=True, inline='always')
def interp_row(lo, vlo, hi, vhi, W, r, q):  # type: ignore[no-untyped-def]
    """dp_shifted.interp_rows at one (row, position) (the same operations and rules).
    Inlined where it is called (numba's IR inlining: a few percent of a step)."""
    n = W.shape[1]
    ok = math.isfinite(lo[r]) and math.isfinite(hi[r])
    lo_r = lo[r] if ok else 0.0
    hi_r = hi[r] if ok else -1.0
    if not (q >= lo_r - SNAP_TOL and q <= hi_r + SNAP_TOL):
        return math.inf
    qc = min(max(q, lo_r), max(hi_r, lo_r))
    s = int(math.floor(qc))
    if s < 0:
        s = 0
    if s > max(n - 2, 0):
        s = max(n - 2, 0)
    lpos = float(s)
    rpos = lpos + 1.0
    lval = W[r, s]
    rval = W[r, min(s + 1, n - 1)]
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
def shifted_combine(W, J, glo, ghi, gvlo, gvhi, gslot, xc, xd, h, n_x,  # type: ignore[no-untyped-def]
                    V, pol, node_lo, node_hi, end_lo, end_hi):
    """The combination of dp_shifted.step_shifted after the groups' 1-D updates:
    ``V[d, x] = min_g c[d, g] + W_g(x + sh[d, g])`` (the lowest g on ties), the policy, the
    boundary nodes and their values, with the operations of the numpy path (its
    ``_shifted_values``, ``interp_rows`` and the boundary lines) state by state."""
    _combine(W, J, W.shape[0], glo, ghi, gvlo, gvhi, gslot, xc, xd, h, n_x, V, pol, node_lo,
             node_hi, end_lo, end_hi)


@njit(cache=True, nogil=True)
def _merge_run(Wg, cg, k, f, g, x0, x1, best, gbest):  # type: ignore[no-untyped-def]
    """``best[x] = min(best[x], W_g(x + k + f) + c)`` for ``x0 <= x < x1``, between the
    grid nodes (no boundary-line node in the run), a strictly lower value to replace.

    No finiteness test: with ``f > 0`` an infinite end gives ``+inf`` or NaN, which never
    replaces (the numpy path's ``+inf`` there); ``f == 0`` apart, as ``0 * inf`` is NaN.
    Written on slices indexed from 0, so that the compiler sees no negative index and
    vectorises the loop (the same operations per state)."""
    n = x1 - x0
    if n <= 0:
        return
    Ws = Wg[x0 + k:x1 + k + 1]
    bs = best[x0:x1]
    gs = gbest[x0:x1]
    if f == 0.0:
        for y in range(n):
            v = Ws[y] + cg
            if v < bs[y]:
                bs[y] = v
                gs[y] = g
    else:
        for y in range(n):
            left = Ws[y]
            v = (left + f * (Ws[y + 1] - left)) + cg
            if v < bs[y]:
                bs[y] = v
                gs[y] = g


@njit(cache=True, nogil=True)
def _combine(W, J, G, glo, ghi, gvlo, gvhi, gslot, xc, xd, h, n_x,  # type: ignore[no-untyped-def]
             V, pol, node_lo, node_hi, end_lo, end_hi):
    """:func:`shifted_combine` of the first ``G`` rows of ``W``, ``J`` and the groups'
    arrays."""
    D = xc.shape[0]
    up_tol = 1.0 - SNAP_TOL
    c = np.empty(G)
    sh = np.empty(G)
    i0 = np.empty(G, dtype=np.int64)
    fr = np.empty(G)
    cells = np.empty((G, 3), dtype=np.int64)    # distinct, increasing; ncell[g] of them
    ncell = np.empty(G, dtype=np.int64)
    best = np.empty(n_x)
    gbest = np.empty(n_x, dtype=np.int64)
    for g in range(G):
        a0 = int(math.floor(glo[g]))
        a1 = int(math.floor(ghi[g]))
        a2 = int(math.ceil(ghi[g]) - 1.0)
        # (a2 is a1 or a1 - 1, and may lie below a0 when glo = ghi is a whole number)
        if a2 < a1:
            a1, a2 = a2, a1
        if a1 < a0:
            a0, a1 = a1, a0
        n = 1
        cells[g, 0] = a0
        if a1 != a0:
            cells[g, n] = a1
            n += 1
        if a2 != a1:
            cells[g, n] = a2
            n += 1
        ncell[g] = n
    nx1 = float(n_x - 1)
    for d in range(D):
        n_fin = 0
        for g in range(G):
            cv = xc[d, gslot[g]]
            sv = xd[d, gslot[g]] / h
            if not (math.isfinite(cv) and math.isfinite(sv)):
                cv = math.inf
            if not math.isfinite(cv):
                sv = 0.0
            else:
                n_fin += 1
            c[g] = cv
            sh[g] = sv
            fl = math.floor(sv)
            f = sv - fl
            up = f > up_tol
            if up:
                fl = fl + 1.0
            if up or f < SNAP_TOL:
                f = 0.0
            i0[g] = int(fl)
            fr[g] = f
        # per group, its values at every state merged into the best so far (groups in
        # increasing order and a strictly lower value to replace: np.argmin's first
        # minimum); a state whose window leaves the grid, or a group the from-state cannot
        # take (c = +inf), has +inf there and never replaces
        for x in range(n_x):
            best[x] = math.inf
            gbest[x] = 0
        if n_fin == 0:
            for x in range(n_x):
                V[d, x] = math.inf
                pol[d, x] = -1
            node_lo[d] = math.nan
            node_hi[d] = math.nan
            end_lo[d] = math.nan
            end_hi[d] = math.nan
            continue
        for g in range(G):
            cg = c[g]
            if not math.isfinite(cg):
                continue
            k = i0[g]
            f = fr[g]
            Wg = W[g]
            x_lo = max(0, -k)
            x_hi = min(n_x, n_x - k) if f == 0.0 else min(n_x, n_x - 1 - k)
            # the runs between the cells that hold a boundary-line node
            x = x_lo
            for ci in range(ncell[g]):
                xe = cells[g, ci] - k
                if xe >= x_hi:
                    break
                if xe >= x:
                    _merge_run(Wg, cg, k, f, g, x, xe, best, gbest)
                    x = xe + 1
            if x < x_hi:
                _merge_run(Wg, cg, k, f, g, x, x_hi, best, gbest)
            # the cells that hold a boundary-line node: the exact rule there
            for ci in range(ncell[g]):
                x = cells[g, ci] - k
                if 0 <= x < n_x:
                    v = interp_row(glo, gvlo, ghi, gvhi, W, g, float(x) + sh[g]) + cg
                    if v < best[x]:
                        best[x] = v
                        gbest[x] = g
        for x in range(n_x):
            b = best[x]
            V[d, x] = b
            if math.isfinite(b):
                gb = gbest[x]
                q = np.rint(float(x) + sh[gb])
                if q < 0.0:
                    q = 0.0
                if q > nx1:
                    q = nx1
                pol[d, x] = J[gb, int(q)]
            else:
                pol[d, x] = -1
        # the boundary lines: the hull of every group's interval seen from d
        lo_d = math.inf
        hi_d = -math.inf
        for g in range(G):
            if not math.isfinite(c[g]):
                continue
            a = max(glo[g] - sh[g], 0.0)
            b = min(ghi[g] - sh[g], nx1)
            if a <= b + SNAP_TOL:
                lo_d = min(lo_d, a)
                hi_d = max(hi_d, b)
        if not lo_d <= hi_d:
            node_lo[d] = math.nan
            node_hi[d] = math.nan
            end_lo[d] = math.nan
            end_hi[d] = math.nan
            continue
        if lo_d > hi_d - SNAP_TOL:
            mid = 0.5 * (lo_d + hi_d)
            lo_d = mid
            hi_d = mid
        node_lo[d] = lo_d
        node_hi[d] = hi_d
        for side in range(2):
            e = lo_d if side == 0 else hi_d
            if e == math.floor(e):
                val = V[d, int(e)]
            else:
                # (a group the from-state cannot take adds +inf: left out)
                val = math.inf
                for g in range(G):
                    if not math.isfinite(c[g]):
                        continue
                    v = interp_row(glo, gvlo, ghi, gvhi, W, g, e + sh[g]) + c[g]
                    if v < val:
                        val = v
            if side == 0:
                end_lo[d] = val
            else:
                end_hi[d] = val


@njit(cache=True, nogil=True)
def lookup_shifted(cost, dx, slot, to, xc, xd, q0, h, lo, vlo, hi, vhi, W, use_pen, pen):  # type: ignore[no-untyped-def]
    """dp_shifted.lookup_shifted from one from-state (its price rows ``xc``, ``xd``): the
    lowest ``cost_j + xc[s_j] + V_{k+1}(q0 + (xd[s_j] + dx_j) / h, t_j)`` (the first
    index on ties) with the same operations; ``(-1, inf)`` when none is finite."""
    n = W.shape[1]
    top = float(n - 1) + SNAP_TOL
    best = math.inf
    jb = 0
    for j in range(cost.size):
        cj = cost[j]
        if not cj < math.inf:       # (most controls: the price would leave it +inf)
            continue
        s = slot[j]
        c = cj + xc[s]
        if not math.isfinite(c):
            continue
        jump = q0 + xd[s] / h
        if not (jump >= -SNAP_TOL and jump <= top):
            continue
        q = jump + dx[j] / h
        t = to[j]
        if use_pen:
            if not (math.isfinite(lo[t]) and math.isfinite(hi[t])):
                continue
            qc = min(max(q, lo[t]), hi[t])
            v = c + interp_row(lo, vlo, hi, vhi, W, t, qc) + pen * abs(q - qc)
        else:
            v = c + interp_row(lo, vlo, hi, vhi, W, t, q)
        if v < best:
            best = v
            jb = j
    if best < math.inf:
        return jb, best
    return -1, math.inf


@njit(cache=True, nogil=True)
def _bval(a, Wg, n_x, c, u, J, sub, use_sub, P, W, i_lo):  # type: ignore[no-untyped-def]
    """dp_core._boundary_value of a 1-D prepared table (the grid value on a grid point)."""
    if a == math.floor(a) and 0 <= a <= n_x - 1:
        return Wg[int(a)]
    return bellman_1d(c, u, J, sub, use_sub, P, W, i_lo, a)[1]


@njit(cache=True, nogil=True)
def _no_group(V, pol, node_lo, node_hi, end_lo, end_hi):  # type: ignore[no-untyped-def]
    """The outputs of a step no group of which reaches the next step: every value +inf,
    no control, no boundary node."""
    V[:] = math.inf
    pol[:] = -1
    node_lo[:] = math.nan
    node_hi[:] = math.nan
    end_lo[:] = math.nan
    end_hi[:] = math.nan


@njit(cache=True, nogil=True)
def step_shifted_all(kind, to, umin, umax, idx_all, ioff, J_all, c_all, u_all, joff,  # type: ignore[no-untyped-def]
                     top_all, toff, bot_all, boff, F_all, C_all, LJ_all, gstart_all, gn_all,
                     gfmin_all, gfmax_all, gifmin_all, soff, nG, HI_all, HS_all, hbase,
                     hoff_all, hlen_all, Vn, lo_next, hi_next, vlo_next, vhi_next, gslot,
                     xc, xd, h, n_x, V, pol, node_lo, node_hi, end_lo, end_hi, stats):
    """dp_shifted.step_shifted in one call: every group's 1-D update (dp_core's
    ``_apply_groups`` / ``_apply_flat`` on the nodes of its to-state), its boundary nodes
    and values, then :func:`shifted_combine`. The prepared groups come as one layout
    (``dp_shifted._Layout``). Every output is written (also when no group passes).
    Returns the number of groups that reach the next step.

    Only the groups that reach the next step get rows (a few of the stage's groups have a
    feasible control): a group's row is written in the next free one and kept if its
    boundary interval is not empty."""
    Gall = kind.size
    n_c = 0
    for g in range(Gall):
        if kind[g] != 0 and lo_next[to[g]] <= hi_next[to[g]]:
            n_c += 1
    if n_c == 0:
        _no_group(V, pol, node_lo, node_hi, end_lo, end_hi)
        return 0
    W = np.empty((n_c, n_x))
    Jo = np.empty((n_c, n_x), dtype=np.int64)
    glo = np.empty(n_c)
    ghi = np.empty(n_c)
    gvlo = np.empty(n_c)
    gvhi = np.empty(n_c)
    gsl = np.empty(n_c, dtype=np.int64)
    n_v = Vn.shape[1]
    P = np.empty(n_v + 2)
    Wn = np.empty(n_v + 2)
    best = np.empty(n_x)
    arg = np.empty(n_x, dtype=np.int64)
    nx1 = float(n_x - 1)
    r = 0                           # the next free row
    for g in range(Gall):
        kd = kind[g]
        if kd == 0:
            continue
        t = to[g]
        a1 = lo_next[t]
        b1 = hi_next[t]
        if not (a1 <= b1):          # the to-state's nodes are empty (also NaN)
            continue
        # dp_core._Nodes of the to-state
        i_lo = max(int(math.floor(a1 + SNAP_TOL)) + 1, 0)
        i_hi = min(int(math.ceil(b1 - SNAP_TOL)) - 1, n_v - 1)
        P[0] = a1
        Wn[0] = vlo_next[t]
        m = 1
        if b1 > a1:
            for i in range(i_lo, i_hi + 1):
                P[m] = float(i)
                Wn[m] = Vn[t, i]
                m += 1
            P[m] = b1
            Wn[m] = vhi_next[t]
            m += 1
        Pm = P[:m]
        Wm = Wn[:m]
        j0 = joff[g]
        j1 = joff[g + 1]
        Jg = J_all[j0:j1]
        cg = c_all[j0:j1]
        ug = u_all[j0:j1]
        if kd == 1:
            apply_flat(cg, ug, Jg, Pm, Wm, i_lo, n_x, best, arg)
        else:
            s0 = soff[g]
            s1 = soff[g + 1]
            apply_groups(F_all[j0:j1], C_all[j0:j1], LJ_all[j0:j1],
                         gstart_all[s0 + g:s1 + g + 1], gn_all[s0:s1], gfmin_all[s0:s1],
                         gfmax_all[s0:s1], gifmin_all[s0:s1], nG[g],
                         HI_all[hbase[g]:hbase[g + 1]], HS_all[hbase[g]:hbase[g + 1]],
                         hoff_all[s0 + g:s1 + g + 1], hlen_all[s0:s1], Jg, Pm, Wm, i_lo, n_x,
                         best, arg, stats)
        i0 = ioff[g]
        for x in range(n_x):
            W[r, x] = best[x]
            loc = arg[x]
            Jo[r, x] = idx_all[i0 + loc] if loc >= 0 else -1
        a = max(a1 - umax[g], 0.0)
        b = min(b1 - umin[g], nx1)
        if not a <= b + SNAP_TOL:
            continue                # (the row is free again)
        Wg = W[r]
        if a > b - SNAP_TOL:
            a = 0.5 * (a + b)
            b = a
            va = _bval(a, Wg, n_x, cg, ug, Jg, Jg, False, Pm, Wm, i_lo)
            vb = va
        else:
            va = _bval(a, Wg, n_x, cg, ug, Jg, top_all[toff[g]:toff[g + 1]], True, Pm, Wm,
                       i_lo)
            vb = _bval(b, Wg, n_x, cg, ug, Jg, bot_all[boff[g]:boff[g + 1]], True, Pm, Wm,
                       i_lo)
        glo[r] = a
        ghi[r] = b
        gvlo[r] = va
        gvhi[r] = vb
        gsl[r] = gslot[g]
        r += 1
    if r == 0:
        _no_group(V, pol, node_lo, node_hi, end_lo, end_hi)
        return 0
    _combine(W, Jo, r, glo, ghi, gvlo, gvhi, gsl, xc, xd, h, n_x, V, pol, node_lo, node_hi,
             end_lo, end_hi)
    return r


@njit(cache=True, nogil=True)
def prepare_stage(base_cost, base_dx, idx_all, ioff, h, flat_max, max_groups, tol_b, cap):  # type: ignore[no-untyped-def]
    """Every (class, to-state) group of a shifted stage prepared (:func:`prepare_1d_gathered`
    of ``base[idx_all[ioff[g]:ioff[g+1]]]``; a group without a finite cost is left empty)
    and laid out as ``dp_shifted._Layout`` (its arrays but the to-states and the base-table
    indices, which are the caller's)."""
    of = np.empty(base_cost.size, dtype=np.int64)
    for g in range(ioff.size - 1):
        for t in range(ioff[g], ioff[g + 1]):
            of[idx_all[t]] = g
    return _prepare_stage(base_cost, base_dx, idx_all, ioff, of, h, flat_max, max_groups,
                          tol_b, cap)


@njit(cache=True, nogil=True)
def _prepare_stage(base_cost, base_dx, idx_all, ioff, of, h, flat_max, max_groups, tol_b,  # type: ignore[no-untyped-def]
                   cap):
    """:func:`prepare_stage` with the group of every control (``of``, the inverse of
    ``idx_all``): the groups with a finite cost found in one pass over the costs in order
    (the costs are read once, in memory order, and only a finite one's group looked up)."""
    G = ioff.size - 1
    kind = np.zeros(G, dtype=np.int64)
    umin = np.zeros(G)
    umax = np.zeros(G)
    nG = np.zeros(G, dtype=np.int64)
    size = np.zeros((6, G), dtype=np.int64)
    e_f = np.empty(0)
    e_i = idx_all[:0]
    res = []
    live_g = np.zeros(G, dtype=np.bool_)
    for j in range(base_cost.size):
        if math.isfinite(base_cost[j]):
            live_g[of[j]] = True
    for g in range(G):
        i0 = ioff[g]
        i1 = ioff[g + 1]
        if not live_g[g]:
            continue
        r = prepare_1d_gathered(base_cost, base_dx, idx_all[i0:i1], e_i, e_f, e_f, False, h,
                                True, flat_max, max_groups, tol_b, cap)
        kind[g] = r[0]
        umin[g] = r[4]
        umax[g] = r[5]
        size[1, g] = r[1].size
        size[2, g] = r[6].size
        size[3, g] = r[7].size
        if r[0] == 2:
            nG[g] = r[16]
            size[4, g] = r[16]
            size[5, g] = r[18].size
        res.append((g, r))
    off = np.zeros((6, G + 1), dtype=np.int64)
    rows = np.zeros(G + 1, dtype=np.int64)
    for g in range(G):
        for q in range(6):
            off[q, g + 1] = off[q, g] + size[q, g]
        rows[g + 1] = rows[g] + size[4, g] + 1
    m = off[1, G]
    J = np.empty(m, dtype=np.int64)
    c = np.empty(m)
    u = np.empty(m)
    F = np.empty(m)
    C = np.empty(m)
    LJ = np.empty(m, dtype=np.int64)
    top = np.empty(off[2, G], dtype=np.int64)
    bot = np.empty(off[3, G], dtype=np.int64)
    ns = off[4, G]
    gn = np.empty(ns, dtype=np.int64)
    gfmin = np.empty(ns)
    gfmax = np.empty(ns)
    gifmin = np.empty(ns, dtype=np.int64)
    hlen = np.empty(ns, dtype=np.int64)
    gstart = np.zeros(rows[G], dtype=np.int64)
    hoff = np.zeros(rows[G], dtype=np.int64)
    HI = np.empty(off[5, G], dtype=np.int64)
    HS = np.empty(off[5, G])
    for item in res:
        g = item[0]
        r = item[1]
        j0 = off[1, g]
        for t in range(r[1].size):
            J[j0 + t] = r[1][t]
            c[j0 + t] = r[2][t]
            u[j0 + t] = r[3][t]
        t0 = off[2, g]
        for t in range(r[6].size):
            top[t0 + t] = r[6][t]
        b0 = off[3, g]
        for t in range(r[7].size):
            bot[b0 + t] = r[7][t]
        if r[0] == 2:
            for t in range(r[1].size):      # (F, C, LJ have the feasible controls' size)
                F[j0 + t] = r[8][t]
                C[j0 + t] = r[9][t]
                LJ[j0 + t] = r[10][t]
            Gk = r[16]
            s0 = off[4, g]
            w0 = rows[g]
            for t in range(Gk + 1):
                gstart[w0 + t] = r[11][t]
                hoff[w0 + t] = r[17][t]
            for t in range(Gk):
                gn[s0 + t] = r[12][t]
                gfmin[s0 + t] = r[13][t]
                gfmax[s0 + t] = r[14][t]
                gifmin[s0 + t] = r[15][t]
                hlen[s0 + t] = r[20][t]
            h0 = off[5, g]
            for t in range(r[18].size):
                HI[h0 + t] = r[18][t]
                HS[h0 + t] = r[19][t]
        else:                               # flat: F, C, LJ keep the J offsets aligned
            for t in range(r[1].size):
                F[j0 + t] = r[3][t]
                C[j0 + t] = r[2][t]
                LJ[j0 + t] = r[1][t]
    return (kind, umin, umax, J, c, u, off[1].copy(), top, off[2].copy(), bot, off[3].copy(),
            F, C, LJ, gstart, gn, gfmin, gfmax, gifmin, off[4].copy(), nG, HI, HS,
            off[5].copy(), hoff, hlen)


@njit(cache=True, nogil=True)
def _pack(arrays, dtype):  # type: ignore[no-untyped-def]
    """Arrays of one type one after the other: (buffer, offsets), array q being
    ``buffer[offsets[q]:offsets[q + 1]]``."""
    n = len(arrays)
    off = np.zeros(n + 1, dtype=np.int64)
    for q in range(n):
        off[q + 1] = off[q] + arrays[q].size
    buf = np.empty(off[n], dtype=dtype)
    for q in range(n):
        buf[off[q]:off[q + 1]] = arrays[q]
    return buf, off


@njit(cache=True, nogil=True)
def prepare_stage_packed(base_cost, base_dx, idx_all, ioff, of, h, flat_max, max_groups,  # type: ignore[no-untyped-def]
                         tol_b, cap):
    """:func:`prepare_stage` packed into four arrays ``(ints, floats, int_offsets,
    float_offsets)``: a few arrays cross into Python and back at each step instead of 26
    (each costs a conversion). ``ints`` holds kind, J, joff, top, toff, bot, boff, LJ,
    gstart, gn, gifmin, soff, nG, HI, hbase, hoff, hlen; ``floats`` umin, umax, c, u, F, C,
    gfmin, gfmax, HS (:func:`step_shifted_packed` slices them back). ``of``: the group of
    every control (see :func:`_prepare_stage`)."""
    r = _prepare_stage(base_cost, base_dx, idx_all, ioff, of, h, flat_max, max_groups, tol_b,
                       cap)
    ib, io = _pack((r[0], r[3], r[6], r[7], r[8], r[9], r[10], r[13], r[14], r[15], r[18],
                    r[19], r[20], r[21], r[23], r[24], r[25]), np.int64)
    fb, fo = _pack((r[1], r[2], r[4], r[5], r[11], r[12], r[16], r[17], r[22]), np.float64)
    return ib, fb, io, fo


@njit(cache=True, nogil=True)
def step_shifted_packed(ib, fb, io, fo, to, idx_all, ioff, Vn, lo_next, hi_next, vlo_next,  # type: ignore[no-untyped-def]
                        vhi_next, gslot, xc, xd, h, n_x, V, pol, node_lo, node_hi, end_lo,
                        end_hi, stats):
    """:func:`step_shifted_all` on the layout of :func:`prepare_stage_packed` (its arrays
    are views of the buffers: the hulls built are kept there)."""
    return step_shifted_all(
        ib[io[0]:io[1]], to, fb[fo[0]:fo[1]], fb[fo[1]:fo[2]], idx_all, ioff,
        ib[io[1]:io[2]], fb[fo[2]:fo[3]], fb[fo[3]:fo[4]], ib[io[2]:io[3]],
        ib[io[3]:io[4]], ib[io[4]:io[5]], ib[io[5]:io[6]], ib[io[6]:io[7]],
        fb[fo[4]:fo[5]], fb[fo[5]:fo[6]], ib[io[7]:io[8]], ib[io[8]:io[9]], ib[io[9]:io[10]],
        fb[fo[6]:fo[7]], fb[fo[7]:fo[8]], ib[io[10]:io[11]], ib[io[11]:io[12]],
        ib[io[12]:io[13]], ib[io[13]:io[14]], fb[fo[8]:fo[9]], ib[io[14]:io[15]],
        ib[io[15]:io[16]], ib[io[16]:io[17]], Vn, lo_next, hi_next, vlo_next, vhi_next, gslot,
        xc, xd, h, n_x, V, pol, node_lo, node_hi, end_lo, end_hi, stats)
