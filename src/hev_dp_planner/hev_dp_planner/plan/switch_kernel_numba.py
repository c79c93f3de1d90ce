"""The numba-compiled integration of the switch costs' spin-ups and spin-downs (imported by
:mod:`hev_dp_planner.plan.switch_kernel` on first use, never directly: importing this module
imports numba).

:func:`integrate` repeats, element by element, the floating-point operations of
:meth:`hev_sim_node.model.switching.SwitchCosts._integrate` (and of the model functions it
calls: the engine's drag and fuel map, the governor's fade-in, MG1's loss map) in the same
order, without fast math, so the two agree to the bit. Compiled with ``cache=True``.
"""

from __future__ import annotations

import math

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
def _poly(x, y, ei, ej, c, px, py):  # type: ignore[no-untyped-def]
    """PolyTerms.__call__ at one point: the powers by repeated products, the terms summed
    in their order (a power 0 left out)."""
    px[1] = x
    for k in range(2, px.size):
        px[k] = px[k - 1] * x
    py[1] = y
    for k in range(2, py.size):
        py[k] = py[k - 1] * y
    out = 0.0
    # px[0] = py[0] = 1: x**i * 1 is x**i exactly, so one expression for every term
    for k in range(c.size):
        out += (px[ei[k]] * py[ej[k]]) * c[k]
    return out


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
def _gen_loss(tau_nm, omega_rad_s, k, sei, sej, sc, pei, pej, pc, px, py):  # type: ignore[no-untyped-def]
    """ElectricMachine.loss_w (MachineLossFit.loss_w of the scaled point)."""
    tau = tau_nm / k[K_G_TS]
    omega = omega_rad_s / k[K_G_SS]
    abs_tau = abs(tau)
    aw = abs(omega)
    env = min(k[K_G_TMAX], k[K_G_PMAX] / max(aw, k[K_G_CORNER]))
    tau_in = min(abs_tau, env)
    t = tau_in / k[K_G_FTS]
    w = min(aw, k[K_G_WDOM]) / k[K_G_FSS]
    s = _sign(tau * omega)
    loss = max(_poly(t, w, sei, sej, sc, px, py) + s * _poly(t, w, pei, pej, pc, px, py), 0.0)
    ratio = abs_tau / tau_in if tau_in > 0.0 else 1.0
    return k[K_G_TSS] * (loss * ratio * ratio)


@njit(cache=True, nogil=True, inline='always')
def _idle_fuel(omega, k, fei, fej, fc, px, py):  # type: ignore[no-untyped-def]
    """Engine.fuel_rate_g_s(omega, 0.0)."""
    w = min(max(omega / k[K_E_SS], k[K_E_LO]), k[K_E_HI])
    x = (w - k[K_E_SP_OFF]) / k[K_E_SP_SCALE]
    fuel = k[K_E_TSS] * max(_poly(x, k[K_E_T0], fei, fej, fc, px, py), 0.0)
    if omega > 0.0 and omega >= k[K_E_FIRING]:
        return fuel
    return 0.0


@njit(cache=True, nogil=True, inline='always')
def _accel(w, x_g, y_a, fuelled, k):  # type: ignore[no-untyped-def]
    drag = -_friction(w, k)
    tau_e = drag * (1.0 - _fade(w, k)) if fuelled else drag
    dw = ((tau_e + x_g) - y_a) / k[K_C00]
    if w <= 0.0 and dw < 0.0:
        return 0.0
    return dw


@njit(cache=True, nogil=True)
def integrate(w0, x_g, y_a, tau_g, w_gv, p_m, n_points, k, sei, sej, sc, pei, pej, pc,
              fei, fej, fc, energy, fuel):  # type: ignore[no-untyped-def]
    """SwitchCosts._integrate for flat arrays of one size: ``x_g`` = (1+eps1) tau_g,
    ``y_a`` = a12 a, ``w_gv`` = eps1 G_rf v (the terms as the numpy path forms them);
    writes ``energy`` and ``fuel``."""
    fuelled = k[K_FUELLED] != 0.0
    nx = 1
    for i in sei:
        nx = max(nx, i)
    for i in pei:
        nx = max(nx, i)
    for i in fei:
        nx = max(nx, i)
    ny = 1
    for j in sej:
        ny = max(ny, j)
    for j in pej:
        ny = max(ny, j)
    for j in fej:
        ny = max(ny, j)
    px = np.ones(nx + 1)
    py = np.ones(ny + 1)
    h = k[K_H]
    hh = k[K_HH]
    k1 = k[K_K1]
    for e in range(w0.size):
        w = w0[e]
        xg = x_g[e]
        ya = y_a[e]
        tg = tau_g[e]
        wgv = w_gv[e]
        pm = p_m[e]
        en = 0.0
        fu = 0.0
        for _ in range(n_points):
            w_mid = max(w + hh * _accel(w, xg, ya, fuelled, k), 0.0)
            w = max(w + h * _accel(w_mid, xg, ya, fuelled, k), 0.0)
            w_g = k1 * w_mid - wgv
            en += (tg * w_g + _gen_loss(tg, w_g, k, sei, sej, sc, pei, pej, pc, px, py)
                   + pm) * h
            if fuelled:
                fu += _fade(w_mid, k) * _idle_fuel(w_mid, k, fei, fej, fc, px, py) * h
        energy[e] = en
        fuel[e] = fu
    return math.nan if w0.size == 0 else 0.0
