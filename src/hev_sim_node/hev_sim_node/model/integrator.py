"""Dormand-Prince 5(4) for one plant step on Python floats: the plant's fast integrator.

Within a step the input is held, so each mode's dynamics is a small ODE; what costs is the
right-hand side (:meth:`hev_sim_node.model.simulation.Powertrain.flows`, about 15 us) and, with
``scipy.integrate.solve_ivp``, the solver's own overhead on 8-element arrays (about as much
again). This is the same method as ``solve_ivp(method='RK45')`` (the Dormand-Prince pair,
its error norm and step-size rule, its fourth-order dense output), written for tuples of
floats, with:

- no history: every step starts from the same trial step (the caller's ``first_h``), so
  the result depends on the state, the input and the step length only (a controller that
  runs the same model predicts the plant exactly);
- the zero crossings of the vehicle speed and (power-split) the engine speed located on
  the dense output, the state put on exactly 0 and the integration continued, as
  :meth:`Powertrain.step` does with ``solve_ivp``'s terminal events; a speed that starts
  at 0 counts as crossing only below ``-event_level`` (held at 0 it is no crossing);
- the states at the output times from the dense output, and the right-hand side at each
  of them evaluated once (the plant publishes its powers); an output at the end of an
  accepted step reuses the step's last stage (first same as last).

The physics is not here: ``rhs(y)`` is the caller's, the one right-hand side of the plant.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ['StepBudgetError', 'dopri5_step']

# Dormand & Prince (1980), RK5(4)7M, as in scipy.integrate.RK45
_C2, _C3, _C4, _C5 = 1 / 5, 3 / 10, 4 / 5, 8 / 9
_A21 = 1 / 5
_A31, _A32 = 3 / 40, 9 / 40
_A41, _A42, _A43 = 44 / 45, -56 / 15, 32 / 9
_A51, _A52, _A53, _A54 = 19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729
_A61, _A62, _A63, _A64, _A65 = 9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656
_B1, _B3, _B4, _B5, _B6 = 35 / 384, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84
_E1, _E3, _E4, _E5, _E6, _E7 = (-71 / 57600, 71 / 16695, -71 / 1920, 17253 / 339200,
                                -22 / 525, 1 / 40)
# dense output (Shampine): y(t + s h) = y + h sum_i k_i (P_i1 s + P_i2 s^2 + P_i3 s^3 + P_i4 s^4)
_P = (
    (1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432),
    (0.0, 0.0, 0.0, 0.0),
    (0.0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799),
    (0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072),
    (0.0, 127303824393 / 49829197408, -318862633887 / 49829197408,
     701980252875 / 199316789632),
    (0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844),
    (0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423),
)
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0
# three-point Gauss-Legendre on [0, 1]: nodes and weights
_GAUSS = ((0.5 - math.sqrt(15.0) / 10.0, 5 / 18), (0.5, 8 / 18),
          (0.5 + math.sqrt(15.0) / 10.0, 5 / 18))
#: the engine speed (rad/s) past a switching level at which the far side is evaluated
_LEVEL_NUDGE = 1e-7
_TIME_EPS = 1e-12
#: a switching level crossed between these fractions of a step makes the step start again,
#: this much longer than the estimated crossing, so that it ends just past the level
_LEVEL_S_MIN, _LEVEL_S_MAX, _LEVEL_OVERSHOOT = 0.01, 0.99, 1e-4

Vec = tuple[float, ...]
Rhs = Callable[[Vec], tuple[Vec, Any]]


class StepBudgetError(RuntimeError):
    """The step needed more right-hand-side evaluations (or zero crossings) than allowed."""


def _dense_coeffs(ks: Sequence[Vec], h: float) -> list[tuple[float, float, float, float]]:
    """Per component, the coefficients q1..q4 of y(s) = y0 + q1 s + q2 s^2 + q3 s^3 + q4 s^4."""
    k1, _k2, k3, k4, k5, k6, k7 = ks
    p1, _p2, p3, p4, p5, p6, p7 = _P
    # the four powers written out (the same operations as a loop over them)
    a0, a1, a2, a3 = p1
    c0, c1, c2, c3 = p3
    d0, d1, d2, d3 = p4
    e0, e1, e2, e3 = p5
    f0, f1, f2, f3 = p6
    g0, g1, g2, g3 = p7
    return [(h * (a0 * a + c0 * c + d0 * d + e0 * e + f0 * f + g0 * g),
             h * (a1 * a + c1 * c + d1 * d + e1 * e + f1 * f + g1 * g),
             h * (a2 * a + c2 * c + d2 * d + e2 * e + f2 * f + g2 * g),
             h * (a3 * a + c3 * c + d3 * d + e3 * e + f3 * f + g3 * g))
            for a, c, d, e, f, g in zip(k1, k3, k4, k5, k6, k7)]


def _dense_eval(y0: Vec, q: list[tuple[float, float, float, float]], s: float) -> Vec:
    return tuple([y + s * (q1 + s * (q2 + s * (q3 + s * q4)))
                  for y, (q1, q2, q3, q4) in zip(y0, q)])


def _crossing(y0c: float, qc: tuple[float, float, float, float], level: float) -> float:
    """The first s in (0, 1] where y0c + q(s) + level falls to 0 (it is > 0 at 0, <= 0 at 1):
    bisection on the dense output's quartic, to the last bits."""
    def g(s: float) -> float:
        q1, q2, q3, q4 = qc
        return y0c + s * (q1 + s * (q2 + s * (q3 + s * q4))) + level
    lo, hi = 0.0, 1.0
    g_lo, g_hi = g(lo), g(hi)
    for _ in range(60):
        # regula falsi (Illinois) with bisection as a safeguard
        s = hi - g_hi * (hi - lo) / (g_hi - g_lo) if g_hi != g_lo else 0.5 * (lo + hi)
        if not lo < s < hi:
            s = 0.5 * (lo + hi)
        g_s = g(s)
        if g_s > 0.0:
            lo, g_lo = s, g_s
            g_hi *= 0.5
        else:
            hi, g_hi = s, g_s
            g_lo *= 0.5
        if hi - lo <= 1e-15:
            break
    return hi


