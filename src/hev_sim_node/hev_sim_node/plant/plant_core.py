"""The plant's logic without ROS: command validation, holding, safe command, stepping.

The node (:mod:`hev_sim_node.plant.plant_node`) wires parameters, topics and timers to this class;
the physics is :class:`hev_sim_node.model.simulation.Powertrain`.

Command rules (documented in the README):

- A message that does not decode (wrong schema label or version, wrong length, NaN/inf, a
  clutch pair that is no mode, a negative brake) is rejected and counted by reason.
- A command whose torque exceeds what the machine could give at any speed (engine above
  ``engine.max_torque_nm`` in either direction, MG1/MG2 beyond ``max_torque_nm``) is
  rejected and counted in ``rejected_torque_limit``. A negative engine request is a fuel
  cut: the engine is not fuelled and its drag acts (:meth:`Powertrain.flows`).
- A command for a step already run (``step_index`` below the plant's) is rejected as stale;
  so is one for a step ``max_lookahead_steps`` or more ahead (both in
  ``rejected_stale_step``). The plant keeps at most one command per step (the last one
  received before the step starts wins), so at most ``max_lookahead_steps`` commands wait,
  whatever a controller sends.
- When its step starts, a command is checked against the speed-dependent limits at the
  plant's current speeds (in the command's mode): a torque beyond the limit by more than
  ``LIMIT_TOL_REL`` of it plus ``LIMIT_TOL_NM`` rejects it (``rejected_torque_limit``) and
  the step runs as one without a command. (An engine below its firing speed does not fire:
  it is dragged, whatever it is asked, and not rejected.) Within that tolerance the torques
  are clamped to the limits (``clamped_commands``), and the inverters keep the battery
  within its power limits.
- A step without a command for it holds the last accepted command and counts a miss. After
  ``hold_timeout_s`` of simulated time without any accepted command, the plant applies the
  safe command: EV, no machine torque, the friction brake decelerating the vehicle at
  ``safe_decel_m_s2`` until it stands still. ``safe_steps`` counts the steps that ran under
  it (in real-time pacing: the steps during which it was applied at any sub-step).
- Real-time pacing only: a command for the step just left (``step_index - 1``), newer than the
  applied one, is accepted as late when the node says it came within its grace time
  (``offer(cmd, late_ok=True)``; counted in ``late_commands``, not rejected): it acts from the
  next sub-step until the command of the running step arrives. Its own step still counts a
  miss.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from hev_msgs_py.errors import SchemaError
from hev_msgs_py.schemas import PlantState as PlantStateMsg
from hev_msgs_py.schemas import PowertrainCommand, rejection_counter

from ..model.cycles import DriveCycle
from ..model.dynamics import Mode, clutches_of
from ..errors import HevModelError
from ..model.params import VehicleParams
from ..model.simulation import Command, PlantState, Powertrain

__all__ = ['PlantCore', 'PlantCounters', 'SAFE_DECEL_M_S2', 'MAX_LOOKAHEAD_STEPS', 'PLANT_ATOL',
           'PLANT_RTOL', 'LIMIT_TOL_REL', 'LIMIT_TOL_NM']

SAFE_DECEL_M_S2 = 2.0
MAX_LOOKAHEAD_STEPS = 10
"""Commands are kept for the plant's step and the next MAX_LOOKAHEAD_STEPS - 1 steps."""
LIMIT_TOL_REL = 0.05
LIMIT_TOL_NM = 1.0
"""A torque beyond its limit at the current speed by more than LIMIT_TOL_REL * limit +
LIMIT_TOL_NM is rejected; up to that it is clamped (the speeds move within a step)."""
#: relative tolerance of the plant's integration (with the dopri5 integrator taken on the
#: speeds and on what a step adds to SoC, fuel and the energies)
PLANT_RTOL = 1e-8
#: absolute tolerances: omega_e (rad/s), v (m/s), SoC, fuel (g), then the energy integrals (J)
PLANT_ATOL = np.array([1e-4, 1e-7, 1e-11, 1e-8, 1e-2, 1e-2, 1e-2, 1e-2])
_TORQUE_TOL = 1e-6


