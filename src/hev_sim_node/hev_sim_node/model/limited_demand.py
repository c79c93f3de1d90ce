"""The limited demand: speeds, demand torques (30)-(32) and the machines' torque limits, once.

Every command or table that turns a demanded motion into machine torques goes through
:func:`limited_demand`: the planner core, the rule controller of the demo, the DP problem's
per-step tables and decoding, and the plots' speeds. It

1. puts the engine on the mode's constraint (0 in EV, k G_rf v in parallel, eq. (24); the
   given speed in power-split) and takes MG2's and MG1's speeds from eqs. (15)-(16)
   (:meth:`~hev_sim_node.model.dynamics.PowertrainModel.motor_speed_rad_s`,
   :meth:`~hev_sim_node.model.dynamics.PowertrainModel.generator_speed_rad_s`);
2. inverts the dynamics for the machine torques (``model.demand_torques``, eqs. (30)-(32),
   with the battery's charge limit: the friction brake takes what regeneration may not);
3. limits MG2's and, in power-split, MG1's torque to the machine's limit at its speed
   (:meth:`~hev_sim_node.model.params.MachineParams.max_torque_at`), and says where the
   demand went beyond it (the DP rejects such a control, a controller sends the clipped one);
4. optionally (``engine_within_generator``) lowers a power-split engine torque MG1 cannot
   react at its speed to the largest one it can (first row of eq. (32) with tau_g = -limit)
   and inverts again, so that the engine does not run away. The row is the exact model's,
   for the baseline too (whose MG1 torque lacks the coupling a12 dv/dt, so that there the
   lowered torque can exceed the asked one at a high acceleration): as the planner has
   always done it.

Python floats in, Python floats out, on a path without numpy temporaries beyond the demand
inversion itself (the planner calls it every step); numpy arrays broadcast (the DP evaluates
whole grids). Pure: numpy only, no rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .dynamics import BaselineModel, DemandTorques, Mode, PowertrainModel
from .params import MachineParams

__all__ = ['LimitedDemand', 'limited_demand', 'machine_speeds_rad_s', 'LIMIT_TOLERANCE_NM']

LIMIT_TOLERANCE_NM = 1e-9
"""A demand beyond a machine's limit by no more than this is within it (the DP's test)."""


@dataclass(frozen=True)
class LimitedDemand:
    """What the machines do for a demanded motion, within their torque limits.

    Scalars are Python floats and bools when every input was a scalar; otherwise numpy
    arrays (speeds with the shape of their inputs, torques and flags broadcast to the
    demand's shape, a flag may stay a scalar False where it cannot be True).
    """

    mode: Mode
    omega_e_rad_s: Any
    """Engine speed on the mode's constraint: 0 in EV, k G_rf v in parallel, as given in
    power-split."""
    omega_g_rad_s: Any
    """MG1 speed, eq. (16) in power-split; 0 in EV and parallel."""
    omega_m_rad_s: Any
    """MG2 speed, eq. (15)."""
    tau_e_nm: Any
    """Engine torque the torques are for: the given one (0 in EV), or the lowered one where
    ``engine_limited``."""
    tau_g_nm: Any
    """MG1 torque, limited to +-``generator_limit_nm`` (0 outside power-split)."""
    tau_m_nm: Any
    """MG2 torque, limited to +-``motor_limit_nm``."""
    tau_b_nm: Any
    """Friction brake torque at the wheels, >= 0."""
    motor_limit_nm: Any
    """MG2's torque limit at its speed."""
    generator_limit_nm: Any
    """MG1's torque limit at its speed (at rest outside power-split)."""
    motor_beyond_limit: Any
    """The demanded MG2 torque exceeds its limit by more than LIMIT_TOLERANCE_NM (in
    traction: in regeneration the brake takes what MG2 cannot)."""
    generator_beyond_limit: Any
    """The demanded MG1 torque exceeds its limit by more than LIMIT_TOLERANCE_NM (power-split,
    after ``engine_within_generator``)."""
    engine_limited: Any
    """The engine torque was lowered to what MG1 can react (``engine_within_generator``)."""
    demand: DemandTorques
    """The inversion (30)-(32) before the machine limits (for the final engine torque)."""

    @property
    def within_limits(self) -> Any:
        """Neither machine's demand beyond its limit: the DP's torque feasibility."""
        if isinstance(self.motor_beyond_limit, bool) and \
                isinstance(self.generator_beyond_limit, bool):
            return not (self.motor_beyond_limit or self.generator_beyond_limit)
        return ~(np.asarray(self.motor_beyond_limit) | self.generator_beyond_limit)


def _kinematics(model: PowertrainModel | BaselineModel) -> PowertrainModel:
    return model.exact if isinstance(model, BaselineModel) else model


def machine_speeds_rad_s(model: PowertrainModel | BaselineModel, mode: Any, omega_e_rad_s: Any,
                         v_m_s: Any) -> tuple[Any, Any, Any]:
    """(omega_e, omega_g, omega_m) on the mode's constraints, as :func:`limited_demand` takes
    them: the engine at 0 in EV, k G_rf v in parallel (eq. (24)), ``omega_e`` in power-split;
    MG1 from eq. (16) in power-split, else 0; MG2 from eq. (15). ``mode`` may be an array of
    mode codes (a trajectory), broadcast with the speeds."""
    kin = _kinematics(model)
    v = np.asarray(v_m_s, dtype=float)
    if np.ndim(mode) == 0:
        m = Mode(int(mode))
        if m == Mode.EV:
            w_e: Any = 0.0 * v
        elif m == Mode.PARALLEL:
            w_e = kin.parallel_engine_speed_rad_s(v)
        else:
            w_e = np.asarray(omega_e_rad_s, dtype=float) + 0.0 * v
        w_g = kin.generator_speed_rad_s(w_e, v) if m == Mode.SPLIT else 0.0 * w_e
        return w_e, w_g, kin.motor_speed_rad_s(v)
    modes = np.asarray(mode)
    w_e = np.where(modes == Mode.EV, 0.0,
                   np.where(modes == Mode.PARALLEL, kin.parallel_engine_speed_rad_s(v),
                            np.asarray(omega_e_rad_s, dtype=float)))
    w_g = np.where(modes == Mode.SPLIT, kin.generator_speed_rad_s(w_e, v), 0.0)
    return w_e, w_g, kin.motor_speed_rad_s(v)


def _limit_scalar(m: MachineParams, omega_rad_s: float) -> float:
    """:meth:`MachineParams.max_torque_at` for a Python float (the same operations)."""
    w = abs(omega_rad_s)
    return m.max_power_w / max(w, 1e-12) if w > m.max_power_w / m.max_torque_nm \
        else m.max_torque_nm


def limited_demand(model: PowertrainModel | BaselineModel, mode: Mode | int, v_m_s: Any,
                   dv_m_s2: Any, tau_e_nm: Any = 0.0, omega_e_rad_s: Any = 0.0,
                   domega_e_rad_s2: Any = 0.0, moving: Any = None,
                   charge_limit_w: float | None = None,
                   engine_within_generator: bool = False) -> LimitedDemand:
    """Machine and brake torques for a demanded motion, limited to the machines' limits.

    Args:
        model: the powertrain model whose demand torques are used (exact or baseline; the
            kinematics are the exact model's, which the baseline shares).
        mode: the operating mode.
        v_m_s: vehicle speed (m/s), scalar or array.
        dv_m_s2: demanded vehicle acceleration (m/s^2).
        tau_e_nm: engine torque (parallel and power-split; ignored in EV).
        omega_e_rad_s: engine speed (power-split only: EV and parallel fix it).
        domega_e_rad_s2: demanded engine acceleration (power-split).
        moving: whether rolling resistance acts; default ``v > 0 or dv > 0``.
        charge_limit_w: the battery's charge power limit for regeneration (None: none).
        engine_within_generator: in power-split, lower a positive engine torque that MG1
            cannot react at its speed to the largest one it can, and invert again.

    Returns:
        The :class:`LimitedDemand`.
    """
    mode = mode if type(mode) is Mode else Mode(mode)
    kin = _kinematics(model)
    p = kin.params
    if isinstance(v_m_s, (float, int)) and isinstance(dv_m_s2, (float, int)) \
            and isinstance(tau_e_nm, (float, int)) and isinstance(omega_e_rad_s, (float, int)):
        return _limited_scalar(model, kin, mode, float(v_m_s), float(dv_m_s2),
                               float(tau_e_nm), float(omega_e_rad_s), domega_e_rad_s2,
                               moving, charge_limit_w, engine_within_generator)
    v = np.asarray(v_m_s, dtype=float)
    w_e, w_g, w_m = machine_speeds_rad_s(kin, mode, omega_e_rad_s, v)   # (24), (16), (15)
    tau_e: Any = 0.0 if mode == Mode.EV else np.asarray(tau_e_nm, dtype=float)
    dem = model.demand_torques(mode, v, dv_m_s2, tau_e_nm=tau_e, omega_e_rad_s=w_e,
                               domega_ed_rad_s2=domega_e_rad_s2, moving=moving,
                               charge_limit_w=charge_limit_w)
    m_lim = p.motor.max_torque_at(w_m)
    engine_limited: Any = False
    if mode == Mode.SPLIT:
        g_lim = p.generator.max_torque_at(w_g)
        if engine_within_generator:
            short = (tau_e > 0.0) & (dem.tau_g_nm < -g_lim)
            if np.any(short):
                c = kin.split_matrix()
                lowered = np.maximum(0.0, c[0, 0] * np.asarray(domega_e_rad_s2, dtype=float)
                                     + c[0, 1] * np.asarray(dv_m_s2, dtype=float)
                                     + (1 + p.driveline.eps1) * g_lim)
                tau_e = np.where(short, lowered, tau_e)
                dem = model.demand_torques(mode, v, dv_m_s2, tau_e_nm=tau_e, omega_e_rad_s=w_e,
                                           domega_ed_rad_s2=domega_e_rad_s2, moving=moving,
                                           charge_limit_w=charge_limit_w)
                engine_limited = np.broadcast_to(short, dem.tau_m_nm.shape)
        tau_g = np.clip(dem.tau_g_nm, -g_lim, g_lim)
        g_beyond: Any = np.abs(dem.tau_g_nm) > g_lim + LIMIT_TOLERANCE_NM
    else:
        g_lim = p.generator.max_torque_nm + 0.0 * v
        tau_g = dem.tau_g_nm
        g_beyond = False
    return LimitedDemand(mode, w_e, w_g, w_m, tau_e, tau_g,
                         np.clip(dem.tau_m_nm, -m_lim, m_lim), dem.tau_b_nm, m_lim, g_lim,
                         ~dem.feasible, g_beyond, engine_limited, dem)


def _limited_scalar(model: PowertrainModel | BaselineModel, kin: PowertrainModel, mode: Mode,
                    v: float, a: float, tau_e: float, w_e: float, dwe: Any, moving: Any,
                    charge_limit_w: float | None, engine_within_generator: bool
                    ) -> LimitedDemand:
    """:func:`limited_demand` for scalars, with Python floats around the inversion."""
    p = kin.params
    if mode == Mode.EV:
        w_e = tau_e = 0.0
    elif mode == Mode.PARALLEL:
        w_e = kin.parallel_engine_speed_rad_s(v)
    dem = model.demand_torques(mode, v, a, tau_e_nm=tau_e, omega_e_rad_s=w_e,
                               domega_ed_rad_s2=dwe, moving=moving,
                               charge_limit_w=charge_limit_w)
    w_m = kin.motor_speed_rad_s(v)                                        # eq. (15)
    m_lim = _limit_scalar(p.motor, w_m)
    engine_limited = False
    if mode == Mode.SPLIT:
        w_g = kin.generator_speed_rad_s(w_e, v)                           # eq. (16)
        g_lim = _limit_scalar(p.generator, w_g)
        tau_g_dem = float(dem.tau_g_nm)
        if engine_within_generator and tau_e > 0.0 and tau_g_dem < -g_lim:
            # MG1 cannot hold this engine torque at its speed: the engine torque it can react
            # (first row of eq. (32) with tau_g = -g_lim), so the engine does not run away
            c = kin.split_matrix()
            tau_e = float(max(0.0, c[0, 0] * dwe + c[0, 1] * a + (1 + p.driveline.eps1) * g_lim))
            engine_limited = True
            dem = model.demand_torques(mode, v, a, tau_e_nm=tau_e, omega_e_rad_s=w_e,
                                       domega_ed_rad_s2=dwe, moving=moving,
                                       charge_limit_w=charge_limit_w)
            tau_g_dem = float(dem.tau_g_nm)
        tau_g = min(max(tau_g_dem, -g_lim), g_lim)
        g_beyond = abs(tau_g_dem) > g_lim + LIMIT_TOLERANCE_NM
    else:
        w_g = tau_g = 0.0
        g_lim = p.generator.max_torque_nm
        g_beyond = False
    tau_m_dem = float(dem.tau_m_nm)
    return LimitedDemand(mode, w_e, w_g, w_m, tau_e, tau_g, min(max(tau_m_dem, -m_lim), m_lim),
                         max(float(dem.tau_b_nm), 0.0), m_lim, g_lim,
                         tau_m_dem > m_lim + LIMIT_TOLERANCE_NM, g_beyond, engine_limited, dem)
