"""The powertrain as an ODE: right-hand side for ``solve_ivp`` and a stepping integrator.

State x = (omega_e [rad/s], v [m/s], SoC [-], fuel mass [g]); input u = clutch states,
tau_e, tau_g, tau_m, tau_B. The mode follows from the clutches; the plant keeps the state on
the mode's kinematic constraints (EV: omega_e = 0; parallel: omega_e = k G_rf v) and
applies plastic clutch engagement at a mode switch (:meth:`PowertrainModel.switch_mode`).

Vehicle speed never goes negative: at standstill the brake and rolling resistance hold the
vehicle (static friction), so dv/dt is clipped at zero while v <= 0. The engine does not
turn backwards either (omega_e >= 0; its reaction is taken by the engine's friction at rest).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy.integrate import solve_ivp

from .battery import Battery, battery_power_scalar_w
from .components import FIRING_FRACTION_OF_IDLE, Components, load_components
from .dynamics import CoefficientSet, Mode, PowertrainModel, mode_from_clutches
from ..errors import HevModelError, ModeError
from .integrator import StepBudgetError, dopri5_step
from .params import RPM_TO_RAD_S, VehicleParams

__all__ = ['Command', 'IntegrationError', 'PlantState', 'PowerFlows', 'Powertrain',
           'StepResult', 'SubstepFlows']

N_STATE = 4
#: bound on right-hand-side evaluations in one step (a step that needs more is abandoned)
MAX_RHS_PER_STEP = 20000
# augmented accounting integrals (J): machine work in, road load, brake, driveline loss
N_ENERGY = 4
#: zero crossings (v or omega_e reaching 0) one step may have before it is abandoned
MAX_SEGMENTS = 32
#: a speed that starts a segment at 0 counts as crossing zero only below -EVENT_LEVEL
#: (m/s, rad/s): held at 0 it is no crossing
EVENT_LEVEL = 1e-9
#: the fast integrator's trial step in power-split, a fraction of the step (EV and
#: parallel try the whole step first). 1.0 against 0.25 before: 5 % fewer evaluations on
#: NEDC under the DP's commands, and smaller summed SoC errors (docs/benchmarks.md)
FIRST_STEP_SPLIT = 1.0
#: the inverters hold the battery power within this much (W) below its limit
POWER_LIMIT_TOL_W = 1e-6


@dataclass(frozen=True)
class Command:
    """Powertrain input held over an integration step."""

    u_c1: int
    u_c2: int
    tau_e_nm: float
    tau_g_nm: float
    tau_m_nm: float
    tau_b_nm: float

    mode: Mode = field(init=False, repr=False, compare=False)
    """Mode of the clutch pair (checked at construction: an invalid pair raises)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, 'mode', mode_from_clutches(self.u_c1, self.u_c2))

    def as_array(self) -> np.ndarray:
        return np.array([self.u_c1, self.u_c2, self.tau_e_nm, self.tau_g_nm, self.tau_m_nm,
                         self.tau_b_nm], dtype=float)


@dataclass(frozen=True)
class PlantState:
    """Plant state between steps."""

    time_s: float
    mode: Mode
    omega_e_rad_s: float
    v_m_s: float
    soc: float
    fuel_g: float
    clutch_loss_j: float = 0.0
    """Cumulative kinetic energy lost in mode switches."""

    def as_vector(self) -> np.ndarray:
        return np.array([self.omega_e_rad_s, self.v_m_s, self.soc, self.fuel_g])


class PowerFlows(NamedTuple):
    """Instantaneous powers (W) and rates at a state and input (immutable; a named tuple,
    not a frozen dataclass: the right-hand side builds one per evaluation, and a frozen
    dataclass's constructor cost 1.9 us against 0.5 us)."""

    omega_e_rad_s: float
    omega_g_rad_s: float
    omega_m_rad_s: float
    domega_e_rad_s2: float
    dv_m_s2: float
    p_machines_w: float
    """tau_e w_e + tau_g w_g + tau_m w_m (mechanical)."""
    p_road_w: float
    p_brake_w: float
    p_driveline_loss_w: float
    p_batt_w: float
    soc_rate_per_s: float
    fuel_rate_g_s: float