def _clip(x: float, lo: float, hi: float) -> float:
    """``float(np.clip(x, lo, hi))`` for Python floats (lo <= hi)."""
    return float(min(max(x, lo), hi))


@dataclass
class PlantCounters:
    """Rejections by reason and missed steps (cumulative)."""

    rejected_bad_schema: int = 0
    rejected_nonfinite: int = 0
    rejected_bad_clutch: int = 0
    rejected_torque_limit: int = 0
    rejected_stale_step: int = 0
    missed_commands: int = 0
    accepted_commands: int = 0
    clamped_commands: int = 0
    safe_steps: int = 0
    abandoned_steps: int = 0
    """Advances that failed and ran again on the safe command (:meth:`PlantCore.run_or_safe`)."""
    engine_starts: int = 0
    """Steps that began with the engine fuelled after one without (each adds the vehicle's
    ``engine.start_fuel_g``)."""
    late_commands: int = 0
    """Real-time pacing: commands for the step just left, accepted within the grace time."""
    pending_max: int = 0
    """The most commands that ever waited at once (bounded by max_lookahead_steps)."""
    commands_mid_step: int = 0
    """Real-time pacing: commands for the running step taken after it had begun (they act
    from the next sub-step; one sent ahead of its step is there when the step begins)."""

    @property
    def rejected_commands(self) -> int:
        return (self.rejected_bad_schema + self.rejected_nonfinite + self.rejected_bad_clutch
                + self.rejected_torque_limit + self.rejected_stale_step)


