"""Fit analytic expressions to the component maps (console script ``fit_component_maps``).

The paper (section 4.1) fits "a polynomial expression" to the engine's fuel map and derives
the machine losses "analytically from the corresponding map data". This script does that for
the public ADVISOR maps of the 1st-generation Prius in ``shared/data/components`` (read, never
copied) and writes the project's own coefficients to ``data/component_fits.json``:

* engine fuel rate m_f0(omega, tau) in g/s (1NZ-FXE, FC_PRIUS_JPN): a 2-D polynomial, degree
  ``ENGINE_SPEED_DEGREE`` in speed and ``ENGINE_TORQUE_DEGREE`` in torque, of variables
  normalised to [-1, 1], fitted by least squares with weights 1/m_f (so it minimises the
  relative error), on the map points with ``within_max_torque=yes``;
* engine wide-open-throttle torque vs speed: a polynomial of degree ``WOT_DEGREE``;
* MG1 and MG2 loss P_loss0(tau, omega) in W, from the efficiency maps (motor + inverter):
  motoring loss = P_mech (1/eta - 1), generating loss = |P_mech| (1 - eta), with each file's
  torque sign converted to the motor convention (tau omega > 0 = motoring; the MG1 file uses
  ADVISOR's generator convention, torque > 0 = generating). The form is

      P_loss0 = sum a_ij t^i w^j  +  sign(tau omega) * sum b_ij t^i w^j  (i, j >= 1)

  with t = |tau| / T_map, w = |omega| / omega_map: a part even in both torque and speed
  (no constant, so zero loss at rest) and a part that flips with the power direction and
  vanishes on the axes (continuous across quadrants). Least squares weighted by
  1/sqrt(loss), a compromise between absolute and relative error. Map points used: inside
  the torque envelope of the max-torque file, excluding the placeholder/extrapolated speed
  rows named in the file headers and the zero-torque rows (no mechanical power, so no loss
  can be derived from an efficiency).

Errors are measured by evaluating the written coefficients through
:mod:`hev_sim_node.model.components` (the same code the model uses) and stored in the JSON.
"""

from __future__ import annotations

import argparse
import csv
import datetime as _dt
import hashlib
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
import numpy.typing as npt

from .components import (FITS_SCHEMA, FITS_SCHEMA_VERSION, ComponentFits,
                         component_fits_from_dict, default_fits_path)
from ..errors import FitDataError
from .params import RPM_TO_RAD_S
from .reference_data import find_shared_data

__all__ = [
    'ENGINE_SPEED_DEGREE',
    'ENGINE_TORQUE_DEGREE',
    'WOT_DEGREE',
    'LOSS_SYMMETRIC_DEGREE',
    'LOSS_POWER_SIGN_DEGREE',
    'FUEL_MAP_FILE',
    'WOT_FILE',
    'MachineSpec',
    'MACHINES',
    'FuelMap',
    'LossPoints',
    'components_dir',
    'read_table',
    'read_fuel_map',
    'read_torque_curve',
    'machine_loss_points',
    'fit_engine_fuel',
    'fit_engine_max_torque',
    'fit_machine_loss',
    'fit_all',
    'evaluate_fits',
    'format_errors',
    'dumps_fits',
    'write_fits',
    'main',
]

FloatArray = npt.NDArray[np.float64]

ENGINE_SPEED_DEGREE = 3
ENGINE_TORQUE_DEGREE = 2
WOT_DEGREE = 4
LOSS_SYMMETRIC_DEGREE = 3
"""Total degree of the even part (terms t^i w^j, 1 <= i + j <= 3)."""
LOSS_POWER_SIGN_DEGREE = 6
"""Total degree of the sign part (terms t^i w^j, i, j >= 1, i + j <= 6)."""
LOSS_WEIGHT_POWER = 0.5
"""Least-squares weights loss**-LOSS_WEIGHT_POWER."""

FUEL_MAP_FILE = 'engine_prius_jpn_1nzfxe_fuel_map.csv'
WOT_FILE = 'engine_prius_jpn_1nzfxe_max_torque.csv'