class SubstepFlows(NamedTuple):
    """What a published state needs of the flows at a sub-step (the fast integrator's
    outputs inside a step): the same floats as the :class:`PowerFlows` there, without the
    accelerations and the road, brake and driveline powers that only the integration uses."""

    omega_e_rad_s: float
    omega_g_rad_s: float
    omega_m_rad_s: float
    p_batt_w: float
    fuel_rate_g_s: float


@dataclass(frozen=True)
class StepResult:
    """What one integration step produced."""

    state: PlantState
    flows_end: PowerFlows
    energy_j: np.ndarray
    """Integrals over the step: machine work, road load, brake, driveline loss (J)."""
    n_rhs: int
    states: tuple[PlantState, ...] = ()
    """States at the ``n_out`` output times of the step (the last is ``state``)."""
    flows: tuple[PowerFlows | SubstepFlows, ...] = ()
    """The flows at the output times (the last is ``flows_end``); the fast integrator gives
    :class:`SubstepFlows` (what a published state needs) inside the step."""


def _largest_allowed_factor(e0: float, e_half: float, e1: float) -> float:
    """Factor f in [0, 1] where the excess power crosses zero, from its values at f = 0,
    1/2 and 1 (> 0 at f = 1): the root of the quadratic through them.

    The excess is the machines' power (mechanical, linear in f, plus losses, close to
    quadratic in f) beyond the limit, so the quadratic is nearly exact; a closed form keeps
    the plant's right-hand side smooth and cheap."""
    if e0 > 0.0:
        return 0.0
    a = 2.0 * e1 - 4.0 * e_half + 2.0 * e0
    b = 4.0 * e_half - e1 - 3.0 * e0
    c = e0
    if abs(a) < 1e-12 * (abs(b) + abs(c) + 1.0):
        f = -c / b if b != 0.0 else 0.0
    else:
        disc = max(b * b - 4.0 * a * c, 0.0)
        roots = [(-b + sgn * math.sqrt(disc)) / (2.0 * a) for sgn in (1.0, -1.0)]
        inside = [r for r in roots if 0.0 <= r <= 1.0]
        f = min(inside) if inside else (e0 / (e0 - e1))
    return min(max(f, 0.0), 1.0)


#: a vehicle at rest starts to move only when the net force would accelerate it faster
BREAKAWAY_M_S2 = 0.02
#: speeds below these (1 um/s; 1 urad/s) are rest at the start of a step
_REST_M_S = 1e-6
_REST_RAD_S = 1e-6


class IntegrationError(HevModelError, RuntimeError):
    """A step could not be integrated within the evaluation budget."""