@dataclass
class PlantCore:
    """Plant state, command handling and integration over control steps and sub-steps.

    Args:
        params: the vehicle.
        cycle: the route (its duration sets the number of control steps).
        soc0: initial state of charge.
        control_dt_s: control step (the DP's dt, 1 s).
        substeps: integration/publication sub-steps per control step (10 for 10 Hz).
        coefficients: model variant.
        hold_timeout_s: simulated time without an accepted command before the safe command.
        max_lookahead_steps: commands for steps this far ahead or more are rejected.
    """

    params: VehicleParams
    cycle: DriveCycle
    soc0: float = 0.6
    control_dt_s: float = 1.0
    substeps: int = 10
    coefficients: str = 'consistent'
    hold_timeout_s: float = 3.0
    safe_decel_m_s2: float = SAFE_DECEL_M_S2
    max_lookahead_steps: int = MAX_LOOKAHEAD_STEPS
    rtol: float = PLANT_RTOL
    """Relative tolerance of the integration (absolute ones: :attr:`atol`)."""
    integrator: str = 'dopri5'
    """:meth:`Powertrain.step` method: 'dopri5' (fast) or 'solve_ivp' (the reference)."""
    atol: np.ndarray = field(default_factory=lambda: PLANT_ATOL.copy())
    powertrain: Powertrain = field(init=False)
    state: PlantState = field(init=False)
    counters: PlantCounters = field(default_factory=PlantCounters, init=False)
    step_index: int = field(default=0, init=False)
    substep_index: int = field(default=0, init=False)
    last_command: PowertrainCommand | None = field(default=None, init=False)
    last_accept_time_s: float = field(default=0.0, init=False)
    pending: dict[int, PowertrainCommand] = field(default_factory=dict, init=False)
    applied: Command = field(init=False)
    last_flows: object = field(default=None, init=False)
    substep_flows: list = field(default_factory=list, init=False)
    """Power flows at the states the last advance returned (one per state)."""
    _ahead: list = field(default_factory=list, init=False, repr=False)
    """advance_substep: (state, flows) of the rest of the step, integrated with ..."""
    _ahead_command: Command | None = field(default=None, init=False, repr=False)
    """... this command."""
    _engine_fuelled: bool = field(default=False, init=False, repr=False)
    _safe_counted_step: int = field(default=-1, init=False, repr=False)
    """apply_latest: the last step counted in ``safe_steps`` (each step at most once)."""

    def __post_init__(self) -> None:
        if self.substeps < 1:
            raise ValueError(f'substeps = {self.substeps!r}: must be at least 1')
        if not (self.control_dt_s > 0 and math.isfinite(self.control_dt_s)):
            raise ValueError(f'control_dt_s = {self.control_dt_s!r}: must be a positive number')
        if not (isinstance(self.max_lookahead_steps, int) and self.max_lookahead_steps >= 1):
            raise ValueError(f'max_lookahead_steps = {self.max_lookahead_steps!r}: must be an '
                             'integer >= 1')
        if not (self.hold_timeout_s >= 0 and math.isfinite(self.hold_timeout_s)):
            raise ValueError(f'hold_timeout_s = {self.hold_timeout_s!r}: must be a finite '
                             'number >= 0')
        self.powertrain = Powertrain(self.params, coefficients=self.coefficients)  # type: ignore[arg-type]
        v0 = float(self.cycle.speed_m_s[0])
        self.state = self.powertrain.initial_state(self.soc0, v0)
        self.applied = Command(0, 0, 0.0, 0.0, 0.0, 0.0)
        self.n_steps = int(round(self.cycle.duration_s / self.control_dt_s))

    # ------------------------------------------------------------------ commands
    @property
    def done(self) -> bool:
        return self.step_index >= self.n_steps

    def reject(self, error: SchemaError) -> str:
        """Count a message that did not decode; returns the counter's name."""
        name = rejection_counter(error)
        setattr(self.counters, name, getattr(self.counters, name) + 1)
        return name

    def offer(self, cmd: PowertrainCommand, late_ok: bool = False) -> str | None:
        """Validate a decoded command; returns None when accepted, else the reason counted.

        ``late_ok`` (real-time pacing, within the node's grace time): a command for the step
        just left is accepted as late (``late_commands``) when it is newer than the applied
        one; otherwise it is stale like any other past step."""
        k = self.step_index
        late = (late_ok and cmd.step_index == k - 1
                and (self.last_command is None or cmd.step_index > self.last_command.step_index))
        if not (late or k <= cmd.step_index < k + self.max_lookahead_steps):
            self.counters.rejected_stale_step += 1
            return 'rejected_stale_step'
        p = self.params
        # a negative engine request is a fuel cut (the engine is dragged): any size will do
        if not (-p.engine.max_torque_nm - _TORQUE_TOL <= cmd.tau_e_nm
                <= p.engine.max_torque_nm + _TORQUE_TOL
                and abs(cmd.tau_g_nm) <= p.generator.max_torque_nm + _TORQUE_TOL
                and abs(cmd.tau_m_nm) <= p.motor.max_torque_nm + _TORQUE_TOL):
            self.counters.rejected_torque_limit += 1
            return 'rejected_torque_limit'
        self.pending[cmd.step_index] = cmd
        self.counters.accepted_commands += 1
        if late:
            self.counters.late_commands += 1
        if len(self.pending) > self.counters.pending_max:
            self.counters.pending_max = len(self.pending)
        return None

    def has_command_for(self, k: int) -> bool:
        return k in self.pending

    def _limits(self, mode: Mode) -> tuple[float, float, float]:
        """Engine, MG1 and MG2 torque limits (Nm) at the current speeds in ``mode``."""
        p, s = self.params, self.state
        speeds = self.powertrain.model.speeds(mode, s.omega_e_rad_s, s.v_m_s)
        w_e, w_g, w_m = (float(speeds.omega_e_rad_s), float(speeds.omega_g_rad_s),
                         float(speeds.omega_m_rad_s))
        e_lim = 0.0 if mode == Mode.EV else \
            float(self.powertrain.components.engine.max_torque_nm(w_e))
        g_lim = float(p.generator.max_torque_at(w_g)) if mode == Mode.SPLIT else 0.0
        return e_lim, g_lim, float(p.motor.max_torque_at(w_m))

    def _beyond_limits(self, cmd: PowertrainCommand,
                       limits: tuple[float, float, float] | None = None) -> bool:
        """A torque that acts in the command's mode exceeds its limit at the current speed by
        more than the tolerance (the engine in parallel and power-split while it fires, MG1 in
        power-split, MG2 always). An engine below idle (or above its maximum speed) does not
        fire: its torque request is clamped to 0, not rejected, so a controller may ask for
        torque while MG1 is still spinning the engine up."""
        mode = cmd.mode
        e_lim, g_lim, m_lim = self._limits(mode) if limits is None else limits

        def over(value: float, limit: float) -> bool:
            return abs(value) > limit * (1.0 + LIMIT_TOL_REL) + LIMIT_TOL_NM
        return ((mode != Mode.EV and e_lim > 0.0 and over(cmd.tau_e_nm, e_lim))
                or (mode == Mode.SPLIT and over(cmd.tau_g_nm, g_lim))
                or over(cmd.tau_m_nm, m_lim))

    def _clamped(self, cmd: PowertrainCommand,
                 limits: tuple[float, float, float] | None = None) -> Command:
        """Torques within the speed-dependent limits at the current speeds."""
        mode = cmd.mode
        e_lim, g_lim, m_lim = self._limits(mode) if limits is None else limits
        if mode == Mode.EV:
            tau_e = 0.0
        elif cmd.tau_e_nm < 0.0:
            tau_e = float(cmd.tau_e_nm)      # a fuel cut: the engine is dragged (Powertrain)
        else:
            tau_e = _clip(cmd.tau_e_nm, 0.0, e_lim)
        tau_g = _clip(cmd.tau_g_nm, -g_lim, g_lim) if mode == Mode.SPLIT else 0.0
        tau_m = _clip(cmd.tau_m_nm, -m_lim, m_lim)
        out = Command(cmd.u_c1, cmd.u_c2, tau_e, tau_g, tau_m, float(cmd.tau_b_nm))
        if (tau_e, tau_g, tau_m) != (cmd.tau_e_nm if mode != Mode.EV else 0.0,
                                     cmd.tau_g_nm if mode == Mode.SPLIT else 0.0, cmd.tau_m_nm):
            self.counters.clamped_commands += 1
        return out

    def safe_command(self) -> Command:
        """EV, no machine torque, brake at safe_decel_m_s2 until standstill."""
        v = self.state.v_m_s
        if v <= 0.0:
            return Command(0, 0, 0.0, 0.0, 0.0, 0.0)
        tau_b = self.params.body.mass_kg * self.safe_decel_m_s2 * self.params.body.tire_radius_m
        return Command(0, 0, 0.0, 0.0, 0.0, tau_b)

    def _take(self, cmd: PowertrainCommand) -> bool:
        """Make a waiting command the applied one (clamped at the current speeds); False
        (and counted in ``rejected_torque_limit``) when it is beyond the limits there."""
        limits = self._limits(cmd.mode)
        if self._beyond_limits(cmd, limits):
            self.counters.rejected_torque_limit += 1
            return False
        self.last_command = cmd
        self.last_accept_time_s = self.state.time_s
        self.applied = self._clamped(cmd, limits)
        return True

    def _hold_expired(self) -> bool:
        """No command yet, or none accepted for ``hold_timeout_s``: time for the safe command."""
        return self.last_command is None or \
            self.state.time_s - self.last_accept_time_s >= self.hold_timeout_s

    def begin_step(self) -> Command:
        """Choose the command of the step about to run; counts a miss when there is none."""
        k = self.step_index
        cmd = self.pending.pop(k, None)
        for old in [i for i in self.pending if i < k]:
            del self.pending[old]
        if cmd is None or not self._take(cmd):
            self.counters.missed_commands += 1
            if self._hold_expired():
                self.counters.safe_steps += 1
                self.applied = self.safe_command()
            else:
                self.applied = self._clamped(self.last_command)
        self._count_engine_start()
        return self.applied

    def _count_engine_start(self) -> None:
        """An engine that is fuelled at the start of this step and was not at the start of
        the last one has started: count it and burn the start fuel (``engine.start_fuel_g``)."""
        u, s = self.applied, self.state
        fuelled = (u.mode != Mode.EV and u.tau_e_nm >= 0.0
                   and s.omega_e_rad_s >= self.powertrain.components.engine.firing_speed_rad_s)
        if fuelled and not self._engine_fuelled:
            self.counters.engine_starts += 1
            self.state = replace(s, fuel_g=s.fuel_g + self.params.engine.start_fuel_g)
        self._engine_fuelled = fuelled
    def end_step(self) -> bool:
        """Real-time pacing, after the sub-step that ended a step: count a miss when no valid
        command for that step arrived during it (the last one held, or the safe command). A
        command that came during the step's last sub-step is no miss: it acts from the next
        sub-step, as every command does. The last step of the route counts too. So with one
        command per step, every miss is a command that came late (``late_commands``), one
        that came too late (``rejected_stale_step``) or none. Returns True for a miss."""
        ended = self.step_index - 1
        if ended in self.pending or (self.last_command is not None
                                     and self.last_command.step_index >= ended):
            return False
        self.counters.missed_commands += 1
        return True

    def apply_latest(self) -> None:
        """Real-time pacing: the newest waiting command up to the running step (a late one
        for the step just left included) takes effect now; without one, the last is held, or
        the safe command applied once ``hold_timeout_s`` has passed (counted in
        ``safe_steps``, once per step)."""
        k = self.step_index
        ready = [i for i in self.pending if i <= k]
        if ready:
            cmd = self.pending.pop(max(ready))
            for old in ready:
                self.pending.pop(old, None)
            if self._take(cmd):
                if self.substep_index > 0:
                    self.counters.commands_mid_step += 1
                return
        if self._hold_expired():
            self.applied = self.safe_command()
            if self._safe_counted_step != k:
                self._safe_counted_step = k
                self.counters.safe_steps += 1

    # ------------------------------------------------------------------ stepping
    def advance_substep(self) -> PlantState:
        """Integrate one sub-step with the applied command; returns the new state.

        The rest of the control step is integrated in one solve (as :meth:`advance_step`
        does) and handed out a sub-step at a time; when the applied command changes mid-step
        the rest is dropped and integrated again from the current state, so a command takes
        effect at the next sub-step. Two solves per step instead of ``substeps``."""
        if not self._ahead or self._ahead_command != self.applied:
            remaining = self.substeps - self.substep_index
            dt = self.control_dt_s * remaining / self.substeps
            res = self.powertrain.step(self.state, self.applied, dt, rtol=self.rtol,
                                       atol=self.atol, n_out=remaining,
                                       method=self.integrator)
            self._ahead = list(zip(res.states, res.flows))
            self._ahead_command = self.applied
        self.state, flows = self._ahead.pop(0)
        self.last_flows = flows
        self.substep_flows = [flows]
        self.substep_index += 1
        if self.substep_index >= self.substeps:
            self.substep_index = 0
            self.step_index += 1
            # snap the time to the step grid (no drift over long routes)
            self.state = replace(self.state, time_s=self.step_index * self.control_dt_s)
        return self.state

    def run_or_safe(self, advance: Callable[[], list[PlantState]],
                    check: Callable[[np.ndarray], Any] = lambda rows: rows
                    ) -> tuple[np.ndarray, Any, float, Exception | None]:
        """Run ``advance`` (:meth:`advance_step`, or one :meth:`advance_substep` in a list),
        build the states' wire rows and ``check`` them (the node converts them to messages,
        which catches a NaN). On a failure the state is kept and the same advance runs again
        at once on the safe command (counted in ``abandoned_steps``): a failed step left to
        the next tick would take the held command again and fail on it for ever.

        Returns ``(rows, check(rows), seconds spent in advance, the first failure or None)``;
        a failure on the safe command too is raised, with the state rolled back."""
        before = self.checkpoint()
        first: Exception | None = None
        while True:
            t0 = time.perf_counter()
            try:
                states = advance()
                advance_s = time.perf_counter() - t0
                rows = self.state_rows(states, self.substep_flows)
                return rows, check(rows), advance_s, first
            except (HevModelError, ValueError, RuntimeError) as exc:
                self.rollback(before)
                if first is not None:
                    raise
                first = exc
                self.applied = self.safe_command()
                self.counters.abandoned_steps += 1

    def checkpoint(self) -> tuple:
        """What :meth:`rollback` needs to undo an advance (a step that failed validation)."""
        return self.state, self.step_index, self.substep_index, self.last_flows

    def rollback(self, checkpoint: tuple) -> None:
        self.state, self.step_index, self.substep_index, self.last_flows = checkpoint
        self._ahead = []

    def advance_step(self) -> list[PlantState]:
        """Integrate the rest of the control step with the applied command in one solve;
        returns the states at every remaining sub-step (for publication)."""
        remaining = self.substeps - self.substep_index
        dt = self.control_dt_s * remaining / self.substeps
        res = self.powertrain.step(self.state, self.applied, dt, rtol=self.rtol, atol=self.atol,
                                   n_out=remaining, method=self.integrator)
        self._ahead = []
        self.step_index += 1
        self.substep_index = 0
        out = list(res.states)
        out[-1] = replace(out[-1], time_s=self.step_index * self.control_dt_s)
        self.state = out[-1]
        self.last_flows = res.flows_end
        self.substep_flows = list(res.flows)
        return out

    # ------------------------------------------------------------------ output
    def state_message(self) -> PlantStateMsg:
        """The PlantState record of the interface package for the current state."""
        return self.state_message_for(self.state, self.last_flows)

    def state_message_for(self, s: PlantState, f=None) -> PlantStateMsg:
        """The PlantState record of a state (e.g. a sub-step of :meth:`advance_step`)."""
        u = self.applied
        speeds = self.powertrain.model.speeds(s.mode, s.omega_e_rad_s, s.v_m_s)
        c1, c2 = clutches_of(s.mode)
        c = self.counters
        return PlantStateMsg(
            time_s=float(s.time_s), v_m_s=float(s.v_m_s), omega_e_rad_s=float(s.omega_e_rad_s),
            omega_g_rad_s=float(speeds.omega_g_rad_s), omega_m_rad_s=float(speeds.omega_m_rad_s),
            tau_e_nm=float(u.tau_e_nm if s.mode != Mode.EV else 0.0),
            tau_g_nm=float(u.tau_g_nm if s.mode == Mode.SPLIT else 0.0),
            tau_m_nm=float(u.tau_m_nm), tau_b_nm=float(u.tau_b_nm),
            soc=float(min(max(s.soc, 0.0), 1.0)),
            p_batt_w=float(f.p_batt_w) if f is not None else 0.0,
            fuel_rate_g_s=float(max(f.fuel_rate_g_s, 0.0)) if f is not None else 0.0,
            fuel_g=float(max(s.fuel_g, 0.0)), mode=s.mode, u_c1=c1, u_c2=c2,
            clutch_loss_j=float(max(s.clutch_loss_j, 0.0)), step_index=self.step_index,
            rejected_commands=c.rejected_commands, missed_commands=c.missed_commands,
            rejected_bad_schema=c.rejected_bad_schema, rejected_nonfinite=c.rejected_nonfinite,
            rejected_bad_clutch=c.rejected_bad_clutch,
            rejected_torque_limit=c.rejected_torque_limit,
            rejected_stale_step=c.rejected_stale_step)

    def state_rows(self, states, flows) -> np.ndarray:
        """The PlantState wire rows (m, n_fields) of states and their flows, unvalidated:
        the values :meth:`state_message_for` gives, for :func:`hev_msgs_py.convert.rows_to_msgs`
        to check and send in one pass."""
        u = self.applied
        c = self.counters
        counters = (self.step_index, c.rejected_commands, c.missed_commands,
                    c.rejected_bad_schema, c.rejected_nonfinite, c.rejected_bad_clutch,
                    c.rejected_torque_limit, c.rejected_stale_step)
        rows = []
        clutches = {m: clutches_of(m) for m in {s.mode for s in states}}
        for s, f in zip(states, flows):
            mode = s.mode
            c1, c2 = clutches[mode]
            rows.append((
                s.time_s, s.v_m_s, s.omega_e_rad_s, f.omega_g_rad_s, f.omega_m_rad_s,
                u.tau_e_nm if mode != Mode.EV else 0.0,
                u.tau_g_nm if mode == Mode.SPLIT else 0.0,
                u.tau_m_nm, u.tau_b_nm, min(max(s.soc, 0.0), 1.0), f.p_batt_w,
                max(f.fuel_rate_g_s, 0.0), max(s.fuel_g, 0.0), float(mode), c1, c2,
                max(s.clutch_loss_j, 0.0)) + counters)
        return np.array(rows, dtype=np.float64)

    @property
    def at_step_boundary(self) -> bool:
        return self.substep_index == 0