@dataclass(frozen=True)
class MachineSpec:
    """Where a machine's maps are and how to read them.

    Attributes:
        name: section of the JSON (``'generator'`` or ``'motor'``).
        efficiency_file: efficiency map CSV (speed_rpm, torque_Nm, efficiency).
        max_torque_file: max-torque CSV (speed_rpm, max_torque_Nm).
        file_torque_sign: +1 if the file's torque follows the motor convention
            (torque * speed > 0 = motoring), -1 if it follows ADVISOR's generator
            convention (torque > 0 = generating).
        excluded_speeds_rpm: |speed| rows not used (placeholders / extrapolated).
        sign_note: the file header's statement of the torque sign.
        exclusion_note: the file header's statement about the excluded rows.
    """

    name: str
    efficiency_file: str
    max_torque_file: str
    file_torque_sign: int
    excluded_speeds_rpm: tuple[float, ...]
    sign_note: str
    exclusion_note: str


MACHINES: tuple[MachineSpec, ...] = (
    MachineSpec(
        name='generator',
        efficiency_file='mg1_prius_jpn_efficiency_map.csv',
        max_torque_file='mg1_prius_jpn_max_torque.csv',
        file_torque_sign=-1,
        excluded_speeds_rpm=(0.0, 5500.0),
        sign_note=("file header: 'torque sign: >0 = input torque (generating) per ADVISOR "
                   "convention'; negated on reading to the motor convention"),
        exclusion_note=("file header: 'UQM test 500-4000 rpm ... 0 and +-5500 rpm copied from "
                        "neighbours': the 0 rpm and +-5500 rpm rows are not used"),
    ),
    MachineSpec(
        name='motor',
        efficiency_file='mg2_prius_jpn_efficiency_map.csv',
        max_torque_file='mg2_prius_jpn_max_torque.csv',
        file_torque_sign=1,
        excluded_speeds_rpm=(0.0, 6000.0),
        sign_note="file header: 'negative torque = generating' (motor convention); used as is",
        exclusion_note=("file header: '0-rpm row and 6000-rpm row are placeholders/"
                        "extrapolated': not used"),
    ),
)


# --------------------------------------------------------------------------- reading


def components_dir(data_dir: str | Path) -> Path:
    """The ``components`` folder of a shared-data folder (or the folder itself)."""
    d = Path(data_dir)
    return d / 'components' if (d / 'components').is_dir() else d


def read_table(path: str | Path, columns: Sequence[str]) -> dict[str, list[str]]:
    """Read a CSV that starts with ``#`` comment lines, then a header row.

    Returns:
        the requested columns as lists of strings.

    Raises:
        FitDataError: unreadable file, missing column, or no data row.
    """
    file = Path(path)
    try:
        with file.open(encoding='utf-8', newline='') as fh:
            rows = list(csv.DictReader(line for line in fh if not line.startswith('#')))
    except OSError as exc:
        raise FitDataError(f'{file}: cannot read the map ({exc.strerror}); '
                           'check --data-dir') from exc
    if not rows:
        raise FitDataError(f'{file}: no data rows after the header')
    missing = [c for c in columns if c not in rows[0]]
    if missing:
        raise FitDataError(f'{file}: missing column {missing[0]!r} (have {sorted(rows[0])})')
    return {c: [row[c] for row in rows] for c in columns}


def _floats(path: Path, name: str, values: Iterable[str]) -> FloatArray:
    out = []
    for k, v in enumerate(values):
        try:
            x = float(v)
        except (TypeError, ValueError):
            raise FitDataError(f'{path}: column {name!r}, data row {k + 1}: {v!r} is not a '
                               'number') from None
        if not math.isfinite(x):
            raise FitDataError(f'{path}: column {name!r}, data row {k + 1}: {v!r} is not finite')
        out.append(x)
    return np.asarray(out, dtype=float)


@dataclass(frozen=True)
class FuelMap:
    """The engine fuel map in long format (speeds in rad/s)."""

    omega_rad_s: FloatArray
    tau_nm: FloatArray
    fuel_g_s: FloatArray
    within_max_torque: npt.NDArray[np.bool_]


def read_fuel_map(path: str | Path) -> FuelMap:
    """Read the engine fuel map CSV (speed_rpm, torque_Nm, fuel_g_per_s, within_max_torque)."""
    file = Path(path)
    cols = read_table(file, ('speed_rpm', 'torque_Nm', 'fuel_g_per_s', 'within_max_torque'))
    flags = [v.strip().lower() for v in cols['within_max_torque']]
    bad = [v for v in flags if v not in ('yes', 'no')]
    if bad:
        raise FitDataError(f'{file}: column within_max_torque must be yes/no, got {bad[0]!r}')
    return FuelMap(omega_rad_s=_floats(file, 'speed_rpm', cols['speed_rpm']) * RPM_TO_RAD_S,
                   tau_nm=_floats(file, 'torque_Nm', cols['torque_Nm']),
                   fuel_g_s=_floats(file, 'fuel_g_per_s', cols['fuel_g_per_s']),
                   within_max_torque=np.asarray([v == 'yes' for v in flags]))


