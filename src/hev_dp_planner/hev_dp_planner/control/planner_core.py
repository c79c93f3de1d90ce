"""The planner's logic without ROS: from a measured plant state to the next command.

At step k the policy gives the mode and the engine operating point at the measured SoC
(:meth:`PlanResult.lookup`). The machine and brake torques come from the demand-torque
inversion (30)-(32) at the measured speeds: the acceleration that brings the vehicle from
its measured speed to the route speed v_d(k+1) within the step and, in power-split, the
engine acceleration that brings the engine from its measured speed to the planned one
(the engine-speed transient the DP ignores). ``model='baseline'`` uses the one-dimensional
model's demand torque instead, all else equal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hev_msgs_py.schemas import PLAN_MODEL_CODES, PlannedTrajectory, PlantState, PowertrainCommand

from hev_sim_node.model.dynamics import Mode
from hev_sim_node.model.limited_demand import LIMIT_TOLERANCE_NM, LimitedDemand, limited_demand
from hev_sim_node.model.params import RPM_TO_RAD_S

from hev_dp_planner.control.spin_up import SpinUpPreview
from hev_dp_planner.plan.planning import PlannedControl, PlanResult

__all__ = ['PlannerCore', 'MODEL_CODES', 'plan_message']

MODEL_CODES = PLAN_MODEL_CODES   # what model_code means is the message's (hev_msgs_py)


def plan_message(plan: PlanResult) -> PlannedTrajectory:
    """The plan as the PlannedTrajectory record published once (transient-local).

    Row k follows :class:`~hev_msgs_py.schemas.PlanPoint`: ``time_s`` and ``v_m_s`` at the
    start of step k (the route at k dt), ``soc`` at its end.
    """
    soc_end = plan.soc[1:]
    return PlannedTrajectory.from_columns(
        dt_s=plan.problem.dt_s, case_code=int(plan.case or 0),
        model_code=MODEL_CODES[plan.model], soc0=float(plan.soc[0]),
        total_cost_g=plan.total_cost_g,
        time_s=plan.time_s, mode=plan.mode.astype(float), tau_e_nm=plan.tau_e_nm,
        omega_e_rad_s=plan.omega_e_rad_s, tau_m_nm=plan.tau_m_nm, tau_g_nm=plan.tau_g_nm,
        tau_b_nm=plan.tau_b_nm, soc=np.clip(soc_end, 0.0, 1.0), cost_g=plan.cost_g,
        v_m_s=plan.v_m_s[:-1])


@dataclass
class PlannerCore:
    """Commands from the DP policy and the demand-torque inversion."""

    plan: PlanResult
    sync_tolerance_rad_s: float = 10.0
    """Engine speed error below which the planner lets a clutch engage or power-split end."""
    engine_lookahead: bool = True
    """When the policy wants EV now and power-split at the next step, spin the engine up
    (or keep it turning) at the next step's speed without torque instead of stopping it."""

    drift_correction: bool = True
    """Hold the terminal window in closed loop: look the policy up at the measured SoC
    shifted by the drift expected until the end of the route, the mean per step of what the
    plant's SoC did beyond what the DP's table said for the controls applied so far, times
    the steps left (:meth:`effective_soc`)."""

    spin_up_preview: bool = True
    """Give a spin-up that the battery's limit would leave below idle a larger MG1 torque,
    found on one-step previews of the plant's physics
    (:class:`~hev_dp_planner.control.spin_up.SpinUpPreview`)."""

    def __post_init__(self) -> None:
        self.problem = self.plan.problem
        self.params = self.problem.params
        self.model = self.problem.model          # exact or baseline demand torques
        self.exact = self.problem.exact
        self.components = self.problem.components
        self.lookups_failed = 0
        self.last_lookup: PlannedControl | None = None
        self.last_state_index = 0
        self.sync_steps = 0
        self.lookahead_steps = 0
        self.drift_sum = 0.0           # sum of (plant SoC change - table SoC change)
        self.drift_steps = 0
        self._expect: tuple[int, float, float] | None = None   # step, SoC, table change
        self.spin_up = SpinUpPreview(self.params, self.components, self.problem.dt_s)

    def _observe(self, k: int, soc: float) -> None:
        """Book what the plant's SoC did over the last step against the table's change (a
        second look-up of the same step, from a measured state after a predicted one, books
        nothing more)."""
        if self._expect is not None and self._expect[0] == k - 1:
            self.drift_sum += (soc - self._expect[1]) - self._expect[2]
            self.drift_steps += 1
        elif self._expect is not None and k < self._expect[0]:
            self.drift_sum, self.drift_steps = 0.0, 0      # the plant restarted
        self._expect = None

    def effective_soc(self, k: int, soc: float) -> float:
        """The SoC the policy is looked up at: the measured one plus the drift per step seen
        so far times the steps left (none before a few steps are seen)."""
        if not self.drift_correction or self.drift_steps < 10:
            return soc
        return soc + self.drift_sum / self.drift_steps * (self.n_steps - k)

    @property
    def booked(self) -> tuple[int, float, float] | None:
        """What the last command expects of its step, as the drift correction books it:
        ``(step, SoC at its start, the tables' SoC change over it)`` (a start spun up one
        step early included), or None when the look-up failed."""
        return self._expect

    @property
    def n_steps(self) -> int:
        return self.plan.n_steps

    def _clip_soc(self, soc: float) -> float:
        return min(max(float(soc), self.plan.grid.soc_min), self.plan.grid.soc_max)


    def command(self, state: PlantState) -> PowertrainCommand | None:
        """The command for step ``state.step_index``; None once the route is done."""
        k = int(state.step_index)
        if k >= self.n_steps:
            return None
        p = self.params
        dt = self.problem.dt_s
        eng = self.components.engine
        d_now = self.problem.discrete_state_of(int(state.mode), float(state.tau_e_nm),
                                               float(state.omega_e_rad_s))
        self._observe(k, float(state.soc))
        soc_eff = self._clip_soc(self.effective_soc(k, float(state.soc)))
        pc = self.plan.lookup(k, soc_eff, d_now, soft=True)
        if pc is not None and pc.control_index >= 0:
            self._expect = (k, float(state.soc),
                            self.plan.soc_change(k, pc.control_index, soc_eff, d_now))
        self.last_lookup = pc
        self.last_state_index = d_now
        brake_only = pc is not None and pc.friction_brake_only
        if pc is None:
            # no control keeps the window reachable from here: follow the planned trajectory
            self.lookups_failed += 1
            mode = Mode(int(self.plan.mode[k]))
            tau_e_plan, w_e_plan = float(self.plan.tau_e_nm[k]), float(self.plan.omega_e_rad_s[k])
        else:
            mode, tau_e_plan, w_e_plan = pc.mode, pc.tau_e_nm, pc.omega_e_rad_s
        v = max(float(state.v_m_s), 0.0)
        w_e_meas = float(state.omega_e_rad_s) if int(state.mode) == Mode.SPLIT else 0.0
        idle = p.engine.idle_speed_rpm * RPM_TO_RAD_S
        spin_up = False       # MG1 spins the engine up before it fires
        spin_down = False     # MG1 brings the engine to the next mode's speed, fuel cut
        if self.engine_lookahead and mode == Mode.EV and k + 1 < self.n_steps:
            # the DP starts and stops the engine in no time; the plant needs about a step
            # for MG1 to spin it up (no engine torque below idle) and returns its kinetic
            # energy only partly. If the policy wants power-split again at the next step,
            # bring the engine to (or keep it at) that step's speed now, without torque: it
            # then delivers on time, and an EV gap of one step costs no stop and restart
            # EV is control 0 of every stage table
            nxt = self.plan.lookup(k + 1, self._clip_soc(
                soc_eff + self.plan.soc_change(k, 0, soc_eff, d_now)), Mode.EV)
            if nxt is not None and nxt.mode == Mode.SPLIT and nxt.omega_e_rad_s >= idle:
                self.lookahead_steps += 1
                mode, tau_e_plan, w_e_plan, spin_up = Mode.SPLIT, 0.0, nxt.omega_e_rad_s, True
                if self._expect is not None:
                    # the start the DP books at step k + 1 is spent now
                    k0, soc0, change = self._expect
                    self._expect = (k0, soc0, change + self.plan.start_soc_change(
                        k + 1, nxt.control_index, soc_eff))
        if int(state.mode) == Mode.SPLIT and mode != Mode.SPLIT:
            # leaving power-split: first bring the engine to the speed the next mode imposes
            # (0 in EV, k G_rf v in parallel) with MG1, so the clutch does not dissipate the
            # engine's and MG1's kinetic energy; the policy's mode follows one step later
            target = 0.0 if mode == Mode.EV else self.exact.parallel_engine_speed_rad_s(v)
            if abs(w_e_meas - target) > self.sync_tolerance_rad_s:
                self.sync_steps += 1
                mode, tau_e_plan, w_e_plan, spin_down = Mode.SPLIT, 0.0, target, True
        v_next = float(self.problem.cycle.speed_m_s[k + 1])
        a = (v_next - v) / dt
        moving = v > 0.0 or v_next > 0.0
        dwe = 0.0
        if mode == Mode.EV:
            tau_e = tau_e_cmd = w_e = 0.0
        else:
            if mode == Mode.PARALLEL:
                w_e = self.exact.parallel_engine_speed_rad_s(v)
            else:
                w_e = w_e_meas
                dwe = (w_e_plan - w_e_meas) / dt
            ramp = self.problem.switch_costs.mean_ramp_torque_nm
            target = w_e_plan if mode == Mode.SPLIT else w_e
            if spin_down or tau_e_plan < 0.0:
                # fuel cut: the negative request tells the plant to cut the fuel; the demand
                # torques count the drag along the step's speed ramp
                tau_e = tau_e_cmd = min(ramp(w_e, target), -1e-3)
            elif spin_up or not eng.fuelled(w_e, tau_e_plan):
                # too slow to fire yet: MG1 spins it against its drag; asked to idle, it
                # fires on its own once past its firing speed
                tau_e, tau_e_cmd = min(ramp(w_e, target), -1e-3), 0.0
            else:
                tau_e = tau_e_cmd = min(tau_e_plan, float(eng.max_torque_nm(w_e)))
        # the DP may brake with the friction brake alone (regeneration is optional): then no
        # charging at all
        charge_limit = 0.0 if brake_only and mode == Mode.EV else p.battery.max_charge_power_w
        # the demand at the step's mean speed, where the DP's tables take it (the torques are
        # held for the step; the charge limit binds on the mean power, not the first
        # instant's); a spin-down's MG1 power at the ramp's mean engine speed: its speed
        # falls through 0, so at the first instant it would leave no charge to MG2
        v_mean = 0.5 * (v + v_next)
        w_eval = max(w_e + 0.5 * dwe * dt, 0.0) if spin_down else w_e

        def demand_at(dwe_rad_s2: float, w_at: float = w_eval) -> LimitedDemand:
            # speeds, demand torques (30)-(32) and the machine limits in one place; MG1
            # unable to hold the engine torque at its speed lowers the engine torque to what
            # it can react
            return limited_demand(self.model, mode, v_mean, a, tau_e_nm=tau_e,
                                  omega_e_rad_s=w_at, domega_e_rad_s2=dwe_rad_s2,
                                  moving=moving, charge_limit_w=charge_limit,
                                  engine_within_generator=True)
        ld = demand_at(dwe)
        if spin_down and abs(ld.tau_g_nm) > p.generator.max_torque_at(
                self.exact.generator_speed_rad_s(w_e, v)) + LIMIT_TOLERANCE_NM:
            # MG1's limit at its speed now (a fast MG1 in its constant-power range): the
            # plant takes no more, so the torques as at the step's first instant
            ld = demand_at(dwe, w_e)
        if spin_up and self.spin_up_preview:
            ld = self.spin_up.demand(state, tau_e_cmd, w_e, w_e_plan, ld, demand_at)
        if ld.engine_limited:
            tau_e_cmd = ld.tau_e_nm
        return PowertrainCommand.for_mode(
            mode, step_index=k, tau_e_nm=float(tau_e_cmd), omega_e_ref_rad_s=float(w_e_plan),
            tau_g_nm=float(ld.tau_g_nm), tau_m_nm=float(ld.tau_m_nm),
            tau_b_nm=float(ld.tau_b_nm))
