"""The numba-compiled integration of the switch costs' spin-ups and spin-downs (imported by
:mod:`hev_dp_planner.plan.switch_kernel` on first use, never directly: importing this module
imports numba).

:func:`integrate` repeats, element by element, the floating-point operations of
:meth:`hev_sim_node.model.switching.SwitchCosts._integrate` (and of the model functions it
calls: the engine's drag and fuel map, the governor's fade-in, MG1's loss map) in the same
order, without fast math, so the two agree to the bit; :func:`machine_loss` the same for
``ElectricMachine.loss_w``. Both work on blocks of 64 elements, one operation for every
element of the block before the next (what lets the independent elements overlap: one
element's midpoint steps are a chain of divisions). Compiled with ``cache=True``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# the constants' slots (switch_kernel.constants fills them)
(K_C00, K_K1, K_H, K_HH, K_FUELLED,
 K_F_RPM, K_F_C0, K_F_C1, K_F_C2, K_F_VD, K_F_4PI, K_F_RAMP,
 K_FADE_LO, K_FADE_SPAN,
 K_G_TS, K_G_SS, K_G_TSS, K_G_TMAX, K_G_PMAX, K_G_CORNER, K_G_FTS, K_G_FSS, K_G_WDOM,
 K_E_TS, K_E_SS, K_E_TSS, K_E_LO, K_E_HI, K_E_SP_OFF, K_E_SP_SCALE, K_E_T0, K_E_FIRING,
 N_CONSTANTS) = range(33)


@njit(cache=True, nogil=True, inline='always')
def _sign(x):  # type: ignore[no-untyped-def]
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


@njit(cache=True, nogil=True, inline='always')
def _friction(w, k):  # type: ignore[no-untyped-def]
    """Engine.friction_torque_nm."""
    if not w > 0.0:
        return 0.0
    krpm = w * k[K_F_RPM]
    fmep_pa = 1e5 * (k[K_F_C0] + krpm * (k[K_F_C1] + krpm * k[K_F_C2]))
    tau = fmep_pa * k[K_F_VD] / k[K_F_4PI]
    return tau * min(w / k[K_F_RAMP], 1.0)


@njit(cache=True, nogil=True, inline='always')
def _fade(w, k):  # type: ignore[no-untyped-def]
    """SwitchCosts.fade_in (np.clip to [0, 1])."""
    return min(max((w - k[K_FADE_LO]) / k[K_FADE_SPAN], 0.0), 1.0)


@njit(cache=True, nogil=True, inline='always')
def _poly_block(n, px, py, ei, ej, c, out):  # type: ignore[no-untyped-def]
    """PolyTerms.__call__ on a block of n points whose powers are px[i, :n], py[j, :n]
    (px[0] = py[0] = 1: x**i * 1 is x**i exactly): the terms summed in their order."""
    for e in range(n):
        out[e] = 0.0
    for k in range(c.size):
        i = ei[k]
        j = ej[k]
        ck = c[k]
        for e in range(n):
            out[e] += (px[i, e] * py[j, e]) * ck


@njit(cache=True, nogil=True, inline='always')
def _powers(n, x, p):  # type: ignore[no-untyped-def]
    for e in range(n):
        p[1, e] = x[e]
    for i in range(2, p.shape[0]):
        for e in range(n):
            p[i, e] = p[i - 1, e] * x[e]


@njit(cache=True, nogil=True, inline='always')
def _highest(a, b):  # type: ignore[no-untyped-def]
    """The largest power in two exponent arrays, at least 1 (the powers' buffer height)."""
    m = 1
    for i in a:
        m = max(m, i)
    for i in b:
        m = max(m, i)
    return m


@njit(cache=True, nogil=True, inline='always')
def _loss_point(e, tau_nm, omega_rad_s, k, tt, ww, sg, rr):  # type: ignore[no-untyped-def]
    """ElectricMachine.loss_w up to its polynomials, for element e of a block: the scaled,
    enveloped torque and speed (tt, ww), the sign (sg) and the torque's ratio to the
    envelope (rr)."""
    tau = tau_nm / k[K_G_TS]
    omega = omega_rad_s / k[K_G_SS]
    abs_tau = abs(tau)
    aw = abs(omega)
    env = min(k[K_G_TMAX], k[K_G_PMAX] / max(aw, k[K_G_CORNER]))
    tau_in = min(abs_tau, env)
    tt[e] = tau_in / k[K_G_FTS]
    ww[e] = min(aw, k[K_G_WDOM]) / k[K_G_FSS]
    sg[e] = _sign(tau * omega)
    rr[e] = abs_tau / tau_in if tau_in > 0.0 else 1.0


@njit(cache=True, nogil=True, inline='always')
def _loss_block(n, px, py, tt, ww, sei, sej, sc, pei, pej, pc, ps):  # type: ignore[no-untyped-def]
    """The two polynomials of a block prepared by :func:`_loss_point`: the symmetric part
    in ``ps``, the signed part in ``tt`` (free once its powers are taken)."""
    _powers(n, tt, px)
    _powers(n, ww, py)
    _poly_block(n, px, py, sei, sej, sc, ps)
    _poly_block(n, px, py, pei, pej, pc, tt)


@njit(cache=True, nogil=True, inline='always')
def _loss_value(e, ps, tt, sg, rr, k):  # type: ignore[no-untyped-def]
    """ElectricMachine.loss_w of element e from its polynomials."""
    loss = max(ps[e] + sg[e] * tt[e], 0.0)
    ratio = rr[e]
    return k[K_G_TSS] * (loss * ratio * ratio)


@njit(cache=True, nogil=True, inline='always')
def _block_buffers(nx, ny):  # type: ignore[no-untyped-def]
    """The work arrays of a block of 64 elements: the powers of the loss map's two
    variables (rows 0..nx, 0..ny) and the per-element terms of :func:`_loss_point`."""
    B = 64
    return (np.ones((nx + 1, B)), np.ones((ny + 1, B)), np.empty(B), np.empty(B),
            np.empty(B), np.empty(B), np.empty(B))


@njit(cache=True, nogil=True)
def integrate(w0, x_g, y_a, tau_g, w_gv, p_m, n_points, k, sei, sej, sc, pei, pej, pc,
              fei, fej, fc, energy, fuel):  # type: ignore[no-untyped-def]
    """SwitchCosts._integrate for flat arrays of one size: ``x_g`` = (1+eps1) tau_g,
    ``y_a`` = a12 a, ``w_gv`` = eps1 G_rf v (the terms as the numpy path forms them);
    writes ``energy`` and ``fuel``. Blocks of elements, one midpoint after the other
    for every element of the block (independent elements side by side)."""
    fuelled = k[K_FUELLED] != 0.0
    nx = max(_highest(sei, pei), _highest(fei, fei))
    ny = max(_highest(sej, pej), _highest(fej, fej))
    px, py, tt, ww, sg, rr, ps = _block_buffers(nx, ny)
    B = ps.size
    w = np.empty(B)
    wm = np.empty(B)
    pp = np.empty(B)
    h = k[K_H]
    hh = k[K_HH]
    k1 = k[K_K1]
    c00 = k[K_C00]
    for b0 in range(0, w0.size, B):
        n = min(B, w0.size - b0)
        for e in range(n):
            w[e] = w0[b0 + e]
            energy[b0 + e] = 0.0
            fuel[b0 + e] = 0.0
        for _ in range(n_points):
            for e in range(n):
                xg = x_g[b0 + e]
                ya = y_a[b0 + e]
                we = w[e]
                # _accel(w), then the midpoint, then _accel(w_mid) and the step
                drag = -_friction(we, k)
                te = drag * (1.0 - _fade(we, k)) if fuelled else drag
                dw = ((te + xg) - ya) / c00
                if we <= 0.0 and dw < 0.0:
                    dw = 0.0
                wmid = max(we + hh * dw, 0.0)
                drag = -_friction(wmid, k)
                te = drag * (1.0 - _fade(wmid, k)) if fuelled else drag
                dw = ((te + xg) - ya) / c00
                if wmid <= 0.0 and dw < 0.0:
                    dw = 0.0
                w[e] = max(we + h * dw, 0.0)
                wm[e] = wmid
                # MG1's loss at (tau_g, w_g): ElectricMachine.loss_w
                w_g = k1 * wmid - w_gv[b0 + e]
                _loss_point(e, tau_g[b0 + e], w_g, k, tt, ww, sg, rr)
                pp[e] = w_g            # kept for the power below
            _loss_block(n, px, py, tt, ww, sei, sej, sc, pei, pej, pc, ps)
            for e in range(n):
                tg = tau_g[b0 + e]
                energy[b0 + e] += (tg * pp[e] + _loss_value(e, ps, tt, sg, rr, k)
                                   + p_m[b0 + e]) * h
            if fuelled:
                for e in range(n):
                    ww[e] = (min(max(wm[e] / k[K_E_SS], k[K_E_LO]), k[K_E_HI])
                             - k[K_E_SP_OFF]) / k[K_E_SP_SCALE]
                    tt[e] = k[K_E_T0]
                _powers(n, ww, px)
                _powers(n, tt, py)
                _poly_block(n, px, py, fei, fej, fc, ps)
                for e in range(n):
                    wmid = wm[e]
                    f = k[K_E_TSS] * max(ps[e], 0.0)
                    if not (wmid > 0.0 and wmid >= k[K_E_FIRING]):
                        f = 0.0
                    fuel[b0 + e] += _fade(wmid, k) * f * h
    return 0.0


@njit(cache=True, nogil=True)
def machine_loss(tau_nm, omega_rad_s, k, sei, sej, sc, pei, pej, pc, out):  # type: ignore[no-untyped-def]
    """ElectricMachine.loss_w for flat arrays of one size (the constants in the slots
    K_G_*, of this machine): writes ``out``."""
    nx = _highest(sei, pei)
    ny = _highest(sej, pej)
    px, py, tt, ww, sg, rr, ps = _block_buffers(nx, ny)
    B = ps.size
    for b0 in range(0, tau_nm.size, B):
        n = min(B, tau_nm.size - b0)
        for e in range(n):
            _loss_point(e, tau_nm[b0 + e], omega_rad_s[b0 + e], k, tt, ww, sg, rr)
        _loss_block(n, px, py, tt, ww, sei, sej, sc, pei, pej, pc, ps)
        for e in range(n):
            out[b0 + e] = _loss_value(e, ps, tt, sg, rr, k)
    return 0.0