def read_torque_curve(path: str | Path) -> tuple[FloatArray, FloatArray]:
    """Read a max-torque CSV (speed_rpm, max_torque_Nm); returns (omega rad/s, torque Nm)."""
    file = Path(path)
    cols = read_table(file, ('speed_rpm', 'max_torque_Nm'))
    return (_floats(file, 'speed_rpm', cols['speed_rpm']) * RPM_TO_RAD_S,
            _floats(file, 'max_torque_Nm', cols['max_torque_Nm']))


@dataclass(frozen=True)
class LossPoints:
    """Loss data of a machine map, motor convention.

    Attributes:
        tau_nm, omega_rad_s: operating points used (torque in the motor convention).
        loss_w: loss derived from the efficiency.
        n_rows: rows in the efficiency file.
        n_excluded_speed_rows: rows dropped as placeholder/extrapolated speeds.
        n_zero_torque: rows dropped because tau = 0 (no power, no loss derivable).
        n_outside_envelope: rows dropped above the max-torque curve.
        envelope_max_torque_nm, envelope_max_power_w: the max-torque file as T_max and the
            highest tau * omega on it.
        torque_domain_nm: largest |tau| of the map.
        speed_domain_rad_s: (lowest, highest) |omega| of the points used.
    """

    tau_nm: FloatArray
    omega_rad_s: FloatArray
    loss_w: FloatArray
    n_rows: int
    n_excluded_speed_rows: int
    n_zero_torque: int
    n_outside_envelope: int
    envelope_max_torque_nm: float
    envelope_max_power_w: float
    torque_domain_nm: float
    speed_domain_rad_s: tuple[float, float]


def machine_loss_points(data_dir: str | Path, spec: MachineSpec) -> LossPoints:
    """Derive loss points from a machine's efficiency map (see the module docstring)."""
    comp = components_dir(data_dir)
    file = comp / spec.efficiency_file
    cols = read_table(file, ('speed_rpm', 'torque_Nm', 'efficiency'))
    rpm = _floats(file, 'speed_rpm', cols['speed_rpm'])
    tau_file = _floats(file, 'torque_Nm', cols['torque_Nm'])
    eta = _floats(file, 'efficiency', cols['efficiency'])
    if np.any((eta <= 0) | (eta > 1)):
        k = int(np.argmax((eta <= 0) | (eta > 1)))
        raise FitDataError(f'{file}: efficiency {eta[k]} at row {k + 1} is outside (0, 1]')
    env_w, env_t = read_torque_curve(comp / spec.max_torque_file)
    env_abs_w = np.abs(env_w)
    order = np.argsort(env_abs_w)
    envelope = np.interp(np.abs(rpm) * RPM_TO_RAD_S, env_abs_w[order], env_t[order])

    excluded = np.isin(np.abs(rpm), np.asarray(spec.excluded_speeds_rpm))
    zero = tau_file == 0.0
    outside = np.abs(tau_file) > envelope * (1.0 + 1e-9)
    keep = ~excluded & ~zero & ~outside
    tau = spec.file_torque_sign * tau_file[keep]
    omega = rpm[keep] * RPM_TO_RAD_S
    p_mech = tau * omega
    loss = np.where(p_mech > 0, p_mech * (1.0 / eta[keep] - 1.0),   # motoring
                    -p_mech * (1.0 - eta[keep]))                   # generating
    if loss.size < 10:
        raise FitDataError(f'{file}: only {loss.size} usable map points inside the envelope')
    return LossPoints(
        tau_nm=tau, omega_rad_s=omega, loss_w=loss, n_rows=int(rpm.size),
        n_excluded_speed_rows=int(excluded.sum()),
        n_zero_torque=int((zero & ~excluded).sum()),
        n_outside_envelope=int((outside & ~excluded & ~zero).sum()),
        envelope_max_torque_nm=float(env_t.max()),
        envelope_max_power_w=float(np.max(env_t * env_abs_w)),
        torque_domain_nm=float(np.abs(tau_file).max()),
        speed_domain_rad_s=(float(np.abs(omega).min()), float(np.abs(omega).max())),
    )