class Powertrain:
    """Model, components and battery together: the plant's physics.

    Args:
        params: the vehicle.
        coefficients: ``'consistent'`` (default) or ``'paper'``.
        components: fitted component models (default: from ``params.fits_file``).
        battery: battery model (default: from ``params.battery``).
        power_limit: let the inverters hold the battery power within its limits (default);
            ``False`` makes a command beyond U_o^2/(4 R_b) an error.
    """

    def __init__(self, params: VehicleParams, coefficients: CoefficientSet = 'consistent',
                 components: Components | None = None, battery: Battery | None = None,
                 power_limit: bool = True) -> None:
        self.params = params
        self.power_limit = power_limit
        self._n_eval = 0
        self._h_last = 0.0
        self.model = PowertrainModel(params, coefficients)
        self.components = components if components is not None else load_components(params)
        base = Path(params.source_path).parent if params.source_path else Path('.')
        self.battery = battery if battery is not None else Battery(params.battery, base)
        self._limits_const: tuple[float, float] | None = None
        if params.battery.model == 'constant':
            dis, chg = self.battery.power_limits_w(0.5 * (params.battery.soc_min
                                                          + params.battery.soc_max))
            self._limits_const = (float(dis), float(chg))

    # ------------------------------------------------------------------ physics
    def _accel(self, mode: Mode, w_e: float, v: float, tau_e: float, tau_g: float,
               tau_m: float, tau_b: float) -> tuple[float, float]:
        """Accelerations with the one-sided constraints v >= 0 and (power-split) omega_e >= 0
        (tau_e 0 in EV, tau_g 0 outside power-split)."""
        model = self.model
        dwe_a, dv_a = model.accelerations_scalar(mode, w_e, v, tau_e, tau_g, tau_m, tau_b)
        dwe, dv = float(dwe_a), float(dv_a)
        if mode == Mode.SPLIT and w_e <= 0.0 and dwe < 0.0:
            # the engine stands still: its friction takes the reaction (no work at rest)
            dwe, dv = 0.0, float(model.split_engine_held_accel(v, tau_g, tau_m, tau_b, True))
        if v <= 0.0 and dv <= BREAKAWAY_M_S2:
            # at rest: brake and rolling resistance hold the vehicle (static friction, which
            # also holds against a net push below BREAKAWAY_M_S2: without it a vehicle at
            # rest whose rolling drag turns the push around once it moves chatters on v = 0)
            dv = 0.0
            if mode == Mode.SPLIT:
                dwe = float(model.split_engine_accel_vehicle_held(tau_e, tau_g))
                if w_e <= 0.0 and dwe < 0.0:
                    dwe = 0.0
            elif mode == Mode.PARALLEL:
                dwe = 0.0
        return dwe, dv

    def _on_constraints(self, mode: Mode, x: np.ndarray) -> tuple[float, float, float]:
        w_e, v, soc = float(x[0]), max(float(x[1]), 0.0), float(x[2])
        if mode == Mode.EV:
            w_e = 0.0
        elif mode == Mode.PARALLEL:
            w_e = self.model.parallel_engine_speed_rad_s(v)
        else:
            w_e = max(w_e, 0.0)
        return w_e, v, soc

    def _fade_in(self, w_e: float) -> float:
        """The governor's fade-in, 0 at the firing speed (95 % of idle) to 1 at idle."""
        w_idle = self.params.engine.idle_speed_rpm * RPM_TO_RAD_S
        lo = FIRING_FRACTION_OF_IDLE * w_idle
        return min(max((w_e - lo) / (w_idle - lo), 0.0), 1.0)

    def _governed_engine_torque_nm(self, w_e: float) -> float:
        """The engine's torque limit at its current speed: it fades out between 97 % and
        100 % of max speed (continuous, no chattering); the fade-in near idle blends the drag
        into the fuelled torque (:meth:`_fade_in`, in :meth:`flows`)."""
        e = self.params.engine
        w_idle, w_max = e.idle_speed_rpm * RPM_TO_RAD_S, e.max_speed_rpm * RPM_TO_RAD_S
        if w_e <= 0.95 * w_idle or w_e >= w_max:
            return 0.0
        curve = self.components.engine.max_torque_scalar_nm(min(max(w_e, w_idle), w_max))
        return curve * min(1.0, (w_max - w_e) / (0.03 * w_max))

    def _power_limits(self, soc: float) -> tuple[float, float]:
        """(max discharge, max charge) in W, cached for the constant battery model."""
        if self._limits_const is not None and \
                self.params.battery.soc_min < soc < self.params.battery.soc_max:
            return self._limits_const
        dis, chg = self.battery.power_limits_w(soc)
        return float(dis), float(chg)

    def power_limited(self, x: np.ndarray, u: Command, p_batt_w: float | None = None
                      ) -> Command:
        """The command the inverters realise: machine torques scaled down together so that
        the battery power stays within [-max_charge, max_discharge] (a common factor on the
        motoring, or the generating, machine torques; both when that is not enough)."""
        mode = u.mode
        w_e, v, soc = self._on_constraints(mode, x)
        s = self.model.speeds(mode, w_e, v)
        tau_g = u.tau_g_nm if mode == Mode.SPLIT else 0.0
        scale = self._power_limit_scales(tau_g, u.tau_m_nm, float(s.omega_g_rad_s),
                                         float(s.omega_m_rad_s), soc, p_batt_w)
        if scale is None:
            return u
        return replace(u, tau_m_nm=u.tau_m_nm * scale[0], tau_g_nm=u.tau_g_nm * scale[1])

    def _power_limit_scales(self, tau_g: float, tau_m: float, w_g: float, w_m: float,
                            soc: float, p_batt_w: float | None
                            ) -> tuple[float, float, float] | None:
        """:meth:`power_limited` with the machine speeds already known (the rhs has them):
        the factors on MG2's and MG1's torques and the battery power with them, or None
        within the limits (tau_g 0 outside power-split)."""
        c = self.components
        p_dis, p_chg = self._power_limits(soc)
        power = p_batt_w if p_batt_w is not None else battery_power_scalar_w(
            tau_m, w_m, tau_g, w_g, c.motor, c.generator)
        if -p_chg <= power <= p_dis:
            return None
        tau_m_nm = tau_m
        motor_w = c.motor.electric_power_scalar_w
        generator_w = c.generator.electric_power_scalar_w
        # every battery power the search asks for, by the factors (the one at full torque is
        # known: no evaluation is made twice); eq. (35) as battery_power_scalar_w sums it
        seen: dict[tuple[float, float], float] = {(1.0, 1.0): power}
        discharging = power > p_dis

        def excess(f: float, m_on: bool, g_on: bool) -> float:
            """Power beyond the limit (W, > 0 is too much) with the chosen machines scaled."""
            key = (f if m_on else 1.0, f if g_on else 1.0)
            value = seen.get(key)
            if value is None:
                value = seen[key] = (motor_w(tau_m_nm * key[0], w_m)
                                     + generator_w(tau_g * key[1], w_g))
            return value - p_dis if discharging else -p_chg - value
        # scale the machines whose mechanical power has the offending sign; if that is not
        # enough, scale both machines together
        # (a machine at standstill counts by its torque, as it would turning forward: the
        # factor must not jump when the vehicle, or MG1, leaves rest)
        m_on = (tau_m_nm * (w_m if w_m != 0.0 else 1.0) > 0.0) == discharging
        g_on = (tau_g * (w_g if w_g != 0.0 else 1.0) > 0.0) == discharging
        if excess(0.0, m_on, g_on) > 0.0:
            m_on = g_on = True
        e0 = excess(0.0, m_on, g_on)
        e1 = excess(1.0, m_on, g_on)
        e_half = excess(0.5, m_on, g_on)
        f = _largest_allowed_factor(e0, e_half, e1)
        # the quadratic is close; secant steps from there (safeguarded by the bracket) make
        # sure the limit holds, never above it, and within POWER_LIMIT_TOL_W below it: the
        # inverters' power is then a smooth function of the state (stopping at "within a few
        # W" made it jump where the quadratic's error changes sign, which the integrator has
        # to resolve with tiny steps)
        if e0 <= 0.0:
            tol = POWER_LIMIT_TOL_W
            target = -0.5 * tol
            e_f = excess(f, m_on, g_on)
            if e_f > 0.0:
                lo, hi, e_hi = 0.0, f, e_f
            else:
                lo, hi, e_hi = f, 1.0, e1
            # the other point of the secant: the sample of the quadratic nearest to f
            # (the first of them on a tie)
            d0, d_half, d1 = abs(0.0 - f), abs(0.5 - f), abs(1.0 - f)
            if d0 <= d_half and d0 <= d1:
                f_b, e_b = 0.0, e0
            elif d_half <= d1:
                f_b, e_b = 0.5, e_half
            else:
                f_b, e_b = 1.0, e1
            f_a, e_a = f, e_f
            for _ in range(30):
                if -tol <= e_a <= 0.0 or e_hi <= 0.0:
                    break
                if e_a != e_b:
                    f_n = f_a - (e_a - target) * (f_a - f_b) / (e_a - e_b)
                else:
                    f_n = 0.5 * (lo + hi)
                if not lo < f_n < hi:
                    f_n = 0.5 * (lo + hi)
                e_n = excess(f_n, m_on, g_on)
                if e_n <= 0.0:
                    lo = f_n
                else:
                    hi, e_hi = f_n, e_n
                f_b, e_b, f_a, e_a = f_a, e_a, f_n, e_n
                if hi - lo <= 1e-15:
                    break
            f = lo
        key = (f if m_on else 1.0, f if g_on else 1.0)
        value = seen.get(key)      # evaluated above (f is a factor the search tried)
        if value is None:
            value = motor_w(tau_m_nm * key[0], w_m) + generator_w(tau_g * key[1], w_g)
        return key[0], key[1], value

    def _operating_point(self, x: np.ndarray | tuple[float, ...], u: Command
                         ) -> tuple[float, float, float, float, float, float, float, float,
                                    float, float, float]:
        """The state on the mode's constraints and what the machines give there:
        (omega_e, v, SoC, tau_e, tau_g, tau_m, omega_g, omega_m, P_b, fuel rate, tau_B), the
        torques after the fuel cut, the governor and the inverters' power limit (tau_e 0 in
        EV, tau_g 0 outside power-split)."""
        mode = u.mode
        w_e, v, soc = self._on_constraints(mode, x)
        fuel = 0.0
        tau_e = 0.0
        if mode != Mode.EV:
            eng = self.components.engine
            if eng.fuelled(w_e, u.tau_e_nm):
                tau_e_max = self._governed_engine_torque_nm(w_e)
                tau_e = fuel_torque = min(u.tau_e_nm, tau_e_max)
                # between the firing speed and idle the governor fades the engine in: the net
                # torque goes from the drag to the fuelled torque (continuous, no chattering)
                fade = self._fade_in(w_e)
                if fade < 1.0:
                    tau_e = fade * tau_e - (1.0 - fade) * eng.friction_torque_scalar_nm(w_e)
                fuel = fade * eng.fuel_rate_scalar_g_s(w_e, fuel_torque)
            else:
                # fuel cut (a negative request) or too slow to fire: the engine is dragged
                tau_e = -eng.friction_torque_scalar_nm(w_e)
        w_g, w_m = self.model.machine_speeds_scalar(mode, w_e, v)
        c = self.components
        tau_g = u.tau_g_nm if mode == Mode.SPLIT else 0.0
        tau_m = u.tau_m_nm
        p_b = battery_power_scalar_w(tau_m, w_m, tau_g, w_g, c.motor, c.generator)   # eq. (35)
        if self.power_limit:
            scale = self._power_limit_scales(tau_g, tau_m, w_g, w_m, soc, p_b)
            if scale is not None:
                tau_m, tau_g, p_b = tau_m * scale[0], tau_g * scale[1], scale[2]
        return w_e, v, soc, tau_e, tau_g, tau_m, w_g, w_m, p_b, fuel, u.tau_b_nm

    def flows(self, x: np.ndarray | tuple[float, ...], u: Command) -> PowerFlows:
        """All powers and rates at state x = (omega_e, v, SoC, fuel) under command u.

        With ``power_limit`` (the default) the inverters keep the battery power within its
        limits (:meth:`power_limited`); without it a command beyond U_o^2/(4 R_b) raises
        :class:`BatteryPowerError`.
        """
        mode = u.mode
        w_e, v, soc, tau_e, tau_g, tau_m, w_g, w_m, p_b, fuel, tau_b = \
            self._operating_point(x, u)
        dwe, dv = self._accel(mode, w_e, v, tau_e, tau_g, tau_m, tau_b)
        p_mach = tau_e * w_e + tau_g * w_g + tau_m * w_m
        p_brake = tau_b * v / self.model.r_tire
        # road load power and the driveline loss of eq. (20) from the propeller-shaft
        # torque the vehicle receives
        p_road, p_loss = self.model.road_and_driveline_scalar(v, dv, tau_b)
        soc_rate = self.battery.soc_rate_checked(p_b, soc)                                # eq. (37)
        return PowerFlows(w_e, w_g, w_m, dwe, dv, p_mach, p_road, p_brake, p_loss, p_b,
                          soc_rate, fuel)

    def substep_flows(self, x: np.ndarray | tuple[float, ...], u: Command) -> SubstepFlows:
        """:meth:`flows`' speeds, battery power and fuel rate at x (the same floats), for a
        published state: no accelerations, road, brake or driveline powers."""
        w_e, _v, soc, _te, _tg, _tm, w_g, w_m, p_b, fuel, _tb = self._operating_point(x, u)
        if not self.power_limit:
            self.battery.soc_rate_checked(p_b, soc)  # beyond U_o^2/(4 R_b) raises, as flows
        return SubstepFlows(w_e, w_g, w_m, p_b, fuel)

    def rhs(self, t: float, x: np.ndarray, u: Command) -> np.ndarray:
        """dx/dt for ``solve_ivp``: x = (omega_e, v, SoC, fuel mass), u held constant.

        Raises:
            BatteryPowerError: the machines ask more than U_o^2/(4 R_b) of the battery.
        """
        f = self.flows(x, u)
        return np.array([f.domega_e_rad_s2, f.dv_m_s2, f.soc_rate_per_s, f.fuel_rate_g_s])

    def _rhs_augmented(self, t: float, y: np.ndarray, u: Command) -> np.ndarray:
        self._n_eval += 1
        if self._n_eval > MAX_RHS_PER_STEP:
            raise IntegrationError(f'integration {t:.3f} s into a step needed more than '
                                   f'{MAX_RHS_PER_STEP} evaluations in one step (stiff or '
                                   'chattering input); the step was abandoned')
        f = self.flows(y[:N_STATE], u)
        return np.array([f.domega_e_rad_s2, f.dv_m_s2, f.soc_rate_per_s, f.fuel_rate_g_s,
                         f.p_machines_w, f.p_road_w, f.p_brake_w, f.p_driveline_loss_w])

    # ------------------------------------------------------------------ stepping
    def enter_mode(self, state: PlantState, mode: Mode) -> PlantState:
        """Apply a mode switch (plastic clutch engagement); no-op for the same mode."""
        if mode == state.mode:
            return state
        sw = self.model.switch_mode(state.mode, mode, state.omega_e_rad_s, state.v_m_s)
        return replace(state, mode=mode, omega_e_rad_s=max(sw.omega_e_rad_s, 0.0),
                       v_m_s=max(sw.v_m_s, 0.0),
                       clutch_loss_j=state.clutch_loss_j + sw.energy_loss_j)

    def _on_mode(self, mode: Mode, y: np.ndarray) -> np.ndarray:
        """Put an integrated state exactly on the mode's constraints (v >= 0, omega_e)."""
        y = y.copy()
        y[1] = max(y[1], 0.0)
        if mode == Mode.EV:
            y[0] = 0.0
        elif mode == Mode.PARALLEL:
            y[0] = self.model.parallel_engine_speed_rad_s(y[1])
        else:
            y[0] = max(y[0], 0.0)
        return y

    def engine_switch_speeds_rad_s(self) -> tuple[float, ...]:
        """Engine speeds where the fuel rate of :meth:`flows` jumps or has a kink (and
        nothing else does): the governor's torque starts at 95 % of idle speed, the engine
        fires from idle speed on, and the fuel map's fit is held beyond its speed range. The
        fast integrator steps onto them instead of resolving them by its error control."""
        w_idle = self.params.engine.idle_speed_rpm * RPM_TO_RAD_S
        engine = self.components.engine
        lo, hi = engine.fit.fuel_speed_domain_rad_s
        return (0.95 * w_idle, w_idle * (1.0 - 1e-9), lo * engine.speed_scale,
                hi * engine.speed_scale)

    def _on_mode_floats(self, mode: Mode, y: tuple[float, ...]) -> tuple[float, ...]:
        """:meth:`_on_mode` for a tuple of floats (the fast integrator's states)."""
        v = y[1] if y[1] > 0.0 else 0.0
        if mode == Mode.EV:
            w_e = 0.0
        elif mode == Mode.PARALLEL:
            w_e = self.model.parallel_engine_speed_rad_s(v)
        else:
            w_e = y[0] if y[0] > 0.0 else 0.0
        if w_e == y[0] and v == y[1]:
            return y
        return (w_e, v) + tuple(y[2:])

    def step(self, state: PlantState, u: Command, dt_s: float, rtol: float = 1e-7,
             atol: float | np.ndarray = 1e-9, max_step: float = math.inf, n_out: int = 1,
             method: str = 'solve_ivp') -> StepResult:
        """Integrate over dt_s with u held; switches mode first when the clutches ask it.

        A zero crossing of the vehicle speed (or of the engine speed in power-split) ends the
        integration segment; the state is put on v = 0 and integration goes on, so the
        speed never goes negative. With ``n_out > 1`` the states at ``dt_s / n_out``
        intervals come from the solver's dense output (one integration for the whole step);
        they are in :attr:`StepResult.states`, the last one being :attr:`StepResult.state`.

        ``method``: ``'solve_ivp'`` (scipy's RK45 with terminal events: the reference) or
        ``'dopri5'`` (:func:`hev_sim_node.model.integrator.dopri5_step`: the same Dormand-Prince
        pair and error norm on Python floats, about 3x faster; every step starts from the
        same trial step, so its result depends on the state, input and step only;
        ``max_step`` does not apply). Both call :meth:`flows` and nothing else of the
        physics.
        """
        if 0.0 < state.v_m_s < _REST_M_S or 0.0 < state.omega_e_rad_s < _REST_RAD_S:
            # round-off above rest (1e-17 to 1e-8 m/s) would arm a zero crossing that the held
            # speed then chatters on: such a speed is rest
            state = replace(state, v_m_s=state.v_m_s if state.v_m_s >= _REST_M_S else 0.0,
                            omega_e_rad_s=(state.omega_e_rad_s
                                           if state.omega_e_rad_s >= _REST_RAD_S else 0.0))
        if method == 'dopri5':
            return self._step_dopri5(state, u, dt_s, rtol, atol, n_out)
        if method != 'solve_ivp':
            raise ValueError(f"method = {method!r}: use 'solve_ivp' or 'dopri5'")
        mode = u.mode
        state = self.enter_mode(state, mode)
        y = np.concatenate([state.as_vector(), np.zeros(N_ENERGY)])
        self._n_eval = 0
        # local time from 0 (the route time of a late step, 1000 s and more, would leave the
        # solver no room near an event at the step's end: its spacing is 1e-13 s there)
        t0 = state.time_s
        t, t_end = 0.0, dt_s
        out_t = [dt_s * (i + 1) / n_out for i in range(n_out)]
        out_y: list[np.ndarray] = []
        n_rhs = 0

        # the crossing levels: 0, or just below 0 for a segment that starts at 0 (a speed
        # held at 0 is no crossing; solve_ivp would report one at once, every segment)
        level = [0.0, 0.0]

        def v_zero(_t, yy, *_a):
            return yy[1] + level[0]
        v_zero.terminal = True
        v_zero.direction = -1

        def we_zero(_t, yy, *_a):
            return yy[0] + level[1] if mode == Mode.SPLIT else 1.0
        we_zero.terminal = True
        we_zero.direction = -1

        for _segment in range(MAX_SEGMENTS + 1):
            if t_end - t <= 1e-12:
                break
            if _segment == MAX_SEGMENTS:
                raise IntegrationError(f'integration at t = {t0 + t:.3f} s: more than '
                                       f'{MAX_SEGMENTS} zero crossings in one step; the step '
                                       'was abandoned')
            level[0] = EVENT_LEVEL if y[1] <= 0.0 else 0.0
            level[1] = EVENT_LEVEL if y[0] <= 0.0 else 0.0
            # start from the step size the last integration ended with (saves scipy's
            # initial-step probe, two rhs evaluations); the error control adapts from there
            first = min(self._h_last, max_step, t_end - t) if self._h_last else None
            # a zero crossing only from above: a speed that already stands at 0 is held there
            # by the right-hand side (an event on it would end every segment at its start)
            events = [ev for ev, live in ((v_zero, y[1] > 0.0),
                                          (we_zero, mode == Mode.SPLIT and y[0] > 0.0)) if live]
            sol = solve_ivp(self._rhs_augmented, (t, t_end), y, args=(u,), method='RK45',
                            rtol=rtol, atol=atol, events=events or None, max_step=max_step,
                            dense_output=n_out > 1, first_step=first)
            n_rhs += sol.nfev
            if sol.t.size >= 2 and sol.status == 0:
                self._h_last = float(np.max(np.diff(sol.t)))
            if sol.status < 0:
                raise IntegrationError(f'integration failed at t = {t0 + t:.3f} s: '
                                       f'{sol.message}')
            t_seg = float(sol.t[-1])
            while n_out > 1 and len(out_y) < n_out - 1 and out_t[len(out_y)] <= t_seg + 1e-12:
                out_y.append(self._on_mode(mode, sol.sol(out_t[len(out_y)])))
            y = sol.y[:, -1].copy()
            t = t_seg
            if sol.status == 1:
                # event: clip the crossing to exactly zero and continue
                for ev, hits in zip(events, sol.t_events):
                    if hits.size:
                        y[1 if ev is v_zero else 0] = 0.0
        y = self._on_mode(mode, y)
        while len(out_y) < n_out:
            out_y.append(y)
        out_y[-1] = y
        states = tuple(replace(state, time_s=t0 + tk, omega_e_rad_s=float(yk[0]),
                               v_m_s=float(yk[1]), soc=float(yk[2]), fuel_g=float(yk[3]))
                       for tk, yk in zip(out_t, out_y))
        flows = tuple(self.flows(yk[:N_STATE], u) for yk in out_y)
        return StepResult(states[-1], flows[-1], y[N_STATE:].copy(), n_rhs, states, flows)

    def _step_dopri5(self, state: PlantState, u: Command, dt_s: float, rtol: float,
                     atol: float | np.ndarray, n_out: int) -> StepResult:
        """:meth:`step` with :func:`hev_sim_node.model.integrator.dopri5_step`."""
        mode = u.mode
        state = self.enter_mode(state, mode)
        n = N_STATE + N_ENERGY
        atol_v = [float(a) for a in np.broadcast_to(np.asarray(atol, dtype=float), (n,))]
        flows = self.flows

        def rhs(y: tuple[float, ...]) -> tuple[tuple[float, ...], PowerFlows]:
            f = flows(y, u)  # type: ignore[arg-type]
            return (f.domega_e_rad_s2, f.dv_m_s2, f.soc_rate_per_s, f.fuel_rate_g_s,
                    f.p_machines_w, f.p_road_w, f.p_brake_w, f.p_driveline_loss_w), f

        def on_mode(y: tuple[float, ...]) -> tuple[float, ...]:
            return self._on_mode_floats(mode, y)

        def out_aux(y: tuple[float, ...]) -> SubstepFlows:
            return self.substep_flows(y, u)
        y0 = on_mode((float(state.omega_e_rad_s), float(state.v_m_s), float(state.soc),
                      float(state.fuel_g), 0.0, 0.0, 0.0, 0.0))
        out_t = [dt_s * (i + 1) / n_out for i in range(n_out)]
        first_h = dt_s * (FIRST_STEP_SPLIT if mode == Mode.SPLIT else 1.0)
        try:
            out_y, out_f, y, f_end, n_rhs = dopri5_step(
                rhs, y0, dt_s, out_t, rtol, atol_v, on_mode, mode == Mode.SPLIT, first_h,
                EVENT_LEVEL, MAX_RHS_PER_STEP, MAX_SEGMENTS,
                # a fuel cut (a negative request) is never fuelled: its fuel rate is 0 at
                # every speed, so there is no level to stop at
                switch_levels=self.engine_switch_speeds_rad_s() if u.tau_e_nm >= 0.0 else (),
                output_aux=out_aux)
        except StepBudgetError as exc:
            raise IntegrationError(f'integration of the step from t = {state.time_s:.3f} s: '
                                   f'{exc}; the step was abandoned') from None
        t0, mode_out, loss = state.time_s, state.mode, state.clutch_loss_j
        states = tuple(PlantState(t0 + tk, mode_out, yk[0], yk[1], yk[2], yk[3], loss)
                       for tk, yk in zip(out_t, out_y))
        return StepResult(states[-1], f_end, np.array(y[N_STATE:]), n_rhs, states,
                          tuple(out_f))

    def initial_state(self, soc: float, v_m_s: float = 0.0, mode: Mode = Mode.EV) -> PlantState:
        """A consistent state at rest (or at speed) in a mode."""
        if not (self.params.battery.soc_min <= soc <= self.params.battery.soc_max):
            raise ModeError(f'initial SoC {soc!r} is outside [{self.params.battery.soc_min}, '
                            f'{self.params.battery.soc_max}] (battery.soc_min/soc_max)')
        w_e = self.model.parallel_engine_speed_rad_s(v_m_s) if mode == Mode.PARALLEL else 0.0
        return PlantState(0.0, Mode(mode), w_e, v_m_s, soc, 0.0, 0.0)
