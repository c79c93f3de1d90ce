"""Battery of eqs. (34)-(37): open-circuit voltage U_o behind an internal resistance R_b.

Sign convention: the battery power P_b is positive when the battery discharges (it powers
the machines) and negative when it is charged; SoC falls when P_b > 0.

* eq. (34): P_b = U_o I_b - I_b^2 R_b, so I_b = (U_o - sqrt(U_o^2 - 4 R_b P_b)) / (2 R_b);
  a real current exists only for P_b <= U_o^2 / (4 R_b), the most the battery can deliver.
* eq. (35): P_b = tau_m omega_m + tau_g omega_g + P_m^loss + P_g^loss
  (:func:`battery_power_w`).
* eq. (36): m_e = -U_o Q_b dSoC/dt, the electric power (W) of the cost (33).
* eq. (37): dSoC/dt = (-U_o + sqrt(U_o^2 - 4 R_b P_b)) / (2 Q_b R_b) = -I_b / Q_b.

Models (``BatteryParams.model``):

* ``'constant'`` (the paper's): U_o = ``open_circuit_voltage_v``, R_b =
  ``internal_resistance_ohm``.
* ``'soc_table'``: per-module OCV and discharge/charge resistance vs SoC from the CSV named
  by ``soc_table_file`` (columns ``soc, voc_V_per_module, r_discharge_ohm_per_module,
  r_charge_ohm_per_module``), times ``modules_in_series``, interpolated linearly in SoC
  (held at the end values outside the table). The charge resistance applies when P_b < 0.
  Eq. (37) is then evaluated with U_o(SoC) and R_b(SoC, P_b) frozen over a step.

Q_b is ``capacity_ah * 3600`` coulombs in both models.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import numpy.typing as npt

from .components import ElectricMachine
from ..errors import BatteryPowerError, FitDataError, ParameterError
from .params import BatteryParams, VehicleParams

__all__ = ['Battery', 'battery_power_w', 'SOC_TABLE_COLUMNS']

FloatArray = npt.NDArray[np.float64]

SOC_TABLE_COLUMNS = ('soc', 'voc_V_per_module', 'r_discharge_ohm_per_module',
                     'r_charge_ohm_per_module')


def battery_power_w(tau_m_nm: npt.ArrayLike, omega_m_rad_s: npt.ArrayLike,
                    tau_g_nm: npt.ArrayLike, omega_g_rad_s: npt.ArrayLike,
                    motor: ElectricMachine, generator: ElectricMachine) -> FloatArray:
    """Battery power P_b in W drawn by MG2 and MG1, eq. (35).

    P_b = tau_m omega_m + tau_g omega_g + P_m^loss(tau_m, omega_m) + P_g^loss(tau_g, omega_g)
    (motor sign convention: positive = discharging). Arguments broadcast.
    """
    return (motor.electric_power_w(tau_m_nm, omega_m_rad_s)       # eq. (35)
            + generator.electric_power_w(tau_g_nm, omega_g_rad_s))


def battery_power_scalar_w(tau_m_nm: float, omega_m_rad_s: float, tau_g_nm: float,
                           omega_g_rad_s: float, motor: ElectricMachine,
                           generator: ElectricMachine) -> float:
    """:func:`battery_power_w` at one operating point with Python floats, eq. (35)."""
    return (motor.electric_power_scalar_w(tau_m_nm, omega_m_rad_s)
            + generator.electric_power_scalar_w(tau_g_nm, omega_g_rad_s))


class Battery:
    """Battery of eqs. (34)-(37), vectorised over numpy arrays.

    Args:
        params: the battery section of the parameter file.
        base_dir: folder against which a relative ``soc_table_file`` is resolved (usually
            the parameter file's folder); ignored by the ``'constant'`` model.

    Raises:
        ParameterError: ``soc_table`` model without a readable table file.
        FitDataError: the table has a missing column, a bad number, a SoC column that is
            not strictly increasing, or a non-positive voltage or resistance.
    """

    def __init__(self, params: BatteryParams, base_dir: str | Path | None = None) -> None:
        self.params = params
        self.model = params.model
        self.capacity_c = params.capacity_c
        """Q_b in coulombs (capacity_ah * 3600)."""
        self.table_path: Path | None = None
        self._constant = params.model == 'constant'
        self._u_const = float(params.open_circuit_voltage_v)
        self._r_const = float(params.internal_resistance_ohm)
        if params.model == 'constant':
            self._soc = np.array([0.0, 1.0])
            n = 2
            self._voc = np.full(n, params.open_circuit_voltage_v)
            self._r_dis = np.full(n, params.internal_resistance_ohm)
            self._r_chg = np.full(n, params.internal_resistance_ohm)
        elif params.model == 'soc_table':
            if not params.soc_table_file:
                raise ParameterError('battery.soc_table_file', params.soc_table_file,
                                     "model 'soc_table' needs the CSV of OCV and resistance "
                                     'vs SoC')
            path = Path(params.soc_table_file)
            if not path.is_absolute() and base_dir is not None:
                path = Path(base_dir) / path
            self.table_path = path
            soc, voc, r_dis, r_chg = _read_soc_table(path)
            n_mod = params.modules_in_series
            self._soc, self._voc = soc, voc * n_mod
            self._r_dis, self._r_chg = r_dis * n_mod, r_chg * n_mod
        else:
            raise ParameterError('battery.model', params.model,
                                 "must be 'constant' or 'soc_table'")

    @classmethod
    def from_vehicle(cls, params: VehicleParams) -> 'Battery':
        """The battery of a parameter set, ``soc_table_file`` resolved against its file."""
        base = Path(params.source_path).parent if params.source_path else None
        return cls(params.battery, base)

    # -- characteristics -------------------------------------------------------------

    def ocv_v(self, soc: npt.ArrayLike) -> FloatArray:
        """Open-circuit voltage U_o(SoC) in V."""
        return np.interp(np.asarray(soc, dtype=float), self._soc, self._voc)

    def resistance_ohm(self, soc: npt.ArrayLike, p_b_w: npt.ArrayLike = 0.0) -> FloatArray:
        """Internal resistance R_b(SoC, P_b) in ohm: charge value where P_b < 0."""
        # looked up at each SoC given (one for every power, the DP's switch prices at SoC
        # 0.5), then broadcast against the powers
        soc_a = np.asarray(soc, dtype=float)
        r_dis = np.interp(soc_a, self._soc, self._r_dis)
        r_chg = np.interp(soc_a, self._soc, self._r_chg)
        return np.where(np.asarray(p_b_w, dtype=float) < 0.0, r_chg, r_dis)

    def max_power_w(self, soc: npt.ArrayLike) -> FloatArray:
        """U_o^2 / (4 R_b) in W with the discharge resistance: the most the cells deliver."""
        u = self.ocv_v(soc)
        return u * u / (4.0 * np.interp(np.asarray(soc, dtype=float), self._soc, self._r_dis))

    def power_limits_w(self, soc: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Allowed battery power magnitudes in W at SoC: (max_discharge, max_charge).

        P_b must lie in [-max_charge, max_discharge]. max_discharge is the parameter
        ``max_discharge_power_w`` capped at U_o^2 / (4 R_b); max_charge is
        ``max_charge_power_w``. Both are >= 0: discharge is 0 at or below ``soc_min`` and
        charge 0 at or above ``soc_max`` (the battery management's SoC window).
        """
        soc_a = np.asarray(soc, dtype=float)
        dis = np.minimum(self.params.max_discharge_power_w, self.max_power_w(soc_a))
        chg = np.full(soc_a.shape, self.params.max_charge_power_w)
        # at the SoC limits the battery management allows no further discharge / charge
        dis = np.where(soc_a <= self.params.soc_min, 0.0, dis)
        chg = np.where(soc_a >= self.params.soc_max, 0.0, chg)
        return dis, chg

    # -- eqs. (36), (37) ----------------------------------------------------------------

    def current_a(self, p_b_w: npt.ArrayLike, soc: npt.ArrayLike) -> FloatArray:
        """Battery current I_b in A from eq. (34) (NaN above U_o^2 / (4 R_b))."""
        if self._constant:
            # constant U_o and R_b: no interpolation over the (DP-sized) arrays
            p = np.asarray(p_b_w, dtype=float) + 0.0 * np.asarray(soc, dtype=float)
            u, r = self._u_const, self._r_const
        else:
            # U_o and R_b at each SoC given, not at every power (the DP's switch prices ask
            # one SoC for many powers); the formula below broadcasts them
            p = np.asarray(p_b_w, dtype=float)
            soc_a = np.asarray(soc, dtype=float)
            u = self.ocv_v(soc_a)
            r = self.resistance_ohm(soc_a, p)
        disc = u * u - 4.0 * r * p                                       # eq. (34)
        root = np.sqrt(np.where(disc >= 0.0, disc, np.nan))
        # (U - sqrt(U^2 - 4 R P)) / (2 R), written as 2 P / (U + sqrt(..)) (no cancellation)
        return 2.0 * p / (u + root)

    def soc_rate_per_s(self, p_b_w: npt.ArrayLike, soc: npt.ArrayLike,
                       check: bool = False) -> FloatArray:
        """dSoC/dt in 1/s for a battery power P_b in W, eq. (37).

        Args:
            p_b_w: battery power, positive = discharging.
            soc: state of charge (for the ``'soc_table'`` model; any value for
                ``'constant'``).
            check: raise instead of returning NaN above the limit.

        Returns:
            (-U_o + sqrt(U_o^2 - 4 R_b P_b)) / (2 Q_b R_b), NaN where
            P_b > U_o^2 / (4 R_b) (no real current).

        Raises:
            BatteryPowerError: with ``check=True``, if any P_b exceeds U_o^2 / (4 R_b);
                the message gives P_b, the limit and the SoC.
        """
        if check:
            self.check_power(p_b_w, soc)
        return -self.current_a(p_b_w, soc) / self.capacity_c                # eq. (37)

    def extra_soc_change(self, p_base_w: npt.ArrayLike, e_extra_j: npt.ArrayLike,
                         soc: npt.ArrayLike, dt_s: float) -> FloatArray:
        """The SoC change that an extra battery energy ``e_extra_j`` (J, > 0 drawn) spread
        over a step of ``dt_s`` adds to a step run at battery power ``p_base_w``: eq. (37) at
        P_b + E/dt minus eq. (37) at P_b, times dt (the secant).

        A switch's energy (a spin-up, a speed ramp, a clutch impact) flows through the
        battery together with the step's own power, so it pays the internal resistance's loss
        at that power: at 5-12 kW on the Prius-class pack the marginal loss is 20-70 % of
        E / U_o, which pricing the energy at U_o alone leaves out. Above U_o^2 / (4 R_b) the
        sum is held just below it (the plant's inverters keep far below: the discharge
        limit).
        """
        p0 = np.asarray(p_base_w, dtype=float)
        p1 = p0 + np.asarray(e_extra_j, dtype=float) / dt_s
        soc_a = np.asarray(soc, dtype=float)
        p1 = np.minimum(p1, (1.0 - 1e-9) * self.max_power_w(soc_a))
        return (self.soc_rate_per_s(p1, soc_a) - self.soc_rate_per_s(p0, soc_a)) * dt_s

    def soc_rate_checked(self, p_b_w: float, soc: float) -> float:
        """Scalar eq. (37) that raises :class:`BatteryPowerError` above U_o^2 / (4 R_b).

        The plant's right-hand side calls this at every evaluation, so it works on Python
        floats (the same formula as :meth:`current_a`)."""
        p = float(p_b_w)
        if self._constant:
            u, r = self._u_const, self._r_const
        else:
            s_ = float(soc)
            u = float(np.interp(s_, self._soc, self._voc))
            r = float(np.interp(s_, self._soc, self._r_chg if p < 0.0 else self._r_dis))
        disc = u * u - 4.0 * r * p                                       # eq. (34)
        if not disc >= 0.0:
            self.check_power(p, soc)
        return -(2.0 * p / (u + math.sqrt(disc))) / self.capacity_c       # eq. (37)

    def check_power(self, p_b_w: npt.ArrayLike, soc: npt.ArrayLike) -> None:
        """Raise :class:`BatteryPowerError` if any P_b exceeds U_o^2 / (4 R_b)."""
        p, soc_a = np.broadcast_arrays(np.asarray(p_b_w, dtype=float),
                                       np.asarray(soc, dtype=float))
        limit = self.max_power_w(soc_a)
        bad = ~(p <= limit)          # also catches NaN
        if np.any(bad):
            k = np.flatnonzero(bad.ravel())[0]
            pk, lk, sk = p.ravel()[k], limit.ravel()[k], soc_a.ravel()[k]
            raise BatteryPowerError(
                f'battery power P_b = {pk:.6g} W exceeds U_o^2/(4 R_b) = {lk:.6g} W, the most '
                f'the battery can deliver (SoC = {sk:.4g}, {int(bad.sum())} point(s)); '
                'reduce the machine power demand')

    def electric_power_w(self, soc_rate_per_s: npt.ArrayLike,
                         soc: npt.ArrayLike | None = None) -> FloatArray:
        """Electric power m_e = -U_o Q_b dSoC/dt in W, eq. (36).

        Args:
            soc_rate_per_s: dSoC/dt in 1/s.
            soc: SoC at which U_o is taken; ``None`` uses the constant
                ``open_circuit_voltage_v`` (with the ``'constant'`` model both agree).

        With constant U_o, sum(m_e dt) = U_o Q_b (SoC(0) - SoC(N)) exactly: the electric
        part of the cost (33) telescopes.
        """
        rate = np.asarray(soc_rate_per_s, dtype=float)
        u = (self.params.open_circuit_voltage_v if soc is None
             else self.ocv_v(soc))
        return -u * self.capacity_c * rate                                  # eq. (36)

    def electric_energy_j(self, soc: npt.ArrayLike) -> float:
        """Electric energy drawn from the battery along a SoC trajectory, J (> 0 when it
        discharged): eq. (36) summed, U_o at the mid-point SoC of each interval times
        Q_b (SoC_i - SoC_i+1)."""
        s = np.asarray(soc, dtype=float)
        if s.size < 2:
            return 0.0
        return float(np.sum(self.ocv_v(0.5 * (s[1:] + s[:-1])) * self.capacity_c
                            * (s[:-1] - s[1:])))


def _read_soc_table(path: Path) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    try:
        with path.open(encoding='utf-8', newline='') as fh:
            rows = list(csv.DictReader(line for line in fh if not line.startswith('#')))
    except OSError as exc:
        raise ParameterError('battery.soc_table_file', str(path),
                             f'cannot read the SoC table ({exc.strerror})') from exc
    if len(rows) < 2:
        raise FitDataError(f'{path}: the SoC table needs at least two data rows')
    missing = [c for c in SOC_TABLE_COLUMNS if c not in rows[0]]
    if missing:
        raise FitDataError(f'{path}: missing column {missing[0]!r} '
                           f'(need {list(SOC_TABLE_COLUMNS)})')
    cols: dict[str, FloatArray] = {}
    for c in SOC_TABLE_COLUMNS:
        vals = []
        for k, row in enumerate(rows):
            try:
                v = float(row[c])
            except (TypeError, ValueError):
                raise FitDataError(f'{path}: column {c!r}, data row {k + 1}: {row[c]!r} is '
                                   'not a number') from None
            if not math.isfinite(v):
                raise FitDataError(f'{path}: column {c!r}, data row {k + 1}: not finite')
            vals.append(v)
        cols[c] = np.asarray(vals)
    soc = cols['soc']
    if np.any(np.diff(soc) <= 0):
        raise FitDataError(f'{path}: column soc must be strictly increasing')
    for c in SOC_TABLE_COLUMNS[1:]:
        if np.any(cols[c] <= 0):
            raise FitDataError(f'{path}: column {c!r} must be positive')
    return soc, cols['voc_V_per_module'], cols['r_discharge_ohm_per_module'], \
        cols['r_charge_ohm_per_module']