# --------------------------------------------------------------------------- fitting


def _lstsq(columns: Sequence[FloatArray], y: FloatArray, weights: FloatArray) -> FloatArray:
    a = np.column_stack(columns)
    coef, *_ = np.linalg.lstsq(a * weights[:, None], y * weights, rcond=None)
    return np.asarray(coef, dtype=np.float64)


def _centred_axis(values: FloatArray) -> dict[str, float]:
    lo, hi = float(values.min()), float(values.max())
    return {'offset': 0.5 * (lo + hi), 'scale': 0.5 * (hi - lo)}


def _rel_path(name: str) -> str:
    return f'components/{name}'


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def fit_engine_fuel(fuel_map: FuelMap, speed_degree: int = ENGINE_SPEED_DEGREE,
                    torque_degree: int = ENGINE_TORQUE_DEGREE) -> dict[str, Any]:
    """Fit m_f0(omega, tau) in g/s to the points within the max-torque curve.

    Returns:
        the ``engine.fuel_rate`` section of the JSON (without errors).
    """
    sel = fuel_map.within_max_torque
    w, t, y = fuel_map.omega_rad_s[sel], fuel_map.tau_nm[sel], fuel_map.fuel_g_s[sel]
    if y.size < (speed_degree + 1) * (torque_degree + 1) or np.any(y <= 0):
        raise FitDataError('fuel map: too few points within the torque curve, or a '
                           'non-positive fuel rate')
    sa, ta = _centred_axis(w), _centred_axis(t)
    x1, x2 = (w - sa['offset']) / sa['scale'], (t - ta['offset']) / ta['scale']
    exps = [(i, j) for i in range(speed_degree + 1) for j in range(torque_degree + 1)]
    coef = _lstsq([x1 ** i * x2 ** j for i, j in exps], y, 1.0 / y)
    return {
        'quantity': 'fuel rate m_f0 in g/s of the unscaled map',
        'form': 'sum_k c_k x^i_k y^j_k, x = (omega_rad_s - offset)/scale, '
                'y = (tau_nm - offset)/scale',
        'speed_axis': {'unit': 'rad/s', **sa},
        'torque_axis': {'unit': 'Nm', **ta},
        'exponents': [list(e) for e in exps],
        'coefficients': [float(c) for c in coef],
        'weights': '1 / m_f (least squares of the relative error)',
        'domain': {'omega_rad_s': [float(w.min()), float(w.max())],
                   'speed_rpm': [float(w.min() / RPM_TO_RAD_S), float(w.max() / RPM_TO_RAD_S)],
                   'tau_nm': [float(t.min()), float(t.max())]},
        'evaluation': 'speed clamped to domain.omega_rad_s, torque to >= 0, result to >= 0',
        'points_used': int(y.size),
        'excluded': (f'{int((~sel).sum())} rows with within_max_torque=no (above fc_max_trq, '
                     'extrapolated)'),
    }


def fit_engine_max_torque(omega_rad_s: FloatArray, tau_nm: FloatArray,
                          degree: int = WOT_DEGREE) -> dict[str, Any]:
    """Fit the wide-open-throttle torque in Nm vs speed (least squares).

    Returns:
        the ``engine.max_torque`` section of the JSON (without errors).
    """
    if omega_rad_s.size <= degree:
        raise FitDataError(f'torque curve: {omega_rad_s.size} points for degree {degree}')
    sa = _centred_axis(omega_rad_s)
    x = (omega_rad_s - sa['offset']) / sa['scale']
    coef = _lstsq([x ** i for i in range(degree + 1)], tau_nm, np.ones_like(x))
    return {
        'quantity': 'wide-open-throttle torque in Nm of the unscaled map',
        'form': 'sum_i c_i x^i, x = (omega_rad_s - offset)/scale (exponents [i, 0])',
        'speed_axis': {'unit': 'rad/s', **sa},
        'exponents': [[i, 0] for i in range(degree + 1)],
        'coefficients': [float(c) for c in coef],
        'domain': {'omega_rad_s': [float(omega_rad_s.min()), float(omega_rad_s.max())],
                   'speed_rpm': [float(omega_rad_s.min() / RPM_TO_RAD_S),
                                 float(omega_rad_s.max() / RPM_TO_RAD_S)]},
        'evaluation': 'speed clamped to domain.omega_rad_s (held flat below the lowest '
                      'map speed), result >= 0',
        'points_used': int(omega_rad_s.size),
    }


