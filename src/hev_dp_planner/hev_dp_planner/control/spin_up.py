"""Engine spin-ups that end where the next step needs the engine.

The planner spins the engine up one step before the DP's start, holding MG1's torque for the
step (the plant holds every command's torques). Sized for a linear ramp to the target speed,
that torque misses it two ways:

- **Short of idle, at the battery's limit.** MG1's power rises with the engine speed; at
  standstill or in an EV launch the step's end asks more than the battery's 12 kW, and the
  plant's inverters scale MG1 down for the rest of the step: UDDS from standstill ended at
  100.3 rad/s against idle's 104.7, so the engine could not give the next step the torque the
  DP planned, and the battery carried that step. A larger MG1 torque reaches the limit
  earlier and holds the power there for more of the step: from standstill the 12 kW reach
  about 115 rad/s within the second, for about the energy of the ramp the DP books (from
  standstill to idle 9.1 against 8.6 kJ); a start beyond what the battery gives within the
  step is impossible for the DP
  (:meth:`hev_sim_node.model.switching.SwitchCosts.within_battery`).
- **Beyond the target.** The torque includes the engine's drag along the ramp; once the
  engine fires (at 95 % of idle) and idles, the drag is gone and MG1's surplus accelerates
  it on: a start to idle at 24 m/s ended at 174 rad/s, its extra kinetic energy drawn from
  the battery at the limit.

:class:`SpinUpPreview` integrates the step with the plant's physics
(:class:`~hev_sim_node.model.simulation.Powertrain`, the one model, with the plant's
integrator and tolerances) from the measured state for trial commands and searches the
engine acceleration asked of the demand torques (30)-(32) until the engine ends at its
target (or just above idle where the battery allows no more). A spin-up that ends between
idle and the target keeps the planner's command: pushing it on to the target under the limit
cost more than it gave (NEDC +0.6 g, docs/drivable.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from hev_msgs_py.schemas import PlantState, clutches_of
from hev_sim_node.model.dynamics import Mode
from hev_sim_node.model.limited_demand import LimitedDemand
from hev_sim_node.model.params import RPM_TO_RAD_S, VehicleParams
from hev_sim_node.model.components import Components
from hev_sim_node.model.simulation import Command, Powertrain
from hev_sim_node.model.simulation import PlantState as SimState

__all__ = ['SpinUpPreview', 'IDLE_MARGIN_RAD_S', 'OVERSHOOT_TOLERANCE_RAD_S', 'SEARCH_STEPS',
           'SEARCH_TOLERANCE_RAD_S', 'PREVIEW_RTOL', 'PREVIEW_ATOL']

IDLE_MARGIN_RAD_S = 0.25
"""How far above idle a spin-up is to end (the engine is fuelled and gives torque from idle)."""

OVERSHOOT_TOLERANCE_RAD_S = 2.0
"""How far beyond its target a spin-up may end before MG1 is asked for less."""

SEARCH_STEPS = 6
"""Regula-falsi steps on the virtual target (each one preview)."""

SEARCH_TOLERANCE_RAD_S = 1.0
"""A spin-up is aimed at its goal speed (the target, or idle plus the margin) to within this
above it."""

PREVIEW_RTOL = 1e-5
#: absolute tolerances of a preview: omega_e (rad/s), v (m/s), SoC, fuel (g), the energies (J);
#: a preview needs the engine's end speed to a few hundredths of a rad/s, not the SoC to the
#: plant's 1e-11
PREVIEW_ATOL = np.array([1e-3, 1e-5, 1e-7, 1e-5, 1.0, 1.0, 1.0, 1.0])

DemandAt = Callable[[float], LimitedDemand]
"""The limited demand with the given engine acceleration (rad/s^2) asked of MG1."""


@dataclass
class SpinUpPreview:
    """One-step previews of a spin-up with the plant's physics.

    Args:
        params: the vehicle (the plant's).
        components: its component models.
        dt_s: the control step.
    """

    params: VehicleParams
    components: Components
    dt_s: float
    previews: int = field(default=0, init=False)
    """Steps integrated so far (a figure for the benchmarks)."""
    boosted: int = field(default=0, init=False)
    """Spin-ups given a larger MG1 torque than their linear ramp's (battery-limited)."""
    lowered: int = field(default=0, init=False)
    """Spin-ups given a smaller MG1 torque than their linear ramp's (overshooting)."""
    _powertrain: Powertrain | None = field(default=None, init=False, repr=False)

    @property
    def idle_rad_s(self) -> float:
        return self.params.engine.idle_speed_rpm * RPM_TO_RAD_S

    def end_speed_rad_s(self, state: PlantState, tau_e_nm: float, ld: LimitedDemand) -> float:
        """The engine speed at the end of the step from ``state`` under the power-split
        command made of ``tau_e_nm`` and the limited demand's torques (as the plant would
        apply it)."""
        if self._powertrain is None:
            self._powertrain = Powertrain(self.params, components=self.components)
        u_c1, u_c2 = clutches_of(Mode.SPLIT)
        s0 = SimState(0.0, Mode(int(state.mode)), float(state.omega_e_rad_s),
                      max(float(state.v_m_s), 0.0), float(state.soc), 0.0)
        u = Command(u_c1, u_c2, float(tau_e_nm), float(ld.tau_g_nm), float(ld.tau_m_nm),
                    float(ld.tau_b_nm))
        self.previews += 1
        step = self._powertrain.step(s0, u, self.dt_s, rtol=PREVIEW_RTOL, atol=PREVIEW_ATOL,
                                     method='dopri5')
        return float(step.state.omega_e_rad_s)

    def demand(self, state: PlantState, tau_e_nm: float, w_from_rad_s: float,
               w_target_rad_s: float, ld: LimitedDemand, demand_at: DemandAt) -> LimitedDemand:
        """The limited demand of a spin-up (power-split, engine asked to idle) that ends the
        step at its target speed, or at least at idle where the battery does not allow more.

        Args:
            state: the measured state at the step's start.
            tau_e_nm: the engine torque request (0: idle once fired).
            w_from_rad_s: the engine's measured speed.
            w_target_rad_s: the speed the planner spins it up to.
            ld: the planner's demand for the linear ramp to the target.
            demand_at: the demand for another engine acceleration, all else equal.

        Returns:
            - ``ld`` when it ends the step between idle (or the target, if lower) and
              :data:`OVERSHOOT_TOLERANCE_RAD_S` beyond the target;
            - beyond that (the engine, once fired and idling, no longer drags against the
              torque MG1 was given for its drag): the demand with the smallest engine
              acceleration found that still ends at the target (or just above idle);
            - below idle (the battery's limit): the demand with the smallest engine
              acceleration found that reaches idle, or the largest tried (3 times the
              ramp's) when none does.
        """
        w_need = min(w_target_rad_s, self.idle_rad_s) + IDLE_MARGIN_RAD_S
        w_goal = max(w_target_rad_s, w_need)
        w_end = self.end_speed_rad_s(state, tau_e_nm, ld)
        if w_need <= w_end <= w_goal + OVERSHOOT_TOLERANCE_RAD_S:
            return ld

        def end(w_virtual: float) -> tuple[LimitedDemand, float]:
            d = demand_at((w_virtual - w_from_rad_s) / self.dt_s)
            return d, self.end_speed_rad_s(state, tau_e_nm, d)
        # the end speed rises with the virtual target: bracket the goal, then regula falsi
        if w_end > w_goal:
            self.lowered += 1
            hi, f_hi, best = w_target_rad_s, w_end, ld
            lo = w_from_rad_s
            _, f_lo = end(lo)
        else:
            self.boosted += 1
            w_goal = w_need
            lo, f_lo = w_target_rad_s, w_end
            hi = w_target_rad_s + 3.0 * max(w_target_rad_s - w_from_rad_s, 10.0)
            best, f_hi = end(hi)
        if not f_lo < w_goal <= f_hi:
            # no bracket: the demand at the goal's side, else the one that ends faster
            return best if f_hi >= w_goal or f_hi > w_end else ld
        aim = w_goal + 0.5 * SEARCH_TOLERANCE_RAD_S
        side = 0
        for _ in range(SEARCH_STEPS):
            x = hi - (f_hi - aim) * (hi - lo) / (f_hi - f_lo)
            d, f = end(x)
            if w_goal <= f <= w_goal + SEARCH_TOLERANCE_RAD_S:
                return d
            if f >= w_goal:
                hi, f_hi, best = x, f, d
                if side == 1:                      # Illinois: halve the stale end's weight
                    f_lo = aim - 0.5 * (aim - f_lo)
                side = 1
            else:
                lo, f_lo = x, f
                if side == -1:
                    f_hi = aim + 0.5 * (f_hi - aim)
                side = -1
        return best