def _crossing_either(y0c: float, qc: tuple[float, float, float, float], level: float) -> float:
    """:func:`_crossing` for a crossing in either direction."""
    if y0c + level > 0.0:
        return _crossing(y0c, qc, level)
    return _crossing(-y0c, (-qc[0], -qc[1], -qc[2], -qc[3]), -level)


def _level_crossed(levels: Sequence[float], a: float, b: float, eps: float) -> float | None:
    """The first level strictly crossed going from a to b (a not within eps of it)."""
    hit = None
    for lvl in levels:
        if (a - lvl) * (b - lvl) < 0.0 and abs(a - lvl) > eps:
            if hit is None or abs(lvl - a) < abs(hit - a):
                hit = lvl
    return hit


def dopri5_step(rhs: Rhs, y0: Vec, dt: float, out_t: Sequence[float], rtol: float,
                atol: Sequence[float], on_mode: Callable[[Vec], Vec], engine_free: bool,
                first_h: float, event_level: float, max_rhs: int, max_segments: int,
                n_free: int = 2, switch_levels: Sequence[float] = (), i_jump: int = 3,
                output_aux: Callable[[Vec], Any] | None = None
                ) -> tuple[list[Vec], list[Any], Vec, Any, int]:
    """Integrate ``y' = rhs(y)[0]`` over [0, dt] from ``y0``; y = (omega_e, v, ...).

    Args:
        rhs: y -> (dy/dt, what to keep of the evaluation: the flows at y).
        out_t: increasing output times in (0, dt], the last one dt.
        rtol, atol: the error tolerances of solve_ivp (atol per component).
        on_mode: puts a state on the mode's constraints (output states, event states).
        engine_free: the engine speed is a state of its own (power-split): its zero crossing
            is an event too.
        first_h: the trial step at the start and after every zero crossing.
        event_level: a speed that starts a segment at 0 crosses only below -event_level.
        max_rhs, max_segments: budgets; beyond them :class:`StepBudgetError`.
        n_free: the first n_free components are states (speeds) whose relative error is
            taken on their value; the others are running totals (SoC, fuel, energies)
            whose relative error is taken on their change over the step.
        switch_levels: engine speeds (with ``engine_free``) where the derivative of
            component ``i_jump`` (the fuel mass: the engine fires from idle speed on) jumps
            and nothing else does. A step that crosses one ends there, as at an event: its
            other components come from the dense output (the jump does not touch them),
            the fuel from a Gauss quadrature of the rate on the near side, and the next
            segment starts with the rate of the far side. Without this the error control
            resolves the jump with tens of rejected steps. A step that crosses a level
            well inside it is first taken again ending just past the level.

        output_aux: y -> what to keep at an output time inside the step (default: the rhs
            result there); the output at the step's end keeps the rhs result.

    Returns:
        (output states, what was kept at each, the end state, the rhs result there, number
        of rhs evaluations).
    """
    n = len(y0)
    scale_rows = list(zip(atol, [rtol] * n))
    # the relative tolerance of a running total (SoC, fuel, energies) is taken on what the
    # step adds to it, not on the total: 1e-6 of 380 g of fuel would be 4e-4 g per step
    offset = (0.0,) * n_free + tuple(y0[n_free:])
    t = 0.0
    y = y0
    k1, aux1 = rhs(y)
    n_rhs = 1
    h = min(first_h, dt)
    out_y: list[Vec] = []
    out_aux: list[Any] = []
    i_out = 0
    n_out = len(out_t)
    segments = 0
    lev_v = event_level if y[1] <= 0.0 else 0.0
    lev_w = event_level if (engine_free and y[0] <= 0.0) else 0.0
    rejected = False
    levels = tuple(switch_levels) if engine_free else ()
    rejected_at: tuple[float, float, float] | None = None
    retry_t = -1.0
    while t < dt - _TIME_EPS:
        if n_rhs > max_rhs:
            raise StepBudgetError(f'more than {max_rhs} right-hand-side evaluations '
                                  f'{t:.6f} s into the step (stiff or chattering input)')
        if t + h > dt - _TIME_EPS or t + 1.01 * h > dt:
            h = dt - t
        # stages
        y2 = tuple([a + h * _A21 * b for a, b in zip(y, k1)])
        k2, _ = rhs(y2)
        y3 = tuple([a + h * (_A31 * b + _A32 * c) for a, b, c in zip(y, k1, k2)])
        k3, _ = rhs(y3)
        y4 = tuple([a + h * (_A41 * b + _A42 * c + _A43 * d)
                    for a, b, c, d in zip(y, k1, k2, k3)])
        k4, _ = rhs(y4)
        y5 = tuple([a + h * (_A51 * b + _A52 * c + _A53 * d + _A54 * e)
                    for a, b, c, d, e in zip(y, k1, k2, k3, k4)])
        k5, _ = rhs(y5)
        y6 = tuple([a + h * (_A61 * b + _A62 * c + _A63 * d + _A64 * e + _A65 * f)
                    for a, b, c, d, e, f in zip(y, k1, k2, k3, k4, k5)])
        k6, _ = rhs(y6)
        y_new = tuple([a + h * (_B1 * b + _B3 * d + _B4 * e + _B5 * f + _B6 * g)
                       for a, b, d, e, f, g in zip(y, k1, k3, k4, k5, k6)])
        k7, aux7 = rhs(y_new)
        n_rhs += 6
        lvl = _level_crossed(levels, y[0], y_new[0], 0.5 * _LEVEL_NUDGE) if levels else None
        if lvl is not None and retry_t != t:
            # a switching level inside the step: take the step again so that it ends just
            # past the level, once per start time. The state at the level then comes from
            # the dense output at the end of a step that ends there (the mid-step dense output
            # is fourth order and its error is not controlled: over NEDC under the DP's
            # commands it put 4e-5 g into the fuel and 2e-7 into the SoC)
            s_l = _crossing_either(y[0], _dense_coeffs((k1, k2, k3, k4, k5, k6, k7), h)[0],
                                   -lvl)
            if _LEVEL_S_MIN < s_l < _LEVEL_S_MAX:
                retry_t = t
                h *= s_l * (1.0 + _LEVEL_OVERSHOOT)
                continue
        # error norm of solve_ivp: rms of err / (atol + rtol max(|y|, |y_new|)); across a
        # switching level without the jumping component (it is integrated apart, below)
        acc = 0.0
        for i, ((at, rt), a0, a, b, p1, p3, p4, p5, p6, p7) in enumerate(zip(
                scale_rows, offset, y, y_new, k1, k3, k4, k5, k6, k7)):
            if lvl is not None and i == i_jump:
                continue
            e = h * (_E1 * p1 + _E3 * p3 + _E4 * p4 + _E5 * p5 + _E6 * p6 + _E7 * p7)
            sc = at + rt * max(abs(a - a0), abs(b - a0))
            acc += (e / sc) ** 2
        err = math.sqrt(acc / n)
        if err > 1.0:
            # the error of a smooth step goes as h^5; across a kink of the right-hand side
            # (a limit that starts to act) it goes as h or h^2: after a second rejection at
            # the same time the order seen so far sets the next step
            order = 5.0
            if rejected_at is not None and rejected_at[0] == t and rejected_at[2] > err:
                h_prev, e_prev = rejected_at[1], rejected_at[2]
                order = min(5.0, max(1.0, math.log(e_prev / err) / math.log(h_prev / h)))
            rejected_at = (t, h, err)
            h *= max(_MIN_FACTOR ** (5.0 / order), _SAFETY * err ** (-1.0 / order))
            rejected = True
            continue
        rejected_at = None
        factor = _MAX_FACTOR if err == 0.0 else min(_MAX_FACTOR, _SAFETY * err ** -0.2)
        if rejected:
            factor = min(1.0, factor)
        rejected = False
        # zero crossings of v and (power-split) omega_e, switching levels, on the dense output
        q = None
        s_event = 2.0
        which = -1
        if y_new[1] + lev_v <= 0.0 < y[1] + lev_v:
            q = _dense_coeffs((k1, k2, k3, k4, k5, k6, k7), h)
            s_event, which = _crossing(y[1], q[1], lev_v), 1
        if engine_free and y_new[0] + lev_w <= 0.0 < y[0] + lev_w:
            q = q or _dense_coeffs((k1, k2, k3, k4, k5, k6, k7), h)
            s_w = _crossing(y[0], q[0], lev_w)
            if s_w < s_event:
                s_event, which = s_w, 0
        if lvl is not None:
            q = q or _dense_coeffs((k1, k2, k3, k4, k5, k6, k7), h)
            s_l = _crossing_either(y[0], q[0], -lvl)
            if s_l < s_event:
                s_event, which = s_l, 2
        t_stop = t + h if which < 0 else t + s_event * h

        def state_at(s: float) -> Vec:
            """The dense output at s of this step; the jumping component by quadrature of
            its rate on the near side of the level (the dense output mixes both sides)."""
            assert q is not None
            ys = _dense_eval(y, q, s)
            if lvl is None:
                return ys
            nonlocal n_rhs
            total = 0.0
            for node, weight in _GAUSS:
                total += weight * rhs(on_mode(_dense_eval(y, q, node * s)))[0][i_jump]
            n_rhs += 3
            return ys[:i_jump] + (y[i_jump] + h * s * total,) + ys[i_jump + 1:]
        # outputs in (t, t_stop]
        while i_out < n_out and out_t[i_out] <= t_stop + _TIME_EPS:
            to = out_t[i_out]
            if which < 0 and lvl is None and abs(to - (t + h)) <= _TIME_EPS:
                yo, ao = on_mode(y_new), aux7
            else:
                if q is None:
                    q = _dense_coeffs((k1, k2, k3, k4, k5, k6, k7), h)
                yo = on_mode(state_at(min((to - t) / h, 1.0)))
                ao = rhs(yo)[1] if output_aux is None else output_aux(yo)
                n_rhs += 1
            out_y.append(yo)
            out_aux.append(ao)
            i_out += 1
        if which < 0:
            t, y, k1, aux1 = t + h, y_new, k7, aux7
            h *= factor
            continue
        segments += 1
        if segments > max_segments:
            raise StepBudgetError(f'more than {max_segments} zero crossings in one step')
        ye = list(state_at(s_event))
        if which == 2:
            # a switching level: the state is not changed; the far side's rate from here
            assert lvl is not None
            ye[0] = lvl
            y = on_mode(tuple(ye))
            far = lvl + (_LEVEL_NUDGE if y_new[0] > lvl else -_LEVEL_NUDGE)
            k1, aux1 = rhs((far,) + y[1:])
            n_rhs += 1
            t = t_stop
            h = min(h, max(dt - t, 0.0))
            continue
        # v or omega_e reached 0: the state on exactly 0 there, a new segment from it
        ye[which] = 0.0
        if which == 1 and ye[1] < 0.0:
            ye[1] = 0.0
        y = on_mode(tuple(ye))
        t = t_stop
        k1, aux1 = rhs(y)
        n_rhs += 1
        lev_v = event_level if y[1] <= 0.0 else 0.0
        lev_w = event_level if (engine_free and y[0] <= 0.0) else 0.0
        h = min(first_h, max(dt - t, 0.0))
    y = on_mode(y)
    while i_out < n_out:                       # outputs at dt (rounding)
        out_y.append(y)
        out_aux.append(aux1)
        i_out += 1
    out_y[-1] = y
    out_aux[-1] = aux1
    return out_y, out_aux, y, aux1, n_rhs
