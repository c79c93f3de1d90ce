"""Component models: engine fuel rate and torque curve, MG1/MG2 losses and torque limits.

The paper (section 4.1) derives "analytic expressions" of the fuel rate m_f(omega_e, tau_e)
and of the machine losses P_loss(tau, omega) of eq. (35) from map data. This module
evaluates such fits, written by :mod:`hev_sim_node.model.fitting` into ``data/component_fits.json``
(the project's own coefficients; the third-party maps stay in ``shared/data``).

Two layers:

* :class:`ComponentFits` (from :func:`load_component_fits`) evaluates the fits on the
  *unscaled* map axes of the ADVISOR 1st-generation Prius parts (1NZ-FXE engine, 15 kW MG1,
  30 kW MG2).
* :class:`Engine` and :class:`ElectricMachine` scale them to the vehicle of the parameter
  file with ADVISOR's torque and speed factors (``map_torque_scale`` s_t and
  ``map_speed_scale`` s_w): a quantity of power (fuel rate, loss) at the scaled point
  (s_t tau, s_w omega) is s_t s_w times the map's at (tau, omega), so BSFC and efficiency
  are preserved.

Torque limits: the engine's is the fitted wide-open-throttle curve, scaled; the machines'
are analytic, ``min(max_torque_nm, max_power_w / |omega|)`` up to ``max_speed_rpm``, taken
from the parameter file (Prius-class sizes: MG1 about 42 kW, MG2 60 kW / 207 Nm), while the
loss *shape* is the fitted map, scaled.

Sign convention of the machines (everywhere in this module): motor convention, the
mechanical power ``tau * omega`` is positive when motoring (drawn from the battery) and
negative when generating. The loss is positive in all four quadrants.

Every function is vectorised over numpy arrays (broadcasting its arguments) and has no
Python loop over operating points.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence, cast

import numpy as np
import numpy.typing as npt

from ..errors import FitDataError
from .params import RPM_TO_RAD_S, EngineParams, MachineParams, VehicleParams

__all__ = [
    'FloatArray',
    'Axis',
    'PolyTerms',
    'EngineFit',
    'MachineLossFit',
    'ComponentFits',
    'Engine',
    'ElectricMachine',
    'Components',
    'FITS_SCHEMA',
    'FITS_SCHEMA_VERSION',
    'default_fits_path',
    'load_component_fits',
    'component_fits_from_dict',
    'load_components',
]

FloatArray = npt.NDArray[np.float64]

FITS_SCHEMA = 'hev_sim_node.component_fits'
FITS_SCHEMA_VERSION = 1

# relative tolerance on speed-range tests, so that a grid point computed as rpm * pi/30
# equal to a limit counts as inside
_SPEED_TOL = 1e-9

RAD_S_TO_RPM = 30.0 / math.pi
#: below this speed the engine's drag torque fades linearly to zero at rest (about 95 rpm)
FRICTION_RAMP_RAD_S = 10.0
#: the engine fires from this fraction of its idle speed (where the governor fades torque in)
FIRING_FRACTION_OF_IDLE = 0.95


def default_fits_path() -> Path:
    """The shipped ``data/component_fits.json`` beside this module."""
    return Path(__file__).resolve().parent / 'data' / 'component_fits.json'


# --------------------------------------------------------------------------- fit pieces


@dataclass(frozen=True)
class Axis:
    """A normalised variable ``x = (value - offset) / scale``."""

    offset: float
    scale: float

    def __call__(self, value: FloatArray) -> FloatArray:
        return (value - self.offset) / self.scale


def _horner_function(terms: tuple[tuple[int, int, float], ...]) -> Callable[[float, float], float]:
    """A Python function (x, y) -> sum c x**i y**j in nested Horner form.

    The expression is generated from the coefficients (``repr`` of each float, so exact) and
    compiled once; it runs about ten times faster than a loop over the terms, which matters
    in the plant's right-hand side (a few hundred thousand evaluations per route).
    """
    by_i: dict[int, dict[int, float]] = {}
    for i, j, c in terms:
        row = by_i.setdefault(i, {})
        row[j] = row.get(j, 0.0) + c

    def horner(coef: dict[int, float], var: str) -> str:
        top = max(coef)
        expr = repr(float(coef.get(top, 0.0)))
        for k in range(top - 1, -1, -1):
            expr = f'({repr(float(coef.get(k, 0.0)))} + {var} * {expr})'
        return expr

    if not by_i:
        return lambda x, y: 0.0
    inner = {i: horner(row, 'y') for i, row in by_i.items()}
    top = max(inner)
    expr = inner[top]
    for i in range(top - 1, -1, -1):
        expr = f'({inner.get(i, "0.0")} + x * {expr})'
    fn = eval(f'lambda x, y: {expr}', {'__builtins__': {}})  # noqa: S307 - numbers only
    return cast(Callable[[float, float], float], fn)


@dataclass(frozen=True)
class PolyTerms:
    """A sparse 2-D polynomial ``sum_k c_k x**i_k * y**j_k``.

    Attributes:
        exponents: the pairs (i_k, j_k).
        coefficients: the c_k, one per pair.
    """

    exponents: tuple[tuple[int, int], ...]
    coefficients: tuple[float, ...]
    _c: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, '_c', np.asarray(self.coefficients, dtype=float))
        object.__setattr__(self, '_terms', tuple(
            (int(i), int(j), float(c)) for (i, j), c in zip(self.exponents, self.coefficients)))
        object.__setattr__(self, '_nx', max((i for i, _ in self.exponents), default=0))
        object.__setattr__(self, '_ny', max((j for _, j in self.exponents), default=0))
        object.__setattr__(self, '_horner', _horner_function(self._terms))  # type: ignore[attr-defined]

    def scalar(self, x: float, y: float) -> float:
        """Evaluate at one point with Python floats (the plant's right-hand side): a nested
        Horner scheme, in x of polynomials in y, compiled once from the coefficients."""
        return self._horner(x, y)  # type: ignore[attr-defined,no-any-return]

    def outer(self, x: FloatArray, y: FloatArray) -> FloatArray:
        """Evaluate on the grid ``x[:, None], y[None, :]`` of two 1-D arrays: X C Y^T."""
        x = np.asarray(x, dtype=float).ravel()
        y = np.asarray(y, dtype=float).ravel()
        coef = np.zeros((self._nx + 1, self._ny + 1))  # type: ignore[attr-defined]
        for i, j, c in self._terms:  # type: ignore[attr-defined]
            coef[i, j] += c
        xv = np.vander(x, self._nx + 1, increasing=True)  # type: ignore[attr-defined]
        yv = np.vander(y, self._ny + 1, increasing=True)  # type: ignore[attr-defined]
        return xv @ coef @ yv.T

    def at_y(self, x: FloatArray, y: float) -> FloatArray:
        """Evaluate at an array ``x`` and one ``y``: collapsed to a 1-D polynomial in x."""
        coef = np.zeros(self._nx + 1)  # type: ignore[attr-defined]
        for i, j, c in self._terms:  # type: ignore[attr-defined]
            coef[i] += c * y ** j
        return np.polynomial.polynomial.polyval(np.asarray(x, dtype=float), coef)

    def __call__(self, x: FloatArray, y: FloatArray) -> FloatArray:
        """Evaluate at broadcast arrays ``x``, ``y``: ``sum_k c_k (x**i_k y**j_k)`` term by
        term in the order of the exponents, the powers built once by repeated products (a
        power 0 is the factor 1, left out: the same numbers), every term in one buffer."""
        if np.ndim(x) == 0 and np.ndim(y) == 0:
            return np.float64(self.scalar(float(x), float(y)))
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        shape = np.broadcast_shapes(x.shape, y.shape)
        out = np.zeros(shape)
        if not self.exponents:
            return out
        xp: list[FloatArray] = [x]
        for _ in range(self._nx - 1):  # type: ignore[attr-defined]
            xp.append(xp[-1] * x)
        yp: list[FloatArray] = [y]
        for _ in range(self._ny - 1):  # type: ignore[attr-defined]
            yp.append(yp[-1] * y)
        buf = np.empty(shape)
        for (i, j), c in zip(self.exponents, self._c):
            if i and j:
                np.multiply(xp[i - 1], yp[j - 1], out=buf)
                buf *= c
            elif i or j:
                np.multiply(xp[i - 1] if i else yp[j - 1], c, out=buf)
            else:
                buf.fill(c)
            out += buf
        return out


@dataclass(frozen=True)
class EngineFit:
    """Fits of the unscaled engine map (1NZ-FXE, ADVISOR FC_PRIUS_JPN).

    Attributes:
        fuel: m_f0 in g/s as a polynomial in ``fuel_speed(omega)`` and ``fuel_torque(tau)``.
        fuel_speed, fuel_torque: normalisations of omega (rad/s) and tau (Nm).
        fuel_speed_domain_rad_s: map speed range of the fuel fit (lowest, highest).
        fuel_torque_domain_nm: map torque range of the fuel fit (lowest, highest).
        wot: wide-open-throttle torque in Nm as a polynomial in ``wot_speed(omega)``
            (exponents (i, 0)).
        wot_speed: normalisation of omega (rad/s) for ``wot``.
        wot_speed_domain_rad_s: map speed range of the torque curve.
    """

    fuel: PolyTerms
    fuel_speed: Axis
    fuel_torque: Axis
    fuel_speed_domain_rad_s: tuple[float, float]
    fuel_torque_domain_nm: tuple[float, float]
    wot: PolyTerms
    wot_speed: Axis
    wot_speed_domain_rad_s: tuple[float, float]

    def fuel_rate_g_s(self, omega_rad_s: npt.ArrayLike, tau_nm: npt.ArrayLike) -> FloatArray:
        """m_f0(omega, tau) of the map in g/s.

        The speed is clamped to the fitted speed range and the torque to >= 0 (a dragged or
        idling engine is evaluated at zero torque), so the polynomial is never
        extrapolated in speed; the result is clipped at 0.
        """
        lo, hi = self.fuel_speed_domain_rad_s
        w = np.clip(np.asarray(omega_rad_s, dtype=float), lo, hi)
        t = np.maximum(np.asarray(tau_nm, dtype=float), 0.0)
        return np.maximum(self.fuel(self.fuel_speed(w), self.fuel_torque(t)), 0.0)

    def fuel_rate_scalar_g_s(self, omega_rad_s: float, tau_nm: float) -> float:
        """:meth:`fuel_rate_g_s` at one point with Python floats (same formula)."""
        lo, hi = self.fuel_speed_domain_rad_s
        w = min(max(omega_rad_s, lo), hi)
        t = max(tau_nm, 0.0)
        sp, tq = self.fuel_speed, self.fuel_torque
        return max(self.fuel.scalar((w - sp.offset) / sp.scale, (t - tq.offset) / tq.scale), 0.0)

    def max_torque_scalar_nm(self, omega_rad_s: float) -> float:
        """:meth:`max_torque_nm` at one speed with Python floats (same formula)."""
        lo, hi = self.wot_speed_domain_rad_s
        w = min(max(omega_rad_s, lo), hi)
        sp = self.wot_speed
        return max(self.wot.scalar((w - sp.offset) / sp.scale, 0.0), 0.0)

    def max_torque_nm(self, omega_rad_s: npt.ArrayLike) -> FloatArray:
        """Wide-open-throttle torque of the map in Nm, speed clamped to the fitted range."""
        lo, hi = self.wot_speed_domain_rad_s
        w = np.clip(np.asarray(omega_rad_s, dtype=float), lo, hi)
        return np.maximum(self.wot(self.wot_speed(w), np.zeros_like(w)), 0.0)


@dataclass(frozen=True)
class MachineLossFit:
    """Loss fit of an unscaled machine map (motor + inverter), motor sign convention.

    With t = |tau| / torque_scale, w = min(|omega|, speed_domain_max) / speed_scale and
    s = sign(tau * omega) (+1 motoring, -1 generating)::

        P_loss0 = symmetric(t, w) + s * power_sign(t, w)

    Every term of ``power_sign`` holds both t and w (exponents >= 1), so it vanishes on
    the axes tau = 0 and omega = 0 and the loss is continuous across quadrants. It
    carries the difference between motoring (P (1/eta - 1)) and generating
    (|P| (1 - eta)) at equal efficiency.

    Above the map's torque envelope min(envelope_max_torque_nm, envelope_max_power_w/|omega|)
    the loss is the loss on the envelope times (|tau| / tau_envelope)**2 (copper-loss
    growth), so it stays finite and positive where the polynomial has no data.
    """

    torque_scale: float
    speed_scale: float
    symmetric: PolyTerms
    power_sign: PolyTerms
    envelope_max_torque_nm: float
    envelope_max_power_w: float
    speed_domain_max_rad_s: float
    torque_domain_max_nm: float

    def envelope_nm(self, omega_rad_s: npt.ArrayLike) -> FloatArray:
        """Map torque envelope min(T_max, P_max / |omega|) in Nm (T_max at omega = 0)."""
        w = np.abs(np.asarray(omega_rad_s, dtype=float))
        cap = self.envelope_max_power_w / np.maximum(w, self.envelope_max_power_w
                                                     / self.envelope_max_torque_nm)
        return np.minimum(self.envelope_max_torque_nm, cap)

    def loss_scalar_w(self, tau: float, omega: float) -> float:
        """:meth:`loss_w` at one point with Python floats (same formula)."""
        # the constants and the two polynomials' Horner functions in one look-up (the
        # plant's right-hand side calls this some 70 000 times per route)
        fast = self.__dict__.get('_scalar_constants')
        if fast is None:
            fast = self.__dict__['_scalar_constants'] = (
                self.envelope_max_power_w / self.envelope_max_torque_nm,   # corner speed
                self.envelope_max_power_w, self.envelope_max_torque_nm, self.torque_scale,
                self.speed_domain_max_rad_s, self.speed_scale,
                getattr(self.symmetric, '_horner'),       # what PolyTerms.scalar calls
                getattr(self.power_sign, '_horner'))
        corner, p_max, t_max, t_scale, w_max, w_scale, symmetric, power_sign = fast
        abs_tau, abs_w = abs(tau), abs(omega)
        cap = p_max / max(abs_w, corner)
        tau_in = min(abs_tau, t_max, cap)
        t = tau_in / t_scale
        w = min(abs_w, w_max) / w_scale
        prod = tau * omega
        sign = (prod > 0) - (prod < 0)
        loss = max(symmetric(t, w) + sign * power_sign(t, w), 0.0)
        ratio = abs_tau / tau_in if tau_in > 0 else 1.0
        return loss * ratio * ratio

    def loss_grid_w(self, tau_nm: npt.ArrayLike, omega_rad_s: npt.ArrayLike) -> FloatArray:
        """:meth:`loss_w` on the grid ``tau[:, None] x omega[None, :]`` of two 1-D arrays.

        Inside the map envelope the polynomial is separable and is evaluated with two small
        matrix products; the few points beyond the envelope take the element-wise formula.
        """
        tau = np.asarray(tau_nm, dtype=float).ravel()
        omega = np.asarray(omega_rad_s, dtype=float).ravel()
        t = np.abs(tau) / self.torque_scale
        w = np.minimum(np.abs(omega), self.speed_domain_max_rad_s) / self.speed_scale
        sign = np.sign(tau)[:, None] * np.sign(omega)[None, :]
        loss = np.maximum(self.symmetric.outer(t, w) + sign * self.power_sign.outer(t, w), 0.0)
        outside = np.abs(tau)[:, None] > self.envelope_nm(omega)[None, :]
        if outside.any():
            ti, wi = np.nonzero(outside)
            loss[ti, wi] = self.loss_w(tau[ti], omega[wi])
        return loss

    def loss_at_speed_w(self, tau_nm: npt.ArrayLike, omega_rad_s: float) -> FloatArray:
        """:meth:`loss_w` for an array of torques at one speed (1-D polynomials in torque)."""
        tau = np.asarray(tau_nm, dtype=float)
        omega = float(omega_rad_s)
        abs_tau = np.abs(tau)
        tau_in = np.minimum(abs_tau, float(self.envelope_nm(omega)))
        t = tau_in / self.torque_scale
        w = min(abs(omega), self.speed_domain_max_rad_s) / self.speed_scale
        sign = np.sign(tau) * np.sign(omega)
        loss = np.maximum(self.symmetric.at_y(t, w) + sign * self.power_sign.at_y(t, w), 0.0)
        ratio = np.divide(abs_tau, tau_in, out=np.ones_like(abs_tau), where=tau_in > 0)
        return loss * ratio * ratio

    def loss_w(self, tau_nm: npt.ArrayLike, omega_rad_s: npt.ArrayLike) -> FloatArray:
        """P_loss0(tau, omega) of the map in W, >= 0 and finite in all four quadrants."""
        if np.ndim(tau_nm) == 0 and np.ndim(omega_rad_s) == 0:
            return np.float64(self.loss_scalar_w(float(tau_nm), float(omega_rad_s)))  # type: ignore[arg-type]
        tau, omega = np.broadcast_arrays(np.asarray(tau_nm, dtype=float),
                                         np.asarray(omega_rad_s, dtype=float))
        abs_tau = np.abs(tau)
        env = self.envelope_nm(omega)
        tau_in = np.minimum(abs_tau, env)
        t = tau_in / self.torque_scale
        w = np.minimum(np.abs(omega), self.speed_domain_max_rad_s) / self.speed_scale
        s = np.sign(tau * omega)
        loss = np.maximum(self.symmetric(t, w) + s * self.power_sign(t, w), 0.0)
        ratio = np.divide(abs_tau, tau_in, out=np.ones_like(abs_tau), where=tau_in > 0)
        return loss * ratio * ratio


@dataclass(frozen=True)
class ComponentFits:
    """All fitted component maps (unscaled), as read from ``component_fits.json``.

    Attributes:
        engine: fuel-rate and torque-curve fits.
        generator: MG1 loss fit.
        motor: MG2 loss fit.
        fit_date: ISO date the fits were made.
        errors: the fit errors recorded in the file, by section (informative).
        source: the file read, or ``''``.
    """

    engine: EngineFit
    generator: MachineLossFit
    motor: MachineLossFit
    fit_date: str
    errors: Mapping[str, Mapping[str, float]]
    source: str = ''


# --------------------------------------------------------------------------- loading


class _Reader:
    """Typed access to a nested mapping; errors name the dotted key."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, reason: str) -> FitDataError:
        where = f'{self.source}: ' if self.source else ''
        return FitDataError(f'{where}{key}: {reason}; re-create the file with '
                            '`fit_component_maps` or fix the key')

    def mapping(self, data: Mapping[str, Any], key: str, path: str) -> Mapping[str, Any]:
        full = f'{path}.{key}' if path else key
        if key not in data:
            raise self.fail(full, 'missing key')
        value = data[key]
        if not isinstance(value, Mapping):
            raise self.fail(full, f'expected a mapping, got {type(value).__name__}')
        return value

    def number(self, data: Mapping[str, Any], key: str, path: str,
               positive: bool = False) -> float:
        full = f'{path}.{key}'
        if key not in data:
            raise self.fail(full, 'missing key')
        value = data[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(full, f'expected a number, got {value!r}')
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(full, f'must be finite, got {value!r}')
        if positive and value <= 0:
            raise self.fail(full, f'must be positive, got {value!r}')
        return value

    def numbers(self, data: Mapping[str, Any], key: str, path: str) -> tuple[float, ...]:
        full = f'{path}.{key}'
        if key not in data:
            raise self.fail(full, 'missing key')
        value = data[key]
        if not isinstance(value, Sequence) or isinstance(value, str) or not value:
            raise self.fail(full, 'expected a non-empty list of numbers')
        out = []
        for k, v in enumerate(value):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise self.fail(f'{full}[{k}]', f'expected a finite number, got {v!r}')
            out.append(float(v))
        return tuple(out)

    def interval(self, data: Mapping[str, Any], key: str, path: str) -> tuple[float, float]:
        lo_hi = self.numbers(data, key, path)
        if len(lo_hi) != 2 or not lo_hi[0] < lo_hi[1]:
            raise self.fail(f'{path}.{key}', f'expected [low, high] with low < high, got '
                            f'{list(lo_hi)}')
        return lo_hi[0], lo_hi[1]

    def axis(self, data: Mapping[str, Any], key: str, path: str,
             centred: bool = True) -> Axis:
        sub = self.mapping(data, key, path)
        full = f'{path}.{key}'
        offset = self.number(sub, 'offset', full) if centred else 0.0
        return Axis(offset=offset, scale=self.number(sub, 'scale', full, positive=True))

    def poly(self, data: Mapping[str, Any], path: str, min_exponent: int = 0,
             one_d: bool = False) -> PolyTerms:
        if 'exponents' not in data:
            raise self.fail(f'{path}.exponents', 'missing key')
        raw = data['exponents']
        if not isinstance(raw, Sequence) or isinstance(raw, str) or not raw:
            raise self.fail(f'{path}.exponents', 'expected a non-empty list of [i, j] pairs')
        exps: list[tuple[int, int]] = []
        for k, pair in enumerate(raw):
            ok = (isinstance(pair, Sequence) and not isinstance(pair, str) and len(pair) == 2
                  and all(isinstance(e, int) and not isinstance(e, bool) and 0 <= e <= 12
                          for e in pair))
            if not ok:
                raise self.fail(f'{path}.exponents[{k}]',
                                f'expected a pair of integers in [0, 12], got {pair!r}')
            if min(pair) < min_exponent:
                raise self.fail(f'{path}.exponents[{k}]',
                                f'every exponent must be >= {min_exponent} here '
                                f'(got {list(pair)})')
            if one_d and pair[1] != 0:
                raise self.fail(f'{path}.exponents[{k}]',
                                'a curve of one variable needs exponents [i, 0], got '
                                f'{list(pair)}')
            exps.append((int(pair[0]), int(pair[1])))
        coefs = self.numbers(data, 'coefficients', path)
        if len(coefs) != len(exps):
            raise self.fail(f'{path}.coefficients',
                            f'{len(coefs)} coefficients for {len(exps)} exponent pairs')
        return PolyTerms(tuple(exps), coefs)


def load_component_fits(path: str | Path | None = None) -> ComponentFits:
    """Read and validate a fitted-coefficient file.

    Args:
        path: the JSON file; ``None`` for the shipped ``data/component_fits.json``.

    Raises:
        FitDataError: unreadable file, invalid JSON, or a missing or invalid key; the
            message names the dotted key (``engine.fuel_rate.coefficients``).
    """
    file = Path(path) if path is not None else default_fits_path()
    try:
        text = file.read_text(encoding='utf-8')
    except OSError as exc:
        raise FitDataError(f'{file}: cannot read the component fits ({exc.strerror}); '
                           'run `fit_component_maps` to create it') from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FitDataError(f'{file}: not valid JSON ({exc})') from exc
    return component_fits_from_dict(data, source=str(file))


def component_fits_from_dict(data: Any, source: str = '') -> ComponentFits:
    """Build :class:`ComponentFits` from the parsed JSON (see :func:`load_component_fits`)."""
    r = _Reader(source)
    if not isinstance(data, Mapping):
        raise r.fail('<top>', 'the fits file must hold a JSON object')
    if data.get('schema') != FITS_SCHEMA:
        raise r.fail('schema', f'expected {FITS_SCHEMA!r}, got {data.get("schema")!r}')
    if data.get('schema_version') != FITS_SCHEMA_VERSION:
        raise r.fail('schema_version', f'this version reads {FITS_SCHEMA_VERSION}, got '
                     f'{data.get("schema_version")!r}')
    fit_date = data.get('fit_date')
    if not isinstance(fit_date, str) or not fit_date:
        raise r.fail('fit_date', f'expected an ISO date string, got {fit_date!r}')

    eng = r.mapping(data, 'engine', '')
    fuel = r.mapping(eng, 'fuel_rate', 'engine')
    p = 'engine.fuel_rate'
    fuel_dom = r.mapping(fuel, 'domain', p)
    wot = r.mapping(eng, 'max_torque', 'engine')
    q = 'engine.max_torque'
    wot_dom = r.mapping(wot, 'domain', q)
    engine = EngineFit(
        fuel=r.poly(fuel, p),
        fuel_speed=r.axis(fuel, 'speed_axis', p),
        fuel_torque=r.axis(fuel, 'torque_axis', p),
        fuel_speed_domain_rad_s=r.interval(fuel_dom, 'omega_rad_s', f'{p}.domain'),
        fuel_torque_domain_nm=r.interval(fuel_dom, 'tau_nm', f'{p}.domain'),
        wot=r.poly(wot, q, one_d=True),
        wot_speed=r.axis(wot, 'speed_axis', q),
        wot_speed_domain_rad_s=r.interval(wot_dom, 'omega_rad_s', f'{q}.domain'),
    )
    machines = {name: _machine_fit(r, data, name) for name in ('generator', 'motor')}
    errors: dict[str, dict[str, float]] = {}
    for section, sub, key in (('engine', 'fuel_rate', 'engine_fuel_rate'),
                              ('engine', 'max_torque', 'engine_max_torque'),
                              ('generator', 'loss', 'generator_loss'),
                              ('motor', 'loss', 'motor_loss')):
        raw = data[section][sub].get('errors', {})
        if isinstance(raw, Mapping):
            errors[key] = {str(k): float(v) for k, v in raw.items()
                           if isinstance(v, (int, float)) and not isinstance(v, bool)}
    return ComponentFits(engine=engine, generator=machines['generator'],
                         motor=machines['motor'], fit_date=fit_date, errors=errors,
                         source=source)


def _machine_fit(r: _Reader, data: Mapping[str, Any], name: str) -> MachineLossFit:
    sec = r.mapping(data, name, '')
    loss = r.mapping(sec, 'loss', name)
    p = f'{name}.loss'
    env = r.mapping(loss, 'envelope', p)
    dom = r.mapping(loss, 'domain', p)
    speed_dom = r.interval(dom, 'abs_omega_rad_s', f'{p}.domain')
    torque_dom = r.interval(dom, 'abs_tau_nm', f'{p}.domain')
    return MachineLossFit(
        torque_scale=r.axis(loss, 'torque_axis', p, centred=False).scale,
        speed_scale=r.axis(loss, 'speed_axis', p, centred=False).scale,
        symmetric=r.poly(r.mapping(loss, 'symmetric', p), f'{p}.symmetric'),
        power_sign=r.poly(r.mapping(loss, 'power_sign', p), f'{p}.power_sign',
                          min_exponent=1),
        envelope_max_torque_nm=r.number(env, 'max_torque_nm', f'{p}.envelope', positive=True),
        envelope_max_power_w=r.number(env, 'max_power_w', f'{p}.envelope', positive=True),
        speed_domain_max_rad_s=speed_dom[1],
        torque_domain_max_nm=torque_dom[1],
    )


# --------------------------------------------------------------------------- scaled models


class Engine:
    """Engine fuel rate and torque limits of the vehicle, from the scaled 1NZ-FXE fits.

    Args:
        params: the engine section of the parameter file (limits and ADVISOR scale factors
            s_t = ``map_torque_scale``, s_w = ``map_speed_scale``).
        fit: the unscaled map fits.
    """

    def __init__(self, params: EngineParams, fit: EngineFit) -> None:
        self.params = params
        self.fit = fit
        self.torque_scale = params.map_torque_scale
        self.speed_scale = params.map_speed_scale
        self.idle_speed_rad_s = params.idle_speed_rpm * RPM_TO_RAD_S
        self.max_speed_rad_s = params.max_speed_rpm * RPM_TO_RAD_S

    def fuel_rate_g_s(self, omega_e_rad_s: npt.ArrayLike, tau_e_nm: npt.ArrayLike) -> FloatArray:
        """Fuel rate m_f(omega_e, tau_e) in g/s, the m_f of the cost (33).

        m_f = s_t s_w m_f0(omega_e / s_w, tau_e / s_t) (ADVISOR scaling, BSFC preserved),
        with the map's speed clamped to the fitted range (below the lowest map speed the
        fit is held at that speed, not extrapolated). Cases:

        * omega_e <= 0 (stopped; a reverse speed is not an engine state): exactly 0.
        * 0 < omega_e < idle speed, tau_e <= 0: 0 (the engine is not firing; it may be
          dragged, e.g. in parallel mode at low vehicle speed).
        * 0 < omega_e < idle speed, tau_e > 0: outside the envelope
          (:meth:`max_torque_nm` is 0 there); the fit's value is returned, so such a point
          is never free.
        * omega_e >= idle speed: the fit; at tau_e = 0 that is the idle fuel rate
          (positive); tau_e < 0 (outside the envelope, ``min_torque_nm`` = 0) is evaluated
          at tau_e = 0.

        Never negative. Arguments broadcast.
        """
        omega, tau = np.broadcast_arrays(np.asarray(omega_e_rad_s, dtype=float),
                                         np.asarray(tau_e_nm, dtype=float))
        fuel = self.torque_scale * self.speed_scale * self.fit.fuel_rate_g_s(
            omega / self.speed_scale, tau / self.torque_scale)
        firing = omega >= self.idle_speed_rad_s * (1.0 - _SPEED_TOL)
        out = np.where((omega > 0) & (firing | (tau > 0)), fuel, 0.0)
        return out

    def fuel_rate_scalar_g_s(self, omega_e_rad_s: float, tau_e_nm: float) -> float:
        """:meth:`fuel_rate_g_s` at one point with Python floats (the plant's right-hand side)."""
        if omega_e_rad_s <= 0.0:
            return 0.0
        if omega_e_rad_s < self.idle_speed_rad_s * (1.0 - _SPEED_TOL) and tau_e_nm <= 0.0:
            return 0.0
        return self.torque_scale * self.speed_scale * self.fit.fuel_rate_scalar_g_s(
            omega_e_rad_s / self.speed_scale, tau_e_nm / self.torque_scale)

    def max_torque_scalar_nm(self, omega_e_rad_s: float) -> float:
        """:meth:`max_torque_nm` at one speed with Python floats."""
        if not (self.idle_speed_rad_s * (1.0 - _SPEED_TOL) <= omega_e_rad_s
                <= self.max_speed_rad_s * (1.0 + _SPEED_TOL)):
            return 0.0
        return self.torque_scale * self.fit.max_torque_scalar_nm(omega_e_rad_s / self.speed_scale)

    # ------------------------------------------------------------------ drag and fuel cut
    def friction_torque_nm(self, omega_e_rad_s: npt.ArrayLike) -> FloatArray:
        """Drag torque tau_f >= 0 (Nm) of the engine turning unfuelled at omega_e.

        tau_f = fmep(N) V_d / (4 pi) (four-stroke), fmep = c0 + c1 N/1000 + c2 (N/1000)^2 bar
        with N in rpm (the vehicle file's ``engine.fmep_*`` and ``displacement_l``). Below
        ``FRICTION_RAMP_RAD_S`` the torque fades linearly to 0 at rest, so an engine coming to
        a stop decelerates smoothly (static friction then holds it). 0 for omega_e <= 0.
        """
        omega = np.asarray(omega_e_rad_s, dtype=float)
        krpm = omega * (RAD_S_TO_RPM / 1000.0)
        e = self.params
        fmep_pa = 1e5 * (e.fmep_c0_bar + krpm * (e.fmep_c1_bar + krpm * e.fmep_c2_bar))
        tau = fmep_pa * (e.displacement_l * 1e-3) / (4.0 * math.pi)
        return np.where(omega > 0.0, tau * np.minimum(omega / FRICTION_RAMP_RAD_S, 1.0), 0.0)

    def friction_torque_scalar_nm(self, omega_e_rad_s: float) -> float:
        """:meth:`friction_torque_nm` at one speed with Python floats."""
        if omega_e_rad_s <= 0.0:
            return 0.0
        e = self.params
        krpm = omega_e_rad_s * (RAD_S_TO_RPM / 1000.0)
        fmep_pa = 1e5 * (e.fmep_c0_bar + krpm * (e.fmep_c1_bar + krpm * e.fmep_c2_bar))
        tau = fmep_pa * (e.displacement_l * 1e-3) / (4.0 * math.pi)
        return tau * min(omega_e_rad_s / FRICTION_RAMP_RAD_S, 1.0)

    @property
    def firing_speed_rad_s(self) -> float:
        """Lowest speed at which the engine fires: 95 % of idle, where the governor starts to
        fade its torque in (below it the engine only turns, dragged)."""
        return FIRING_FRACTION_OF_IDLE * self.idle_speed_rad_s

    def fuelled(self, omega_e_rad_s: float, tau_e_cmd_nm: float) -> bool:
        """The fuel-cut rule: the engine is fuelled when it turns at or above the firing speed
        and the request is not negative; a negative request (or a lower speed) is a fuel cut,
        and the engine then delivers -tau_f(omega_e) (:meth:`friction_torque_nm`). A fuelled
        engine at zero torque idles: it burns the map's fuel at that speed and delivers 0."""
        return omega_e_rad_s >= self.firing_speed_rad_s and tau_e_cmd_nm >= 0.0

    @property
    def idle_fuel_g_s(self) -> float:
        """Fuel rate in g/s at idle speed and zero torque."""
        return float(self.fuel_rate_g_s(self.idle_speed_rad_s, 0.0))

    def max_torque_nm(self, omega_e_rad_s: npt.ArrayLike) -> FloatArray:
        """Upper torque limit tau_emax(omega_e) of (38) in Nm.

        The fitted wide-open-throttle curve scaled, s_t T_wot0(omega_e / s_w), between
        idle and maximum speed (map speed clamped to the fitted range); 0 below idle speed
        and above maximum speed; never negative.
        """
        omega = np.asarray(omega_e_rad_s, dtype=float)
        curve = self.torque_scale * self.fit.max_torque_nm(omega / self.speed_scale)
        inside = ((omega >= self.idle_speed_rad_s * (1.0 - _SPEED_TOL))
                  & (omega <= self.max_speed_rad_s * (1.0 + _SPEED_TOL)))
        return np.where(inside, curve, 0.0)

    def min_torque_nm(self, omega_e_rad_s: npt.ArrayLike) -> FloatArray:
        """Lower torque limit tau_emin(omega_e) of (38): 0 Nm (no negative engine torque)."""
        return np.zeros(np.shape(omega_e_rad_s))

    def torque_ok(self, omega_e_rad_s: npt.ArrayLike,
                  tau_e_nm: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Mask of the operating points inside the envelope min_torque <= tau <= max_torque.

        A stopped engine (omega = 0) is inside only with tau = 0; below idle speed likewise.
        """
        omega, tau = np.broadcast_arrays(np.asarray(omega_e_rad_s, dtype=float),
                                         np.asarray(tau_e_nm, dtype=float))
        return (tau >= 0.0) & (tau <= self.max_torque_nm(omega))


class ElectricMachine:
    """An electric machine (MG1 generator or MG2 motor) with its inverter.

    Torque limits are analytic from the parameter file: ``min(max_torque_nm,
    max_power_w / |omega|)`` for |omega| <= ``max_speed_rpm`` (Prius-class sizes: MG1
    about 42 kW, MG2 60 kW / 207 Nm). The loss shape is the fitted ADVISOR map scaled with
    s_t = ``map_torque_scale`` and s_w = ``map_speed_scale``.

    Args:
        params: the generator or motor section of the parameter file.
        fit: the unscaled loss fit of the corresponding map.
        name: ``'generator'`` or ``'motor'`` (for messages).
    """

    def __init__(self, params: MachineParams, fit: MachineLossFit, name: str = '') -> None:
        self.params = params
        self.fit = fit
        self.name = name
        self.torque_scale = params.map_torque_scale
        self.speed_scale = params.map_speed_scale
        self.max_speed_rad_s = params.max_speed_rad_s
        self.base_speed_rad_s = params.base_speed_rad_s
        self._at_rest_w: float | None = None   # electric_power_scalar_w at tau = omega = 0

    def loss_w(self, tau_nm: npt.ArrayLike, omega_rad_s: npt.ArrayLike) -> FloatArray:
        """Power loss P_loss(tau, omega) of eq. (35) in W (motor + inverter).

        P_loss = s_t s_w P_loss0(tau / s_t, omega / s_w): the efficiency of the map is
        preserved at the scaled points. Motor sign convention (tau * omega > 0 motoring).
        Defined, finite and >= 0 in all four quadrants, including omega = 0 (pure copper
        loss) and tau = 0 (no-load loss); 0 at tau = omega = 0.
        """
        return self.torque_scale * self.speed_scale * self.fit.loss_w(
            np.asarray(tau_nm, dtype=float) / self.torque_scale,
            np.asarray(omega_rad_s, dtype=float) / self.speed_scale)

    def loss_at_speed_w(self, tau_nm: npt.ArrayLike, omega_rad_s: float) -> FloatArray:
        """:meth:`loss_w` for an array of torques at one speed."""
        return self.torque_scale * self.speed_scale * self.fit.loss_at_speed_w(
            np.asarray(tau_nm, dtype=float) / self.torque_scale,
            float(omega_rad_s) / self.speed_scale)

    def loss_grid_w(self, tau_nm: npt.ArrayLike, omega_rad_s: npt.ArrayLike) -> FloatArray:
        """:meth:`loss_w` on the grid of two 1-D arrays, shape (len(tau), len(omega))."""
        return self.torque_scale * self.speed_scale * self.fit.loss_grid_w(
            np.asarray(tau_nm, dtype=float) / self.torque_scale,
            np.asarray(omega_rad_s, dtype=float) / self.speed_scale)

    def electric_power_scalar_w(self, tau_nm: float, omega_rad_s: float) -> float:
        """:meth:`electric_power_w` at one point with Python floats (the plant's rhs). At
        tau = omega = 0 (MG1 outside power-split, a machine at rest without torque) the
        value is the one the formula gives there, computed once."""
        ts, ss = self.torque_scale, self.speed_scale
        if tau_nm == 0.0 and omega_rad_s == 0.0:
            if self._at_rest_w is None:
                self._at_rest_w = 0.0 * 0.0 + ts * ss * self.fit.loss_scalar_w(0.0 / ts,
                                                                                0.0 / ss)
            return self._at_rest_w
        return tau_nm * omega_rad_s + ts * ss * self.fit.loss_scalar_w(tau_nm / ts,
                                                                        omega_rad_s / ss)

    def electric_power_w(self, tau_nm: npt.ArrayLike, omega_rad_s: npt.ArrayLike) -> FloatArray:
        """Electric power drawn, tau omega + P_loss(tau, omega) in W (a term of eq. (35))."""
        tau = np.asarray(tau_nm, dtype=float)
        omega = np.asarray(omega_rad_s, dtype=float)
        return tau * omega + self.loss_w(tau, omega)

    def max_torque_nm(self, omega_rad_s: npt.ArrayLike) -> FloatArray:
        """Upper torque limit in Nm: min(max_torque, max_power / |omega|), 0 above max speed."""
        w = np.abs(np.asarray(omega_rad_s, dtype=float))
        return np.where(self.speed_ok(w), self.params.max_torque_at(w), 0.0)

    def min_torque_nm(self, omega_rad_s: npt.ArrayLike) -> FloatArray:
        """Lower torque limit in Nm: -max_torque_nm(omega) (regeneration mirrors motoring)."""
        return -self.max_torque_nm(omega_rad_s)

    def speed_ok(self, omega_rad_s: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Mask of the speeds |omega| <= max speed."""
        limit = self.max_speed_rad_s * (1.0 + _SPEED_TOL)
        return np.abs(np.asarray(omega_rad_s, dtype=float)) <= limit

    def torque_ok(self, tau_nm: npt.ArrayLike,
                  omega_rad_s: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Mask of the points inside the speed range and the torque limits."""
        tau, omega = np.broadcast_arrays(np.asarray(tau_nm, dtype=float),
                                         np.asarray(omega_rad_s, dtype=float))
        limit = self.max_torque_nm(omega)
        return self.speed_ok(omega) & (np.abs(tau) <= limit)


@dataclass(frozen=True)
class Components:
    """The three power devices of the vehicle."""

    engine: Engine
    generator: ElectricMachine
    motor: ElectricMachine
    fits: ComponentFits


def load_components(params: VehicleParams, fits_path: str | Path | None = None) -> Components:
    """Build the engine, MG1 and MG2 models of a parameter set.

    Args:
        params: the vehicle parameters.
        fits_path: the fits file; ``None`` for ``params.resolve(params.fits_file)``.

    Raises:
        FitDataError: the fits file is missing or invalid, or its engine torque curve goes
            below zero between idle and maximum speed of this vehicle
            (:func:`hev_sim_node.model.vehicle_check.check_components`).
    """
    from .vehicle_check import check_components   # imports this module

    path = Path(fits_path) if fits_path is not None else params.resolve(params.fits_file)
    fits = load_component_fits(path)
    components = Components(engine=Engine(params.engine, fits.engine),
                            generator=ElectricMachine(params.generator, fits.generator,
                                                      'generator'),
                            motor=ElectricMachine(params.motor, fits.motor, 'motor'),
                            fits=fits)
    check_components(components)
    return components