def _loss_exponents(sym_degree: int, sign_degree: int) -> tuple[list[tuple[int, int]],
                                                                 list[tuple[int, int]]]:
    sym = [(i, n - i) for n in range(1, sym_degree + 1) for i in range(n + 1)]
    sign = [(i, n - i) for n in range(2, sign_degree + 1) for i in range(1, n)]
    return sym, sign


def fit_machine_loss(points: LossPoints, spec: MachineSpec,
                     symmetric_degree: int = LOSS_SYMMETRIC_DEGREE,
                     power_sign_degree: int = LOSS_POWER_SIGN_DEGREE,
                     weight_power: float = LOSS_WEIGHT_POWER,
                     data_dir: str | Path | None = None) -> dict[str, Any]:
    """Fit P_loss0(tau, omega) in W (motor convention) to a machine's loss points.

    Returns:
        the ``<machine>.loss`` section of the JSON (without errors).
    """
    t_scale = points.torque_domain_nm
    w_scale = points.speed_domain_rad_s[1]
    t = np.abs(points.tau_nm) / t_scale
    w = np.abs(points.omega_rad_s) / w_scale
    s = np.sign(points.tau_nm * points.omega_rad_s)
    sym, sign = _loss_exponents(symmetric_degree, power_sign_degree)
    cols = [t ** i * w ** j for i, j in sym] + [s * t ** i * w ** j for i, j in sign]
    coef = _lstsq(cols, points.loss_w, points.loss_w ** -weight_power)
    n_sym = len(sym)
    section: dict[str, Any] = {
        'quantity': 'power loss P_loss0 in W of the unscaled map (motor + inverter), motor '
                    'sign convention: tau*omega > 0 is motoring',
        'form': 'sum symmetric.c_k t^i w^j + sign(tau*omega) * sum power_sign.c_k t^i w^j; '
                't = |tau_nm|/torque_axis.scale, w = min(|omega_rad_s|, '
                'domain.abs_omega_rad_s[1])/speed_axis.scale; above the envelope '
                'min(max_torque_nm, max_power_w/|omega|) the loss on the envelope times '
                '(|tau|/tau_envelope)^2',
        'torque_axis': {'unit': 'Nm', 'scale': t_scale},
        'speed_axis': {'unit': 'rad/s', 'scale': w_scale},
        'symmetric': {'exponents': [list(e) for e in sym],
                      'coefficients': [float(c) for c in coef[:n_sym]]},
        'power_sign': {'exponents': [list(e) for e in sign],
                       'coefficients': [float(c) for c in coef[n_sym:]]},
        'envelope': {'max_torque_nm': points.envelope_max_torque_nm,
                     'max_power_w': points.envelope_max_power_w,
                     'source': f'{_rel_path(spec.max_torque_file)}: highest torque and '
                               'highest torque*speed'},
        'domain': {'abs_omega_rad_s': [0.0, w_scale],
                   'abs_speed_rpm': [0.0, w_scale / RPM_TO_RAD_S],
                   'abs_tau_nm': [0.0, t_scale],
                   'fitted_abs_omega_rad_s': list(points.speed_domain_rad_s),
                   'note': 'speeds below the lowest fitted speed (the 0 rpm row is a '
                           'placeholder) are an extrapolation of the polynomial'},
        'loss_from_efficiency': 'motoring: P_mech (1/eta - 1); generating: |P_mech| (1 - eta)',
        'source_torque_sign': spec.sign_note,
        'weights': f'loss^-{weight_power} (between absolute and relative least squares)',
        'points_used': int(points.loss_w.size),
        'excluded': [
            f'{points.n_excluded_speed_rows} rows at |speed| in '
            f'{list(spec.excluded_speeds_rpm)} rpm; {spec.exclusion_note}',
            f'{points.n_zero_torque} rows at torque 0 (no mechanical power: the loss cannot '
            'be derived from an efficiency)',
            f'{points.n_outside_envelope} rows above the max-torque curve '
            f'({_rel_path(spec.max_torque_file)}, interpolated linearly in speed)',
        ],
    }
    return section


