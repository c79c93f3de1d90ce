"""What a mode switch costs: engine starts, engine stops and clutch engagements.

The paper switches modes in no time and at no cost. The plant pays for every switch, so a
planner that is to be followed must see the same costs. This module computes them from the
one model (:class:`~hev_sim_node.model.dynamics.PowertrainModel`, the engine's drag and the
machines' losses) at a step's vehicle speed and acceleration, for the way the project's
planner performs each switch:

- **Engine start** (EV -> power-split at omega_t): CL2 engages with the engine at rest (a
  plastic impact, :meth:`PowertrainModel.switch_mode`), then MG1 brings the engine from the
  speed after the impact to omega_t within one control step, the engine unfuelled (fuel
  cut: it is dragged, -tau_f), while MG2 holds the vehicle on its route. The cost is the
  battery energy of MG1 and of MG2's extra torque, eqs. (32) and (35) along a linear engine
  speed ramp, plus the vehicle file's ``engine.start_fuel_g`` when the engine first fires.
  The start is priced where the planner makes it: it spins the engine up during the EV step
  before the one the DP starts the engine in, so the DP takes that step's speed,
  acceleration and EV drive (``HevDpProblem._modal_stage``, ``stage_batch``), and a start
  the battery cannot give beside that drive within the step is impossible
  (:meth:`SwitchCosts.within_battery`).
- **Engine stop** (power-split -> EV): MG1 brings the engine from omega_s to rest within one
  step, unfuelled; the kinetic energy comes back through MG1, less its losses and the drag.
  A negative cost: energy recovered.
- **Clutch engagement into parallel** from EV: the engine is jerked to k G_rf v by the
  vehicle (plastic impact); MG2 gives back to the vehicle what the impact took from it (the
  energy lost in the clutch plus the engine's new kinetic energy), plus the start fuel when
  the engine fires at that speed.

All quantities are battery energies in J (> 0: drawn from the battery) and fuel in g, and
they broadcast over the engine speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .components import FIRING_FRACTION_OF_IDLE, Components, ElectricMachine
from .dynamics import Mode, PowertrainModel

__all__ = ['SwitchEnergy', 'SwitchCosts']

FloatArray = npt.NDArray[np.float64]

#: time points of the midpoint rule along a spin-up or spin-down
_N_POINTS = 16


@dataclass(frozen=True)
class SwitchEnergy:
    """Battery energy (J, > 0 drawn) and fuel (g) of a switch; arrays broadcast."""

    battery_j: FloatArray
    fuel_g: FloatArray
    feasible: npt.NDArray[np.bool_] | bool = True
    """Whether the battery can deliver the switch within one step beside the drive
    (:meth:`SwitchCosts.within_battery`)."""


class SwitchCosts:
    """Switch costs of one vehicle (model, components).

    Args:
        model: the powertrain model (its consistent coefficients give a11, a12, k).
        components: engine (drag, firing speed) and the machines' losses.
        start_fuel_g: fuel of one start beyond the running fuel (``engine.start_fuel_g``).
    """

    def __init__(self, model: PowertrainModel, components: Components,
                 start_fuel_g: float) -> None:
        self.model = model
        self.components = components
        self.start_fuel_g = float(start_fuel_g)
        d = model.params.driveline
        self._eps1, self._eps2 = d.eps1, d.eps2
        self._i_e = d.inertia_engine_kg_m2
        self._i_r1 = d.inertia_ring1_kg_m2

    def _loss(self, machine: ElectricMachine, tau_nm: npt.ArrayLike,
              omega_rad_s: npt.ArrayLike) -> FloatArray:
        """``machine.loss_w``, the one place the prices evaluate a machine's loss map (a
        subclass may evaluate it compiled, with the same numbers)."""
        return machine.loss_w(tau_nm, omega_rad_s)

    def _ev_motor_torque(self, v: float, a: float) -> float:
        dem = self.model.demand_torques(Mode.EV, v, a, moving=v > 0.0 or a > 0.0)
        return float(dem.tau_m_nm)

    def engine_torque_on_ramp_nm(self, w_rad_s: npt.ArrayLike, fuelled: bool) -> FloatArray:
        """The engine's torque while MG1 changes its speed without asking torque of it: the
        drag below the firing speed; above it, asked to idle (``fuelled``), it fires and
        delivers nothing, else (fuel cut) it is dragged there too."""
        w = np.asarray(w_rad_s, dtype=float)
        drag = -self.components.engine.friction_torque_nm(w)
        return drag * (1.0 - self.fade_in(w)) if fuelled else drag

    def fade_in(self, w_rad_s: npt.ArrayLike) -> FloatArray:
        """The governor's fade-in of a fuelled engine: 0 at the firing speed (95 % of idle),
        1 at idle (:meth:`hev_sim_node.model.simulation.Powertrain.flows` blends the drag into the
        fuelled torque with it)."""
        idle = self.components.engine.idle_speed_rad_s
        w = np.asarray(w_rad_s, dtype=float)
        return np.clip((w - FIRING_FRACTION_OF_IDLE * idle)
                       / ((1.0 - FIRING_FRACTION_OF_IDLE) * idle), 0.0, 1.0)

    def mean_ramp_torque_nm(self, w_from: float, w_to: float) -> float:
        """The mean drag along a linear speed ramp: what the planner puts in the demand
        torques when it spins the engine up or down (the drag all the way, even where a start
        idles past its firing speed, so that a start does not stall below it)."""
        frac = (np.arange(_N_POINTS) + 0.5) / _N_POINTS
        w = np.maximum(w_from + (w_to - w_from) * frac, 0.0)
        return float(self.engine_torque_on_ramp_nm(w, False).mean())

    def _spin(self, v: float, a: float, w_from: npt.ArrayLike, w_to: npt.ArrayLike,
              dt_s: float, fuelled: bool = False) -> tuple[FloatArray, FloatArray]:
        """Battery energy (J) and fuel (g) of MG1 taking the engine from ``w_from`` towards
        ``w_to`` within ``dt_s`` at vehicle speed v and acceleration a, relative to the same
        step in EV, as the planner does it: it holds MG1's and MG2's torques for the step, from
        the demand torques (32) with the engine's mean torque along a linear ramp
        (:meth:`mean_ramp_torque_nm`), and asks the engine for no torque (``fuelled``, a start:
        it idles once past its firing speed; else, a stop, the fuel is cut). The engine speed
        then follows a11 dw_e/dt = tau_e(w_e) + (1+eps1) tau_g - a12 a (eq. 29, first row),
        integrated here (midpoint rule, the engine held at rest once it gets there), with MG1's
        power and MG2's extra power for the ring reaction along it (eq. 35). The battery's
        power limit is not applied here: where the ramp's end would ask more, the plant's
        inverters scale MG1 down and the planner asks it for more torque early in the step
        (:mod:`hev_dp_planner.control.spin_up`), for about the same energy (from standstill to
        idle 9.1 kJ against 8.6 kJ booked here); a spin-up that needs more energy than the
        battery gives beside the drive within the step is impossible
        (:meth:`within_battery`)."""
        w0, w1 = np.broadcast_arrays(np.asarray(w_from, dtype=float),
                                     np.asarray(w_to, dtype=float))
        alpha = (w1 - w0) / dt_s
        frac = (np.arange(_N_POINTS) + 0.5) / _N_POINTS
        ramp = np.maximum(w0[..., None] + (w1 - w0)[..., None] * frac, 0.0)
        # the planner counts the drag along the whole ramp (a start that stalls below the
        # firing speed is worse than one that overshoots its target a little)
        tau_mean = self.engine_torque_on_ramp_nm(ramp, False).mean(axis=-1)
        c = self.model.split_matrix()
        g = self.model.g_rf
        e1 = self._eps1
        tau_g = (c[0, 0] * alpha + c[0, 1] * a - tau_mean) / (1 + e1)            # eq. (32)
        # MG2 makes up for the torque PG1 puts on the ring (eq. 18a at the sun)
        tau_cl = self.model.k * (tau_mean - self._i_e * alpha) - self._i_r1 * g * a
        w_m = self._eps2 * g * v                                              # eq. (15)
        tau_m0 = self._ev_motor_torque(v, a)
        tau_m = tau_m0 - tau_cl / self._eps2
        mot = self.components.motor
        p_m = (tau_m - tau_m0) * w_m + self._loss(mot, tau_m, w_m) - self._loss(mot, tau_m0, w_m)
        return self._integrate(w0, tau_g, a, v, p_m, dt_s, fuelled)

    def _integrate(self, w0: FloatArray, tau_g: FloatArray, a: float | FloatArray,
                   v: float | FloatArray, p_m: FloatArray, dt_s: float,
                   fuelled: bool) -> tuple[FloatArray, FloatArray]:
        """:meth:`_spin`'s integration along the step (midpoint rule, ``_N_POINTS`` steps)
        from the engine speed ``w0``, MG1's torque ``tau_g`` and MG2's extra power ``p_m``
        held: the battery energy and the fuel, each of w0's shape (the reference of the
        compiled integration of ``hev_dp_planner.plan.switch_kernel``)."""
        c = self.model.split_matrix()
        g = self.model.g_rf
        e1 = self._eps1
        gen, eng = self.components.generator, self.components.engine
        h = dt_s / _N_POINTS
        w = w0.astype(float).copy()

        def accel(w_now: FloatArray) -> FloatArray:
            dw = (self.engine_torque_on_ramp_nm(w_now, fuelled) + (1 + e1) * tau_g
                  - c[0, 1] * a) / c[0, 0]
            return np.where((w_now <= 0.0) & (dw < 0.0), 0.0, dw)   # held at rest
        if w.ndim == 0:
            # one point: the model's scalar formulas (loss map and fuel map of a point),
            # one midpoint after the other
            energy = np.zeros(w.shape)
            fuel = np.zeros(w.shape)
            for _ in range(_N_POINTS):
                w_mid0 = np.maximum(w + 0.5 * h * accel(w), 0.0)
                w_g0 = (1 + e1) * w_mid0 - e1 * g * v                         # eq. (16)
                energy += (tau_g * w_g0 + self._loss(gen, tau_g, w_g0) + p_m) * h
                if fuelled:
                    fuel += self.fade_in(w_mid0) * eng.fuel_rate_g_s(w_mid0, 0.0) * h
                w = np.maximum(w + h * accel(w_mid0), 0.0)
            return energy, fuel
        # the speed along the step first (it needs only the engine's torque), then the
        # machines' power and the fuel at all its midpoints at once: the same expressions
        # element by element, summed in the same order as one midpoint after the other
        w_mid = np.empty((_N_POINTS,) + w.shape)
        for i in range(_N_POINTS):
            w_mid[i] = np.maximum(w + 0.5 * h * accel(w), 0.0)
            w = np.maximum(w + h * accel(w_mid[i]), 0.0)
        w_g = (1 + e1) * w_mid - e1 * g * v                                   # eq. (16)
        power = (tau_g * w_g + self._loss(gen, tau_g, w_g) + p_m) * h
        energy = np.zeros(w.shape)
        for i in range(_N_POINTS):
            energy += power[i]
        fuel = np.zeros(w.shape)
        if fuelled:
            burnt = self.fade_in(w_mid) * eng.fuel_rate_g_s(w_mid, 0.0) * h
            for i in range(_N_POINTS):
                fuel += burnt[i]
        return energy, fuel

    def _impact_energy(self, mode_to: Mode, v: float, a: float, dt_s: float) -> float:
        """Battery energy for MG2 to give back what engaging ``mode_to`` from EV took from
        the vehicle (clutch loss plus the rotating parts' new kinetic energy)."""
        if v <= 0.0:
            return 0.0
        sw = self.model.switch_mode(Mode.EV, mode_to, 0.0, v)
        # what it takes to be back at v, in the new mode, from the speeds after the impact
        e_taken = float(self.model.kinetic_energy_j(mode_to, sw.omega_e_rad_s, v)
                        - self.model.kinetic_energy_j(mode_to, sw.omega_e_rad_s, sw.v_m_s))
        if e_taken <= 0.0:
            return 0.0
        g = self.model.g_rf
        w_m = self._eps2 * g * v
        mot = self.components.motor
        tau_m0 = self._ev_motor_torque(v, a)
        d_tau = e_taken / (dt_s * w_m)
        return float(e_taken + (mot.loss_w(tau_m0 + d_tau, w_m) - mot.loss_w(tau_m0, w_m)) * dt_s)

    def engine_start(self, v_m_s: float, a_m_s2: float, omega_to_rad_s: npt.ArrayLike,
                     dt_s: float) -> SwitchEnergy:
        """EV -> power-split at ``omega_to_rad_s`` (array): impact, spin-up, start fuel."""
        w_all = np.asarray(omega_to_rad_s, dtype=float)
        # a grid has few distinct speeds: evaluate each once
        w_to, inverse = np.unique(w_all, return_inverse=True)
        w_after = 0.0
        if v_m_s > 0.0:
            w_after = max(self.model.switch_mode(Mode.EV, Mode.SPLIT, 0.0, v_m_s).omega_e_rad_s,
                          0.0)
        e, fuel = self._spin(v_m_s, a_m_s2, w_after, w_to, dt_s, fuelled=True)
        e = e + self._impact_energy(Mode.SPLIT, v_m_s, a_m_s2, dt_s)
        ok = self.within_battery(e, self.ev_drive_power_w(v_m_s, a_m_s2), dt_s)
        return SwitchEnergy(e[inverse].reshape(w_all.shape),
                            fuel[inverse].reshape(w_all.shape) + self.start_fuel_g,
                            ok[inverse].reshape(w_all.shape))

    def parallel_to_split(self, v_m_s: float, a_m_s2: float, omega_to_rad_s: npt.ArrayLike,
                          dt_s: float, from_fuel_cut: bool) -> SwitchEnergy:
        """Parallel -> power-split at ``omega_to_rad_s``: MG1 takes the engine from k G_rf v
        to the new speed within a step (the start fuel too when it was not fuelled)."""
        w_all = np.asarray(omega_to_rad_s, dtype=float)
        w_to, inverse = np.unique(w_all, return_inverse=True)
        w_par = self.model.parallel_engine_speed_rad_s(v_m_s)
        e, fuel = self._spin(v_m_s, a_m_s2, w_par, w_to, dt_s, fuelled=True)
        ok = self.within_battery(e, self.ev_drive_power_w(v_m_s, a_m_s2), dt_s)
        return SwitchEnergy(e[inverse].reshape(w_all.shape),
                            fuel[inverse].reshape(w_all.shape)
                            + (self.start_fuel_g if from_fuel_cut else 0.0),
                            ok[inverse].reshape(w_all.shape))

    def engine_stop(self, v_m_s: float, a_m_s2: float, omega_from_rad_s: npt.ArrayLike,
                    dt_s: float) -> SwitchEnergy:
        """Power-split at ``omega_from_rad_s`` -> EV: MG1 spins the engine down, unfuelled."""
        w_from = np.asarray(omega_from_rad_s, dtype=float)
        e, _fuel = self._spin(v_m_s, a_m_s2, w_from, 0.0, dt_s)
        return SwitchEnergy(e, np.zeros(w_from.shape))

    def split_speed_change(self, v_m_s: npt.ArrayLike, a_m_s2: npt.ArrayLike,
                           omega_from_rad_s: npt.ArrayLike, omega_to_rad_s: npt.ArrayLike,
                           tau_e_nm: npt.ArrayLike, dt_s: float
                           ) -> tuple[FloatArray, FloatArray, npt.NDArray[np.bool_]]:
        """A power-split step that takes the engine from ``omega_from`` to ``omega_to`` at
        engine torque ``tau_e``, beyond the same step held at ``omega_to`` (what a stage
        table assumes), as the planner commands it: MG1's and MG2's torques held for the
        step from the demand torques (32) with d omega_e/dt = (omega_to - omega_from)/dt, so
        the engine speed ramps linearly (eq. 29, first row).

        The ramp's extra torques are Delta tau_g = a11 alpha / (1+eps1) and Delta tau_m =
        k I_e alpha / eps2 (eqs. 32, 18a). Their mechanical power is linear in the ramping
        speed, so it is integrated exactly; the machines' losses are taken at the ramp's
        midpoint and the fuel rate at two Gauss points of the ramp. Braking and the
        battery's limits are left out (the table's step has them). All arguments broadcast.

        Returns:
            ``(battery_j, fuel_g, feasible)``: the battery energy (J, > 0 drawn) and the fuel
            (g) beyond the held step, and whether MG1 can hold the ramp's torque at both ends
            of the ramp and the battery its mean power.
        """
        # no broadcast up front: what the held step needs has no omega_from dimension
        v, a, w0, w1, tau = (np.asarray(x, dtype=float) for x in (
            v_m_s, a_m_s2, omega_from_rad_s, omega_to_rad_s, tau_e_nm))
        v, a = np.broadcast_arrays(v, a)
        alpha = (w1 - w0) / dt_s
        c = self.model.split_matrix()
        e1, e2 = self._eps1, self._eps2
        g = self.model.g_rf
        tau_g_h = (c[0, 1] * a - tau) / (1 + e1)                               # eq. (32)
        tau_g_r = tau_g_h + c[0, 0] * alpha / (1 + e1)
        tau_cl_h = self.model.k * tau - self._i_r1 * g * a
        tau_m_h = self._ev_motor_torque_array(v, a) - tau_cl_h / e2
        tau_m_r = tau_m_h + self.model.k * self._i_e * alpha / e2
        w_m = e2 * g * v                                                       # eq. (15)
        w_g_mid = (1 + e1) * 0.5 * (w0 + w1) - e1 * g * v                      # eq. (16)
        w_g_to = (1 + e1) * w1 - e1 * g * v
        w_g_from = (1 + e1) * w0 - e1 * g * v
        gen, mot, eng = self.components.generator, self.components.motor, self.components.engine
        e_ramp = (tau_g_r * w_g_mid + self._loss(gen, tau_g_r, w_g_mid)
                  + tau_m_r * w_m + self._loss(mot, tau_m_r, w_m)) * dt_s
        e_held = (tau_g_h * w_g_to + self._loss(gen, tau_g_h, w_g_to)
                  + tau_m_h * w_m + self._loss(mot, tau_m_h, w_m)) * dt_s
        off = 0.5 / np.sqrt(3.0)
        fuel = 0.5 * (eng.fuel_rate_g_s(w0 + (0.5 - off) * (w1 - w0), tau)
                      + eng.fuel_rate_g_s(w0 + (0.5 + off) * (w1 - w0), tau)) * dt_s
        fuel = fuel - eng.fuel_rate_g_s(w1, tau) * dt_s
        lim = np.minimum(gen.max_torque_nm(np.abs(w_g_from)), gen.max_torque_nm(np.abs(w_g_to)))
        # the battery carries the ramp's mean power (the machines' electric power) within its
        # limits
        bat = self.model.params.battery
        p_ramp = e_ramp / dt_s
        carried = (p_ramp <= bat.max_discharge_power_w) & (p_ramp >= -bat.max_charge_power_w)
        battery_j, fuel_g, ok = np.broadcast_arrays(e_ramp - e_held, fuel,
                                                    (np.abs(tau_g_r) <= lim + 1e-9) & carried)
        return battery_j, fuel_g, ok

    def _ev_motor_torque_array(self, v: FloatArray, a: FloatArray) -> FloatArray:
        """:meth:`_ev_motor_torque` on arrays of speeds and accelerations of one shape."""
        dem = self.model.demand_torques(Mode.EV, v, a, moving=(v > 0.0) | (a > 0.0))
        return np.broadcast_to(np.asarray(dem.tau_m_nm, dtype=float), v.shape)

    def parallel_engagement(self, v_m_s: float, a_m_s2: float, dt_s: float,
                            fuelled: bool) -> SwitchEnergy:
        """EV -> parallel: the engine jerked to k G_rf v; start fuel if it fires there."""
        e = self._impact_energy(Mode.PARALLEL, v_m_s, a_m_s2, dt_s)
        return SwitchEnergy(np.asarray(e), np.asarray(self.start_fuel_g if fuelled else 0.0))

    def ev_drive_power_w(self, v_m_s: npt.ArrayLike, a_m_s2: npt.ArrayLike) -> FloatArray:
        """The battery power (W, eq. 35) of the EV drive at vehicle speed v and acceleration
        a: MG2 alone, as :meth:`_spin` counts it."""
        v, a = np.broadcast_arrays(np.asarray(v_m_s, dtype=float),
                                   np.asarray(a_m_s2, dtype=float))
        tau_m0 = (np.asarray(self._ev_motor_torque(float(v), float(a))) if v.ndim == 0
                  else self._ev_motor_torque_array(v, a))
        w_m = self._eps2 * self.model.g_rf * v                                 # eq. (15)
        return np.asarray(tau_m0 * w_m + self.components.motor.loss_w(tau_m0, w_m),
                          dtype=float)

    def within_battery(self, energy_j: npt.ArrayLike, p_drive_w: npt.ArrayLike,
                       dt_s: float) -> npt.NDArray[np.bool_]:
        """Whether the battery, already giving ``p_drive_w`` to the drive, can deliver a
        switch's energy within the step: E <= (P_lim - P_drive) dt with P_lim the discharge
        limit (``battery.max_discharge_power_w``). No MG1 torque can make a spin-up beyond it
        within one step (UDDS t = 403 s: 66 kJ asked of a 12 kW battery)."""
        p_lim = float(self.model.params.battery.max_discharge_power_w)
        e, p = np.broadcast_arrays(np.asarray(energy_j, dtype=float),
                                   np.asarray(p_drive_w, dtype=float))
        return np.asarray(e <= (p_lim - p) * dt_s)
