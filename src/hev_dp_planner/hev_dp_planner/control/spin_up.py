"""Engine spin-ups that the battery's power limit would leave short of idle.

The planner spins the engine up one step before the DP's start, holding MG1's torque for the
step (the plant holds every command's torques). MG1's power then rises with the engine
speed; at standstill or during an EV launch the step's end asks more than the battery's
limit, and the plant's inverters scale MG1 down for the rest of the step. A held torque
sized for a linear ramp to idle (the planned speed) therefore ends the step below idle (UDDS:
100.3 rad/s against 104.7 from standstill): the engine cannot give the next step the torque
the DP planned, and the battery carries that step instead.

A larger MG1 torque reaches the limit earlier and holds the power there for more of the step,
so it ends faster: from standstill the 12 kW of the prototype's battery reach about 115 rad/s
in one second. :class:`SpinUpPreview` finds the smallest such torque: it integrates the step
with the plant's physics (:class:`~hev_sim_node.model.simulation.Powertrain`, the one model,
the plant's integrator and tolerances) from the measured state for a trial command, and
bisects on the engine acceleration asked of the demand torques (30)-(32) until the engine
ends the step just above idle. It looks only at spin-ups that would end below idle: one that
reaches idle keeps the planner's command (a spin-up that reaches idle but not the planned
speed loses little; pushing it to the planned speed under the limit cost more than it gave:
NEDC +0.6 g, see docs/drivable.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from hev_msgs_py.schemas import PlantState, clutches_of
from hev_sim_node.model.dynamics import Mode
from hev_sim_node.model.limited_demand import LimitedDemand
from hev_sim_node.model.params import RPM_TO_RAD_S, VehicleParams
from hev_sim_node.model.components import Components
from hev_sim_node.model.simulation import Command, Powertrain
from hev_sim_node.model.simulation import PlantState as SimState
from hev_sim_node.plant.plant_core import PLANT_ATOL, PLANT_RTOL

__all__ = ['SpinUpPreview', 'IDLE_MARGIN_RAD_S', 'BISECTION_STEPS']

IDLE_MARGIN_RAD_S = 0.25
"""How far above idle a spin-up is to end (the engine is fuelled and gives torque from idle)."""

BISECTION_STEPS = 8
"""Bisection steps on the asked engine acceleration (the last interval: 1/256 of the first)."""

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
    """Spin-ups given a larger MG1 torque than their linear ramp's."""
    _powertrain: Powertrain | None = field(default=None, init=False, repr=False)

    @property
    def idle_rad_s(self) -> float:
        return self.params.engine.idle_speed_rpm * RPM_TO_RAD_S

    def end_speed_rad_s(self, state: PlantState, mode: Mode, tau_e_nm: float,
                        ld: LimitedDemand) -> float:
        """The engine speed at the end of the step from ``state`` under the command made of
        ``tau_e_nm`` and the limited demand's torques (as the plant would apply it)."""
        if self._powertrain is None:
            self._powertrain = Powertrain(self.params, components=self.components)
        u_c1, u_c2 = clutches_of(mode)
        s0 = SimState(0.0, Mode(int(state.mode)), float(state.omega_e_rad_s),
                      max(float(state.v_m_s), 0.0), float(state.soc), 0.0)
        u = Command(u_c1, u_c2, float(tau_e_nm), float(ld.tau_g_nm), float(ld.tau_m_nm),
                    float(ld.tau_b_nm))
        self.previews += 1
        step = self._powertrain.step(s0, u, self.dt_s, rtol=PLANT_RTOL, atol=PLANT_ATOL,
                                     method='dopri5')
        return float(step.state.omega_e_rad_s)

    def demand(self, state: PlantState, tau_e_nm: float, w_from_rad_s: float,
               w_target_rad_s: float, ld: LimitedDemand, demand_at: DemandAt) -> LimitedDemand:
        """The limited demand of a spin-up (power-split, engine asked to idle) that ends the
        step above idle where the battery allows it.

        Args:
            state: the measured state at the step's start.
            tau_e_nm: the engine torque request (0: idle once fired).
            w_from_rad_s: the engine's measured speed.
            w_target_rad_s: the speed the planner spins it up to.
            ld: the planner's demand for the linear ramp to the target.
            demand_at: the demand for another engine acceleration, all else equal.

        Returns:
            ``ld`` when it ends the step at or above idle (or the target, if lower); else
            the demand with the smallest engine acceleration found that does, or the
            largest tried (3 times the ramp's) when none does.
        """
        w_need = min(w_target_rad_s, self.idle_rad_s) + IDLE_MARGIN_RAD_S
        if self.end_speed_rad_s(state, Mode.SPLIT, tau_e_nm, ld) >= w_need:
            return ld
        self.boosted += 1
        span = max(w_target_rad_s - w_from_rad_s, 10.0)
        lo, hi = w_target_rad_s, w_target_rad_s + 3.0 * span    # virtual targets, rad/s
        best = demand_at((hi - w_from_rad_s) / self.dt_s)
        if self.end_speed_rad_s(state, Mode.SPLIT, tau_e_nm, best) < w_need:
            return best
        for _ in range(BISECTION_STEPS):
            mid = 0.5 * (lo + hi)
            trial = demand_at((mid - w_from_rad_s) / self.dt_s)
            if self.end_speed_rad_s(state, Mode.SPLIT, tau_e_nm, trial) >= w_need:
                hi, best = mid, trial
            else:
                lo = mid
        return best