def fit_all(data_dir: str | Path, fit_date: str | None = None) -> dict[str, Any]:
    """Fit every map and return the complete JSON document, errors included.

    Args:
        data_dir: the shared-data folder (holding ``components/``) or the components folder.
        fit_date: ISO date to record; today when ``None``.
    """
    comp = components_dir(data_dir)
    fuel_map = read_fuel_map(comp / FUEL_MAP_FILE)
    wot_w, wot_t = read_torque_curve(comp / WOT_FILE)
    engine_fuel = fit_engine_fuel(fuel_map)
    engine_fuel['source_file'] = _rel_path(FUEL_MAP_FILE)
    engine_fuel['source_sha256'] = _sha256(comp / FUEL_MAP_FILE)
    engine_wot = fit_engine_max_torque(wot_w, wot_t)
    engine_wot['source_file'] = _rel_path(WOT_FILE)
    engine_wot['source_sha256'] = _sha256(comp / WOT_FILE)
    doc: dict[str, Any] = {
        'schema': FITS_SCHEMA,
        'schema_version': FITS_SCHEMA_VERSION,
        'description': 'Analytic fits of the ADVISOR 2003 1st-generation Prius component maps '
                       '(FC_PRIUS_JPN, GC_PRIUS_JPN, MC_PRIUS_JPN) on their own, unscaled axes. '
                       'Coefficients are the project\'s own; the maps are read from '
                       'shared/data (ADVISOR licence) and not included. Scaled to the vehicle '
                       'by hev_sim_node.model.components with the factors of the parameter file.',
        'generated_by': 'hev_sim_node.model.fitting (console script fit_component_maps)',
        'fit_date': fit_date or _dt.date.today().isoformat(),
        'units': 'speeds rad/s, torques Nm, fuel g/s, power W',
        'engine': {'fuel_rate': engine_fuel, 'max_torque': engine_wot},
    }
    for spec in MACHINES:
        pts = machine_loss_points(comp, spec)
        sec = fit_machine_loss(pts, spec)
        sec['source_files'] = {
            'efficiency_map': _rel_path(spec.efficiency_file),
            'max_torque': _rel_path(spec.max_torque_file)}
        sec['source_sha256'] = {
            'efficiency_map': _sha256(comp / spec.efficiency_file),
            'max_torque': _sha256(comp / spec.max_torque_file)}
        doc[spec.name] = {'loss': sec}
    errors = evaluate_fits(component_fits_from_dict(doc), comp)
    doc['engine']['fuel_rate']['errors'] = errors['engine_fuel_rate']
    doc['engine']['max_torque']['errors'] = errors['engine_max_torque']
    for spec in MACHINES:
        doc[spec.name]['loss']['errors'] = errors[f'{spec.name}_loss']
    doc['acceptance'] = {
        'engine_fuel_rate': 'rms_relative_error <= 0.05 over the map points within the '
                            'max-torque curve',
        'machine_loss': 'rms_relative_error <= 0.10 and rms_error_over_mean_loss <= 0.10 '
                        'over the map points used (inside the torque envelope)',
    }
    return doc


# --------------------------------------------------------------------------- errors


def _rms(x: FloatArray) -> float:
    return float(np.sqrt(np.mean(x * x)))


def evaluate_fits(fits: ComponentFits, data_dir: str | Path) -> dict[str, dict[str, float]]:
    """Errors of (possibly shipped) fits against the maps, evaluated as the model does.

    Returns:
        by section ``engine_fuel_rate``, ``engine_max_torque``, ``generator_loss``,
        ``motor_loss``: a mapping of error names (``rms_relative_error``, ...) to values.
    """
    comp = components_dir(data_dir)
    fm = read_fuel_map(comp / FUEL_MAP_FILE)
    sel = fm.within_max_torque
    y = fm.fuel_g_s[sel]
    rel = fits.engine.fuel_rate_g_s(fm.omega_rad_s[sel], fm.tau_nm[sel]) / y - 1.0
    out: dict[str, dict[str, float]] = {
        'engine_fuel_rate': {'rms_relative_error': _rms(rel),
                             'max_relative_error': float(np.abs(rel).max()),
                             'n_points': float(y.size)}}
    w, t = read_torque_curve(comp / WOT_FILE)
    err = fits.engine.max_torque_nm(w) - t
    lo, hi = fits.engine.wot_speed_domain_rad_s
    dense = fits.engine.max_torque_nm(np.linspace(lo, hi, 2001))
    out['engine_max_torque'] = {'rms_error_nm': _rms(err),
                                'max_abs_error_nm': float(np.abs(err).max()),
                                'rms_relative_error': _rms(err / t),
                                'fit_peak_nm': float(dense.max()),
                                'map_peak_nm': float(t.max()),
                                'n_points': float(t.size)}
    for spec in MACHINES:
        fit = getattr(fits, spec.name)
        pts = machine_loss_points(comp, spec)
        e = fit.loss_w(pts.tau_nm, pts.omega_rad_s) - pts.loss_w
        out[f'{spec.name}_loss'] = {
            'rms_relative_error': _rms(e / pts.loss_w),
            'rms_error_over_mean_loss': _rms(e) / float(np.mean(pts.loss_w)),
            'max_relative_error': float(np.abs(e / pts.loss_w).max()),
            'rms_error_w': _rms(e),
            'mean_loss_w': float(np.mean(pts.loss_w)),
            'n_points': float(pts.loss_w.size)}
    return out


