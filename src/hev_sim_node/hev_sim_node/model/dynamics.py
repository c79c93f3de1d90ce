"""Exact mode dynamics of the two-planetary-gear, two-clutch powertrain (paper section 3).

The model exists once, here; the plant, the DP planner and the analysis import it.

Topology (model-notes): PG1 has the engine on the carrier, MG1 on the sun, ring r1;
PG2 has a fixed carrier, MG2 on the sun and ring r2 driving the differential. CL1 locks the
MG1 sun, CL2 joins r1 to r2. Modes by (u_c1, u_c2): (0,0) EV, (1,1) parallel, (0,1) split.

Coefficients: ``coefficients='consistent'`` (default) uses the energy-consistent forms of
model-notes (a11 = I_e + (1+eps1)^2 I_g, a21 = B k I_e, b22 = B k, M_E = B G_rf (k^2 I_e + I_r1),
parallel drive B k tau_e, with k = eps1/(1+eps1)) and the sign-aware driveline efficiency
(B_eta when power flows to the wheels, 1/B_eta when it flows back). ``coefficients='paper'``
uses the printed ones (a11 = I_e + I_g (1+eps1^2), a21 = B I_e/(1+eps1), b22 = B/(1+eps1),
M_E = B G_rf (k I_e + I_r1), parallel drive B tau_e as in eq. (26)) and the single linear
efficiency of eq. (20): it fails the energy balance, which a test shows.

All functions are vectorised over numpy arrays (the DP evaluates thousands of operating
points at once). Speeds in rad/s, torques in Nm, vehicle speed in m/s.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from hev_msgs_py.schemas import Mode, clutches_of
from hev_msgs_py.schemas import mode_from_clutches as _mode_from_clutches

from ..errors import ModeError
from .params import VehicleParams

__all__ = [
    'Mode',
    'mode_from_clutches',
    'clutches_of',
    'Speeds',
    'DemandTorques',
    'ModeSwitch',
    'PowertrainModel',
    'BaselineModel',
    'CoefficientSet',
]

CoefficientSet = Literal['consistent', 'paper']


def _num(x):
    """A Python float for a scalar (fast path of the plant's right-hand side), else an array."""
    if isinstance(x, float):
        return x
    if isinstance(x, (int, np.floating, np.integer)) and not isinstance(x, bool):
        return float(x)
    a = np.asarray(x, dtype=float)
    return float(a) if a.ndim == 0 else a


def _where(cond, a, b):
    """np.where that stays a Python float for scalar conditions."""
    if isinstance(cond, (bool, np.bool_)):
        return a if cond else b
    return np.where(cond, a, b)


def _demand_inputs(mode, v_d_m_s, dv_d_m_s2, tau_e_nm, moving):
    """Common argument handling of the demand-torque inversions (exact and baseline)."""
    mode = Mode(mode)
    v = np.asarray(v_d_m_s, dtype=float)
    dv = np.asarray(dv_d_m_s2, dtype=float)
    tau_e = np.asarray(tau_e_nm, dtype=float) if mode != Mode.EV else np.zeros(())
    if moving is None:
        moving = (v > 0) | (dv > 0)
    return mode, v, dv, tau_e, moving


def mode_from_clutches(u_c1: int, u_c2: int) -> Mode:
    """Mode of a clutch pair, eqs. (27)-(29); ModeError for (1, 0), which is no mode.

    The mode codes are those of the interface package (:class:`hev_msgs_py.schemas.Mode`),
    the one definition of what crosses a topic.
    """
    try:
        return _mode_from_clutches(u_c1, u_c2)
    except ValueError as exc:
        raise ModeError(str(exc)) from None


@dataclass(frozen=True)
class Speeds:
    """Speeds of every part for a mode state, eqs. (14)-(16), (24), (27b)-(29b)."""

    omega_e_rad_s: np.ndarray
    omega_g_rad_s: np.ndarray
    omega_m_rad_s: np.ndarray
    omega_r1_rad_s: np.ndarray
    omega_r2_rad_s: np.ndarray
    omega_t_rad_s: np.ndarray
    omega_wheel_rad_s: np.ndarray


@dataclass(frozen=True)
class DemandTorques:
    """Machine and brake torques that realise a demanded motion, eqs. (30)-(32).

    ``feasible`` is False where the motor (or, in power-split, the generator) would need
    more torque than it has; ``tau_b_nm`` is the friction brake (>= 0) taking what
    regeneration cannot.
    """

    tau_m_nm: np.ndarray
    tau_g_nm: np.ndarray
    tau_b_nm: np.ndarray
    feasible: np.ndarray
    tau_drive_nm: np.ndarray
    """Torque the driveline delivers at the wheels (before the brake)."""


@dataclass(frozen=True)
class ModeSwitch:
    """Result of a mode switch: speeds on the new mode's constraints and the energy lost."""

    mode: Mode
    omega_e_rad_s: float
    v_m_s: float
    energy_loss_j: float


@dataclass(frozen=True)
class _Coef:
    eta: float
    big_a: float      # A = eps2 G_rf eta
    big_b: float      # B = G_rf eta
    m_sigma: float    # M_Sigma of eq. (21)
    m_e: float        # M_E of eq. (28a)
    drive_e: float    # parallel engine drive factor: B k (consistent) or B (paper, eq. 26)
    a11: float
    a12: float
    a21: float
    a22: float
    b11: float
    b22: float


class PowertrainModel:
    """The exact two-PG powertrain of eqs. (14)-(32).

    Args:
        params: the vehicle.
        coefficients: ``'consistent'`` (default) or ``'paper'`` (printed coefficients).
    """

    def __init__(self, params: VehicleParams, coefficients: CoefficientSet = 'consistent') -> None:
        if coefficients not in ('consistent', 'paper'):
            raise ValueError(f"coefficients = {coefficients!r}: use 'consistent' or 'paper'")
        self.params = params
        self.coefficients: CoefficientSet = coefficients
        d = params.driveline
        self.g_rf = params.g_rf_per_m                       # eq. (14)
        self.k = d.eps1 / (1.0 + d.eps1)                    # ring share of tau_e
        self.r_tire = params.body.tire_radius_m
        b = params.body
        self._f_roll_n = b.mass_kg * b.gravity_m_s2 * b.rolling_resistance_coefficient \
            * np.cos(b.road_slope_rad)
        self._f_slope_n = b.mass_kg * b.gravity_m_s2 * np.sin(b.road_slope_rad)
        self._c_aero = 0.5 * b.air_density_kg_m3 * b.frontal_area_m2 * b.drag_coefficient
        b_eta = d.efficiency_b_eta
        self._traction = self._coef(b_eta)
        # the paper's linear eq. (20) uses B_eta in both directions
        self._regen = self._coef(1.0 / b_eta if coefficients == 'consistent' else b_eta)

    # ------------------------------------------------------------------ coefficients
    def _coef(self, eta: float) -> _Coef:
        p, d = self.params, self.params.driveline
        g, k, e1, e2 = self.g_rf, self.k, d.eps1, d.eps2
        big_a = e2 * g * eta
        big_b = g * eta
        # eq. (21)
        m_sigma = p.body.mass_kg + ((d.g_r ** 2) * (d.inertia_motor_kg_m2 * e2 ** 2
                                                    + d.inertia_ring2_kg_m2)
                                    + d.inertia_differential_kg_m2) * d.g_f ** 2 * eta \
            / self.r_tire ** 2
        i_e, i_g, i_r1 = d.inertia_engine_kg_m2, d.inertia_generator_kg_m2, d.inertia_ring1_kg_m2
        if self.coefficients == 'consistent':
            m_e = big_b * g * (k ** 2 * i_e + i_r1)
            drive_e = big_b * k
            a11 = i_e + (1 + e1) ** 2 * i_g
            a21 = big_b * k * i_e
            b22 = big_b * k
        else:
            m_e = big_b * g * (k * i_e + i_r1)           # printed with (28a)
            drive_e = big_b                              # eq. (26)
            a11 = i_e + i_g * (1 + e1 ** 2)              # printed after (23)
            a21 = big_b * i_e / (1 + e1)
            b22 = big_b / (1 + e1)
        a12 = -i_g * (1 + e1) * e1 * g
        a22 = m_sigma + big_b * g * i_r1
        return _Coef(eta, big_a, big_b, m_sigma, m_e, drive_e, a11, a12, a21, a22, 1 + e1, b22)

    def mass_sigma_kg(self, regenerating: bool = False) -> float:
        """M_Sigma of eq. (21) for traction (B_eta) or regeneration (1/B_eta)."""
        return (self._regen if regenerating else self._traction).m_sigma

    def parallel_mass_kg(self, regenerating: bool = False) -> float:
        """M_Sigma + M_E of eq. (28a)."""
        c = self._regen if regenerating else self._traction
        return c.m_sigma + c.m_e

    def split_matrix(self, regenerating: bool = False) -> np.ndarray:
        """[[a11, a12], [a21, a22]] of eq. (29a)."""
        c = self._regen if regenerating else self._traction
        return np.array([[c.a11, c.a12], [c.a21, c.a22]])

    # ------------------------------------------------------------------ road load
    def road_load_n(self, v_m_s: np.ndarray | float,
                    moving: np.ndarray | bool = True) -> np.ndarray:
        """F(v) of eq. (2); the rolling term acts only while the vehicle moves."""
        v = _num(v_m_s)
        roll = self._f_roll_n * (moving if isinstance(moving, (bool, np.bool_))
                                 else np.asarray(moving, dtype=float))
        return roll + self._f_slope_n + self._c_aero * v * abs(v)

    def a_eta_nm(self, v_m_s: np.ndarray | float) -> np.ndarray:
        """A_eta(v) of eq. (20): a drag at the propeller shaft, never a drive."""
        return -self.params.driveline.spin_loss_nm_per_m_s * _num(v_m_s)

    def f_tilde_n(self, v_m_s: np.ndarray | float, moving: np.ndarray | bool = True) -> np.ndarray:
        """F~(v) = F(v) - A_eta(v) g_f / R_tire, after eq. (21)."""
        return self.road_load_n(v_m_s, moving) \
            - self.a_eta_nm(v_m_s) * self.params.driveline.g_f / self.r_tire

    # ------------------------------------------------------------------ kinematics
    def parallel_engine_speed_rad_s(self, v_m_s: Any) -> Any:
        """Engine speed in parallel mode, k G_rf v (eqs. (24), (28b): both clutches engaged,
        the engine turns with the wheels). The one place this is computed: the plant, the
        DP, the planner, the switching and the demo call it (``tests``: a copy fails)."""
        return self.k * self.g_rf * v_m_s

    def motor_speed_rad_s(self, v_m_s: Any) -> Any:
        """MG2 speed, eps2 G_rf v (eq. (15)), in every mode."""
        return self.params.driveline.eps2 * self.g_rf * v_m_s

    def generator_speed_rad_s(self, omega_e_rad_s: Any, v_m_s: Any) -> Any:
        """MG1 speed, (1 + eps1) omega_e - eps1 G_rf v (eq. (16)); in power-split, where the
        engine speed is free (0 in EV, where the engine and MG1 stand still)."""
        d = self.params.driveline
        return (1 + d.eps1) * omega_e_rad_s - d.eps1 * self.g_rf * v_m_s

    def speeds(self, mode: Mode | int, omega_e_rad_s: np.ndarray | float,
               v_m_s: np.ndarray | float) -> Speeds:
        """Speeds of every part, eqs. (14)-(16), (24); EV has omega_e = omega_g = 0."""
        mode = mode if type(mode) is Mode else Mode(mode)
        d = self.params.driveline
        v = _num(v_m_s)
        w_r2 = self.g_rf * v                                        # eq. (14)
        w_m = d.eps2 * w_r2                                         # eq. (15)
        w_t = w_r2 / d.g_r                                          # eq. (12)
        w_wheel = v / self.r_tire
        zero = 0.0 * v
        if mode == Mode.EV:                                         # eq. (27b)
            w_e, w_g, w_r1 = zero, zero, zero
        elif mode == Mode.PARALLEL:                                 # eqs. (24), (28b)
            w_e, w_g, w_r1 = self.k * w_r2, zero, w_r2
        else:                                                       # eqs. (16), (29b)
            w_e = _num(omega_e_rad_s) + zero
            w_g = (1 + d.eps1) * w_e - d.eps1 * w_r2
            w_r1 = w_r2
        return Speeds(w_e, w_g, w_m, w_r1, w_r2, w_t, w_wheel)

    def kinetic_energy_j(self, mode: Mode | int, omega_e_rad_s: np.ndarray | float,
                         v_m_s: np.ndarray | float) -> np.ndarray:
        """Kinetic energy of the vehicle and every rotating part at its kinematic speed."""
        d = self.params.driveline
        s = self.speeds(mode, omega_e_rad_s, v_m_s)
        v = np.asarray(v_m_s, dtype=float)
        return 0.5 * (self.params.body.mass_kg * v ** 2
                      + d.inertia_engine_kg_m2 * s.omega_e_rad_s ** 2
                      + d.inertia_generator_kg_m2 * s.omega_g_rad_s ** 2
                      + d.inertia_ring1_kg_m2 * s.omega_r1_rad_s ** 2
                      + d.inertia_ring2_kg_m2 * s.omega_r2_rad_s ** 2
                      + d.inertia_motor_kg_m2 * s.omega_m_rad_s ** 2
                      + d.inertia_differential_kg_m2 * s.omega_t_rad_s ** 2)

    # ------------------------------------------------------------------ forward dynamics
    def _accel_with(self, c: _Coef, mode: Mode, tau_e, tau_g, tau_m, tau_b, f_t):
        rhs_v = c.big_a * tau_m - f_t - tau_b / self.r_tire
        if mode == Mode.EV:                                         # eq. (27a)
            dv = rhs_v / c.m_sigma
            return 0.0 * dv, dv
        if mode == Mode.PARALLEL:                                   # eq. (28a)
            dv = (rhs_v + c.drive_e * tau_e) / (c.m_sigma + c.m_e)
            return self.parallel_engine_speed_rad_s(dv), dv       # d/dt of a linear map
        r1 = tau_e + c.b11 * tau_g                                  # eq. (29a)
        r2 = rhs_v + c.b22 * tau_e
        det = c.a11 * c.a22 - c.a12 * c.a21
        dwe = (c.a22 * r1 - c.a12 * r2) / det
        dv = (c.a11 * r2 - c.a21 * r1) / det
        return dwe, dv

    def _tau_drive_nm(self, v, dv, tau_b, moving):
        """Torque the driveline delivers at the wheels, from eq. (1)."""
        return self.r_tire * (self.params.body.mass_kg * dv + self.road_load_n(v, moving)) + tau_b

    def accelerations(self, mode: Mode | int, omega_e_rad_s, v_m_s, tau_e_nm, tau_g_nm,
                      tau_m_nm, tau_b_nm, moving=True) -> tuple[np.ndarray, np.ndarray]:
        """(d omega_e/dt, dv/dt) of eqs. (27a), (28a), (29a).

        With the consistent coefficients the efficiency factor is chosen by the direction of
        the propeller-shaft torque (B_eta in traction, 1/B_eta in regeneration); the two
        candidate solutions are computed and the self-consistent one is returned.
        """
        mode = mode if type(mode) is Mode else Mode(mode)
        v = _num(v_m_s)
        tau_e, tau_g, tau_m, tau_b = (_num(x) for x in (tau_e_nm, tau_g_nm, tau_m_nm, tau_b_nm))
        f_t = self.f_tilde_n(v, moving)
        dwe_t, dv_t = self._accel_with(self._traction, mode, tau_e, tau_g, tau_m, tau_b, f_t)
        if self.coefficients == 'paper':
            return dwe_t, dv_t
        dwe_r, dv_r = self._accel_with(self._regen, mode, tau_e, tau_g, tau_m, tau_b, f_t)
        x_t = self._tau_drive_nm(v, dv_t, tau_b, moving) / self.params.driveline.g_f \
            - self.a_eta_nm(v)
        use_t = x_t >= 0.0
        return _where(use_t, dwe_t, dwe_r), _where(use_t, dv_t, dv_r)

    # ------------------------------------------------------------------ scalar twins
    # The plant's right-hand side on Python floats (issue 12): the operations of
    # speeds(), accelerations(), road_load_n() and driveline_loss_from_motion_w() above, in
    # the same order, without their array handling, so the results are the same to the bit
    # (test_dynamics.py compares them); the right-hand side calls them 16 000 times on NEDC.
    def _scalar_constants(self) -> tuple[float, float, float, float, float, float, float]:
        sc = self.__dict__.get('_sc')
        if sc is None:
            d = self.params.driveline
            sc = self.__dict__['_sc'] = (float(self._f_roll_n), float(self._f_slope_n),
                                         self._c_aero, -d.spin_loss_nm_per_m_s, d.g_f,
                                         self.r_tire, self.params.body.mass_kg)
        return sc  # type: ignore[no-any-return]

    def machine_speeds_scalar(self, mode: Mode, omega_e_rad_s: float, v_m_s: float
                              ) -> tuple[float, float]:
        """(omega_g, omega_m) of :meth:`speeds` for floats (v >= 0)."""
        d = self.params.driveline
        w_r2 = self.g_rf * v_m_s
        w_m = d.eps2 * w_r2
        zero = 0.0 * v_m_s
        if mode != Mode.SPLIT:
            return zero, w_m
        return (1 + d.eps1) * (omega_e_rad_s + zero) - d.eps1 * w_r2, w_m

    def accelerations_scalar(self, mode: Mode, omega_e_rad_s: float, v_m_s: float,
                             tau_e_nm: float, tau_g_nm: float, tau_m_nm: float,
                             tau_b_nm: float) -> tuple[float, float]:
        """:meth:`accelerations` for floats, ``moving=True`` (the regeneration solution only
        computed when it is the one returned)."""
        f_roll, f_slope, c_aero, neg_spin, g_f, r, mass = self._scalar_constants()
        v = v_m_s
        road = f_roll + f_slope + c_aero * v * abs(v)
        a_eta = neg_spin * v
        f_t = road - a_eta * g_f / r
        dwe_t, dv_t = self._accel_with(self._traction, mode, tau_e_nm, tau_g_nm, tau_m_nm,
                                       tau_b_nm, f_t)
        if self.coefficients == 'paper' or (r * (mass * dv_t + road) + tau_b_nm) / g_f \
                - a_eta >= 0.0:
            return dwe_t, dv_t
        return self._accel_with(self._regen, mode, tau_e_nm, tau_g_nm, tau_m_nm, tau_b_nm, f_t)

    def road_and_driveline_scalar(self, v_m_s: float, dv_m_s2: float, tau_b_nm: float
                                  ) -> tuple[float, float]:
        """(road load power F(v) v, driveline loss) for floats with the rolling term while
        v > 0: ``road_load_n(v, v > 0) * v`` and ``driveline_loss_from_motion_w(v, dv,
        tau_b, v > 0)``."""
        f_roll, f_slope, c_aero, neg_spin, g_f, r, mass = self._scalar_constants()
        v = v_m_s
        road = (f_roll if v > 0.0 else 0.0) + f_slope + c_aero * v * abs(v)
        a_eta = neg_spin * v
        x = (r * (mass * dv_m_s2 + road) + tau_b_nm) / g_f - a_eta
        if self.coefficients == 'paper':
            tau_pera = x / (self._traction.eta + 0.0 * x)
            eta = self._traction.eta + 0.0 * tau_pera
        else:
            tau_pera = x / (self._traction.eta if x >= 0.0 else self._regen.eta)
            eta = self._traction.eta if tau_pera >= 0.0 else self._regen.eta
        tau_drive = g_f * (a_eta + eta * tau_pera)
        w_t = g_f * v / r
        return road * v, tau_pera * w_t - tau_drive * v / r

    def split_engine_held_accel(self, v_m_s, tau_g_nm, tau_m_nm, tau_b_nm, moving=True):
        """dv/dt in power-split with the engine held at rest (omega_e = 0, d omega_e/dt = 0).

        The engine's reaction lambda enters eq. (29a) like an engine torque; eliminating it,
        (a22 - b22 a12) dv/dt = A tau_m - b22 b11 tau_g - F~(v) - tau_B/R_tire, so MG1 drives
        through PG1 with the carrier fixed.
        """
        v = _num(v_m_s)
        tau_g, tau_m, tau_b = (_num(x) for x in (tau_g_nm, tau_m_nm, tau_b_nm))
        f_t = self.f_tilde_n(v, moving)

        def with_coef(c: _Coef) -> np.ndarray:
            return (c.big_a * tau_m - c.b22 * c.b11 * tau_g - f_t - tau_b / self.r_tire) \
                / (c.a22 - c.b22 * c.a12)
        dv_t = with_coef(self._traction)
        if self.coefficients == 'paper':
            return dv_t
        dv_r = with_coef(self._regen)
        x_t = self._tau_drive_nm(v, dv_t, tau_b, moving) / self.params.driveline.g_f \
            - self.a_eta_nm(v)
        return _where(x_t >= 0.0, dv_t, dv_r)

    def split_engine_accel_vehicle_held(self, tau_e_nm, tau_g_nm):
        """d omega_e/dt in power-split with the vehicle held at rest:
        a11 dw_e = tau_e + b11 tau_g."""
        c = self._traction
        return (_num(tau_e_nm) + c.b11 * _num(tau_g_nm)) / c.a11

    # ------------------------------------------------------------------ inverse dynamics
    def demand_torques(self, mode: Mode | int, v_d_m_s, dv_d_m_s2, tau_e_nm=0.0,
                       omega_e_rad_s=0.0, domega_ed_rad_s2=0.0, moving=None,
                       charge_limit_w: float | None = None) -> DemandTorques:
        """Torques that realise (v_d, dv_d/dt) [and d omega_ed/dt in power-split], eqs. (30)-(32).

        Args:
            mode: the operating mode.
            v_d_m_s: desired vehicle speed (m/s), array or scalar.
            dv_d_m_s2: desired acceleration (m/s^2).
            tau_e_nm: engine torque (parallel and power-split; ignored in EV).
            omega_e_rad_s: engine speed (power-split; parallel and EV fix it).
            domega_ed_rad_s2: desired engine acceleration (power-split).
            moving: whether rolling resistance acts; default ``v_d > 0 or dv_d > 0``.
            charge_limit_w: battery charge power limit; regeneration is limited so that the
                machines' mechanical power does not charge faster (losses only reduce the
                charging power, so the limit holds electrically too); the brake takes the rest.

        Returns:
            DemandTorques with tau_m, tau_g (power-split; 0 otherwise), the friction brake
            tau_b >= 0 that absorbs what the motor cannot regenerate, feasibility where the
            motor torque limit is not exceeded in traction.
        """
        mode, v, dv, tau_e, moving = _demand_inputs(mode, v_d_m_s, dv_d_m_s2, tau_e_nm, moving)
        d = self.params.driveline
        g, r = self.g_rf, self.r_tire
        i_e, i_r1 = d.inertia_engine_kg_m2, d.inertia_ring1_kg_m2
        i_rot = (d.eps2 ** 2 * d.inertia_motor_kg_m2 + d.inertia_ring2_kg_m2) * g   # at ring
        i_t = d.inertia_differential_kg_m2 * d.g_f / r

        # torque PG1 delivers to the ring (tau_cl) and generator torque
        if mode == Mode.EV:
            tau_cl = np.zeros_like(v)
            tau_g = np.zeros_like(v)
            dwe = np.zeros(())
        elif mode == Mode.PARALLEL:
            if self.coefficients == 'consistent':
                tau_cl = self.k * tau_e - (self.k ** 2 * i_e + i_r1) * g * dv
            else:   # eqs. (26)/(31) as printed: full tau_e and k I_e at the ring
                tau_cl = tau_e - (self.k * i_e + i_r1) * g * dv
            tau_g = np.zeros_like(tau_cl)
            dwe = self.k * g * dv
        else:
            dwe = np.asarray(domega_ed_rad_s2, dtype=float)
            c = self._traction
            tau_g = (c.a11 * dwe + c.a12 * dv - tau_e) / c.b11      # eq. (32), first row
            if self.coefficients == 'consistent':
                tau_cl = self.k * (tau_e - i_e * dwe) - i_r1 * g * dv
            else:   # printed b22 and a21 scaled back to the ring
                tau_cl = (tau_e - i_e * dwe) / (1 + d.eps1) - i_r1 * g * dv

        return self._torques_from_ring(mode, v, dv, tau_e, tau_cl, tau_g, omega_e_rad_s,
                                       moving, charge_limit_w, i_rot, i_t)

    def _torques_from_ring(self, mode: Mode, v, dv, tau_e, tau_cl, tau_g, omega_e_rad_s, moving,
                           charge_limit_w, i_rot: float, i_t: float) -> DemandTorques:
        """Motor torque for the ring torque the vehicle needs; limits; the brake takes the rest.

        ``tau_cl`` is the torque PG1 delivers to the ring, ``i_rot`` the ring-side inertia of
        MG2 and r2 (per unit vehicle acceleration) and ``i_t`` that of the differential
        (0 for the one-dimensional baseline).
        """
        d = self.params.driveline
        # the propeller-shaft torque the vehicle needs without brake, eq. (20) inverted
        x = self._tau_drive_nm(v, dv, 0.0, moving) / d.g_f - self.a_eta_nm(v)
        tau_pera = x / self._eta_for(x)
        t_ring = (tau_pera + i_t * dv) / d.g_r + i_rot * dv          # eqs. (18b), (19)
        tau_m_req = (t_ring - tau_cl) / d.eps2                       # eq. (18a) at the sun
        w_m = self.motor_speed_rad_s(v)                              # eq. (15)
        t_lim = self.params.motor.max_torque_at(w_m)
        tau_m_min = -t_lim
        if charge_limit_w is not None:
            w_g = self.generator_speed_rad_s(np.asarray(omega_e_rad_s, dtype=float)
                                             if mode == Mode.SPLIT else 0.0, v)
            p_g = tau_g * (w_g if mode == Mode.SPLIT else 0.0)
            tau_m_batt = np.where(w_m > 1e-9, (-charge_limit_w - p_g) / np.maximum(w_m, 1e-9),
                                  -np.inf)
            tau_m_min = np.maximum(tau_m_min, np.minimum(tau_m_batt, 0.0))
        tau_m = np.maximum(tau_m_req, tau_m_min)
        # brake: what the limited motor does not absorb, from the gear side back to the wheel
        braking = tau_m > tau_m_req
        tau_pera_b = d.g_r * (tau_cl + d.eps2 * tau_m - i_rot * dv) - i_t * dv
        tau_drive_b = d.g_f * (self.a_eta_nm(v) + self._eta_for(tau_pera_b) * tau_pera_b)
        tau_b = np.where(braking, tau_drive_b - self._tau_drive_nm(v, dv, 0.0, moving), 0.0)
        tau_b = np.maximum(tau_b, 0.0)
        tau_drive = np.where(braking, tau_drive_b, d.g_f * (self.a_eta_nm(v) + x))
        feasible = tau_m <= t_lim + 1e-9
        shape = np.broadcast(v, dv, tau_e, tau_m).shape
        return DemandTorques(np.broadcast_to(tau_m, shape), np.broadcast_to(tau_g, shape),
                             np.broadcast_to(tau_b, shape), np.broadcast_to(feasible, shape),
                             np.broadcast_to(tau_drive, shape))

    def _eta_for(self, tau_pera: np.ndarray) -> np.ndarray:
        """Efficiency factor by power direction (sign-aware), or B_eta for the paper's (20)."""
        tau_pera = _num(tau_pera)
        if self.coefficients == 'paper':
            return self._traction.eta + 0.0 * tau_pera
        return _where(tau_pera >= 0.0, self._traction.eta, self._regen.eta)

    def driveline_loss_w(self, v_m_s, tau_pera_nm) -> np.ndarray:
        """tau_pera omega_t - tau_drive omega_wheel: never negative with the consistent model."""
        d = self.params.driveline
        v = _num(v_m_s)
        tau_pera = _num(tau_pera_nm)
        tau_drive = d.g_f * (self.a_eta_nm(v) + self._eta_for(tau_pera) * tau_pera)  # eq. (20)
        w_t = d.g_f * v / self.r_tire
        return tau_pera * w_t - tau_drive * v / self.r_tire

    def driveline_loss_from_motion_w(self, v_m_s, dv_m_s2, tau_b_nm, moving=True) -> np.ndarray:
        """Driveline loss (W) for a motion: tau_pera from eq. (1) and eq. (20) inverted."""
        d = self.params.driveline
        v = _num(v_m_s)
        x = self._tau_drive_nm(v, _num(dv_m_s2), _num(tau_b_nm), moving) / d.g_f \
            - self.a_eta_nm(v)
        return self.driveline_loss_w(v, x / self._eta_for(x))

    # ------------------------------------------------------------------ mode switches
    def _mass_matrix_3(self) -> np.ndarray:
        """Kinetic-energy metric on z = (omega_e, omega_r1, v) with PG1's Willis relation."""
        d = self.params.driveline
        e1 = d.eps1
        i_e, i_g, i_r1 = d.inertia_engine_kg_m2, d.inertia_generator_kg_m2, d.inertia_ring1_kg_m2
        m_v = (self.params.body.mass_kg
               + (self.g_rf ** 2) * (d.eps2 ** 2 * d.inertia_motor_kg_m2 + d.inertia_ring2_kg_m2)
               + d.inertia_differential_kg_m2 * (d.g_f / self.r_tire) ** 2)
        # omega_g = (1+eps1) omega_e - eps1 omega_r1
        return np.array([[i_e + i_g * (1 + e1) ** 2, -i_g * (1 + e1) * e1, 0.0],
                         [-i_g * (1 + e1) * e1, i_r1 + i_g * e1 ** 2, 0.0],
                         [0.0, 0.0, m_v]])

    def _jacobian(self, mode: Mode) -> np.ndarray:
        """z = J q for the mode's generalized speeds q (EV, parallel: (v,); split: (omega_e, v))."""
        g = self.g_rf
        if mode == Mode.EV:
            return np.array([[0.0], [0.0], [1.0]])
        if mode == Mode.PARALLEL:
            return np.array([[self.k * g], [g], [1.0]])
        return np.array([[1.0, 0.0], [0.0, g], [0.0, 1.0]])

    def switch_mode(self, mode_from: Mode | int, mode_to: Mode | int, omega_e_rad_s: float,
                    v_m_s: float) -> ModeSwitch:
        """Put the state on the new mode's kinematic constraints (model-notes, mode switches).

        Releasing a constraint keeps every speed. Engaging one is an ideal plastic impact:
        the new speeds conserve the generalized momentum of the connected parts,
        q+ = (J^T M J)^-1 J^T M z-, and the kinetic energy lost in the clutch is returned
        (never negative: it is the energy of a projection). Entering EV stops the engine
        and MG1 off-line; their kinetic energy is reported as lost too.
        """
        mode_from, mode_to = Mode(mode_from), Mode(mode_to)
        s = self.speeds(mode_from, omega_e_rad_s, v_m_s)
        z = np.array([float(s.omega_e_rad_s), float(s.omega_r1_rad_s), float(v_m_s)])
        m3 = self._mass_matrix_3()
        j = self._jacobian(mode_to)
        q = np.linalg.solve(j.T @ m3 @ j, j.T @ m3 @ z)
        z_new = j @ q
        loss = 0.5 * float(z @ m3 @ z - z_new @ m3 @ z_new)
        v_new = float(q[-1])
        w_e_new = float(z_new[0])
        if loss < 0.0:
            if loss < -1e-9 * max(1.0, float(z @ m3 @ z)):
                raise ModeError(f'negative clutch energy loss {loss:.3g} J switching '
                                f'{mode_from.name} -> {mode_to.name}')
            loss = 0.0
        return ModeSwitch(mode_to, w_e_new, v_new, loss)


class BaselineModel:
    """The one-dimensional model of eqs. (1)-(2): one constant mass M, no rotating inertia.

    Demand torque tau*_drive = (M dv_d/dt + F(v_d)) R_tire, a function of v and dv/dt only,
    whatever the mode. It is mapped onto the machines with the static torque relations
    (ring torque = motor torque eps2 + k tau_e, generator reaction -tau_e/(1+eps1)) and the
    same driveline efficiency, so the comparison with :class:`PowertrainModel` isolates the
    dynamics. The one-dimensional model has no engine-speed state; so that a planner using it
    can still start and regulate the engine, the generator torque adds the engine shaft's own
    inertia term, tau_g = (a11 d omega_ed/dt - tau_e)/(1+eps1), without the coupling to the
    vehicle (a12, a21) that the exact model has (with d omega_ed/dt = 0, as in the DP, it is
    the static reaction -tau_e/(1+eps1)). Same interface as :meth:`PowertrainModel.demand_torques`.
    """

    def __init__(self, params: VehicleParams) -> None:
        self.params = params
        self._exact = PowertrainModel(params)   # for road load, efficiency and limits
        self.k = self._exact.k
        self.g_rf = self._exact.g_rf
        self.coefficients = 'baseline'

    @property
    def exact(self) -> PowertrainModel:
        """The exact model whose kinematics, road load, efficiency and limits this one shares."""
        return self._exact

    def road_load_n(self, v_m_s, moving=True) -> np.ndarray:
        return self._exact.road_load_n(v_m_s, moving)

    def speeds(self, mode, omega_e_rad_s, v_m_s) -> Speeds:
        return self._exact.speeds(mode, omega_e_rad_s, v_m_s)

    def demand_torques(self, mode: Mode | int, v_d_m_s, dv_d_m_s2, tau_e_nm=0.0,
                       omega_e_rad_s=0.0, domega_ed_rad_s2=0.0, moving=None,
                       charge_limit_w: float | None = None) -> DemandTorques:
        """Machine torques from the one-dimensional demand torque of eq. (1)."""
        mode, v, dv, tau_e, moving = _demand_inputs(mode, v_d_m_s, dv_d_m_s2, tau_e_nm, moving)
        d = self.params.driveline
        tau_cl = np.zeros_like(v) if mode == Mode.EV else self.k * tau_e
        if mode == Mode.SPLIT:
            # engine-speed regulation on the engine shaft alone (a11, no vehicle coupling)
            a11 = self._exact.split_matrix()[0, 0]
            tau_g = (a11 * _num(domega_ed_rad_s2) - tau_e) / (1 + d.eps1)
        else:
            tau_g = np.zeros_like(v)
        return self._exact._torques_from_ring(mode, v, dv, tau_e, tau_cl, tau_g, omega_e_rad_s,
                                              moving, charge_limit_w, 0.0, 0.0)