def format_errors(errors: dict[str, dict[str, float]]) -> str:
    """A readable multi-line summary of :func:`evaluate_fits` output."""
    lines = []
    for section, vals in errors.items():
        parts = ', '.join(f'{k} = {int(v)}' if k == 'n_points' else f'{k} = {v:.5g}'
                          for k, v in vals.items())
        lines.append(f'{section}: {parts}')
    return '\n'.join(lines)


def _is_flat(value: Any) -> bool:
    """A list of numbers, or of lists of numbers: written on one line."""
    def scalar(v: Any) -> bool:
        return isinstance(v, (int, float, str)) and not isinstance(v, bool)
    return isinstance(value, list) and all(
        scalar(v) or (isinstance(v, list) and all(scalar(u) for u in v)) for v in value)


def dumps_fits(value: Any, indent: int = 0) -> str:
    """JSON text with 2-space indent and number lists kept on one line."""
    pad, inner = '  ' * indent, '  ' * (indent + 1)
    if isinstance(value, dict):
        if not value:
            return '{}'
        items = [f'{inner}{json.dumps(str(k))}: {dumps_fits(v, indent + 1)}'
                 for k, v in value.items()]
        return '{\n' + ',\n'.join(items) + '\n' + pad + '}'
    if isinstance(value, list) and not _is_flat(value):
        items = [f'{inner}{dumps_fits(v, indent + 1)}' for v in value]
        return '[\n' + ',\n'.join(items) + '\n' + pad + ']'
    return json.dumps(value, allow_nan=False)


def write_fits(doc: dict[str, Any], path: str | Path) -> Path:
    """Write the JSON document (UTF-8, trailing newline); returns the path."""
    file = Path(path)
    file.parent.mkdir(parents=True, exist_ok=True)
    file.write_text(dumps_fits(doc) + '\n', encoding='utf-8')
    return file


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``fit_component_maps``: fit the maps, print the errors, write JSON."""
    parser = argparse.ArgumentParser(
        prog='fit_component_maps',
        description='Fit analytic expressions to the engine, MG1 and MG2 maps of '
                    'shared/data/components and write the coefficients as JSON.')
    parser.add_argument('--data-dir', type=Path, default=None,
                        help='shared data folder holding components/ (default: found by '
                             'hev_sim_node.model.reference_data.find_shared_data)')
    parser.add_argument('--out', type=Path, default=None,
                        help=f'output JSON (default: {default_fits_path()})')
    parser.add_argument('--fit-date', default=None,
                        help='ISO date to record in the file (default: today)')
    args = parser.parse_args(argv)
    try:
        data_dir = args.data_dir if args.data_dir is not None else find_shared_data()
        if data_dir is None:  # pragma: no cover - find_shared_data(required=True) raises
            raise FileNotFoundError('shared data not found; pass --data-dir')
        doc = fit_all(data_dir, fit_date=args.fit_date)
    except (FitDataError, FileNotFoundError) as exc:
        print(f'fit_component_maps: {exc}', file=sys.stderr)
        return 1
    out = write_fits(doc, args.out if args.out is not None else default_fits_path())
    errors = {'engine_fuel_rate': doc['engine']['fuel_rate']['errors'],
              'engine_max_torque': doc['engine']['max_torque']['errors'],
              **{f'{s.name}_loss': doc[s.name]['loss']['errors'] for s in MACHINES}}
    print(format_errors(errors))
    print(f'wrote {out}')
    return 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
