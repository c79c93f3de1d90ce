"""Adaptive ECMS: a causal energy manager over the DP's own candidate controls (no ROS).

The equivalent consumption minimisation strategy picks, at every step k, the control that
minimises the fuel plus s(t) times the battery's electrochemical energy over the step::

    J_s(j) = m_f(j) + start fuel(j) + penalty(j) + s E_j,   E_j = -U_o(SoC) Q_b dSoC_j

over the candidates of the DP's stage table of step k (:meth:`HevDpProblem.stage`: EV, the
parallel torques, the power-split grid and, in the ``drivable`` formulation, EV braking with
the friction brake alone and parallel with the fuel cut), from the table of the discrete
state the vehicle is in (what the previous step did), so the switch costs of
:mod:`hev_sim_node.model.switching` and the engine drag are those the DP prices. The stage table's
cost is eq. (33), fuel + Gamma_e E, so ``J_s = cost + (s - Gamma_e) E`` is read off the table
and there is no second copy of the model. The table depends on the route's speeds at the
start and the end of the step only (v(k), v(k+1)), the current state on the measured SoC and
the discrete state: nothing of the future route is used. Controls that leave the SoC bounds
of the grid are not taken, nor, where others remain, those whose electrochemical energy over
the step exceeds the battery's discharge limit times the step (``EcmsPolicy.power_margin``).

Link with the DP: the DP takes ``argmin cost_j + V_{k+1}(x + dx_j, d_j)``. Where V_{k+1} is
linear in x with slope lambda (g per unit of SoC) and the same for every discrete state,
this is ``argmin cost_j + lambda dx_j`` = ECMS with ``s = Gamma_e - lambda / (U_o Q_b)``
(:func:`equivalence_from_costate`).

The equivalence factor s (g/kJ, the unit of Gamma_e) follows the SoC with a PI law with
clamping and conditional integration (anti-windup)::

    e_k = SoC_target - SoC_k
    I_k = I_{k-1} + e_k dt          (held when s saturates and e_k pushes further out)
    s_k = clip(s0 + kp e_k + ki I_k, s_min, s_max)

(:class:`EcmsParams`, defaults in :data:`DEFAULT_ECMS`). A control chosen is turned into a
command exactly as the DP planner's look-up is: :class:`EcmsPolicy` answers
:class:`~hev_dp_planner.control.planner_core.PlannerCore`'s look-ups in place of a
:class:`~hev_dp_planner.plan.planning.PlanResult` (clutches, demand-torque inversion at the
measured speeds, spin-up, spin-down, friction brake alone), with the policy's engine
look-ahead off (it would read v(k+2)) and no drift correction (that is the DP's terminal
window; the ECMS holds the SoC with its feedback).

:func:`ecms_forecast` runs the policy open loop on the tables (the ECMS's own prediction of
the route, published as its "plan"); :func:`hindsight_equivalence` finds by bisection the
constant s whose closed loop ends the route in the terminal window ("ECMS with hindsight").
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from hev_msgs_py.schemas import PLAN_MODEL_CODES, PlantState, PowertrainCommand
from hev_sim_node.model.cycles import DriveCycle
from hev_sim_node.model.dynamics import Mode
from hev_sim_node.model.params import VehicleParams

from hev_dp_planner.control.closed_loop import ClosedLoopResult, run_closed_loop
from hev_dp_planner.solver.dp_core import StageTable
from hev_dp_planner.solver.dp_modal import ModalStage
from hev_dp_planner.errors import GridError
from hev_dp_planner.control.planner_core import PlannerCore
from hev_dp_planner.plan.planning import TERMINAL_HALF_WIDTH, PlannedControl, _decode
from hev_dp_planner.plan.problem import CASES, Formulation, GridSpec, HevDpProblem, ModelKind

__all__ = ['EcmsParams', 'DEFAULT_ECMS', 'EcmsPolicy', 'EcmsForecast', 'make_ecms_core',
           'ecms_forecast', 'equivalence_from_costate', 'hindsight_equivalence',
           'HindsightResult', 'TimedCore', 'ECMS_MODEL_CODE', 'EcmsCore', 'forecast_message']

ECMS_MODEL_CODE = PLAN_MODEL_CODES['ecms']
"""``model_code`` of the ECMS's PlannedTrajectory (0 and 1 are the DP's exact and baseline)."""


@dataclass(frozen=True)
class EcmsParams:
    """The equivalence factor and its SoC feedback.

    s0_g_per_kj: s at the target SoC with no integral (g of fuel per kJ of electrochemical
        energy, the unit of Gamma_e).
    kp_g_per_kj: proportional gain, g/kJ per unit of SoC below the target.
    ki_g_per_kj_s: integral gain, g/kJ per (unit of SoC x s).
    soc_target: the SoC the feedback holds.
    s_min_g_per_kj, s_max_g_per_kj: the clamp of s (the integral stops growing there).
    regen_share: share of the vehicle's kinetic energy expected back in the battery when it
        brakes to rest; the feedback holds SoC_target - regen_share m v^2 / (2 U_o Q_b) at
        the route speed v of the step (at rest: SoC_target), so the charge a stop brings
        back is not made by the engine before it (0: a constant target).
    """

    s0_g_per_kj: float = 0.075
    kp_g_per_kj: float = 1.5
    ki_g_per_kj_s: float = 0.003
    soc_target: float = 0.6
    s_min_g_per_kj: float = 0.0
    s_max_g_per_kj: float = 1.0
    regen_share: float = 0.4

    def validate(self, soc_min: float = 0.0, soc_max: float = 1.0) -> 'EcmsParams':
        """Raise :class:`GridError` naming the first bad field; returns self."""
        for name in ('s0_g_per_kj', 'kp_g_per_kj', 'ki_g_per_kj_s', 's_min_g_per_kj',
                     's_max_g_per_kj'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v < 0.0:
                raise GridError(name, v, 'must be a finite number >= 0')
        if not self.s_min_g_per_kj <= self.s_max_g_per_kj:
            raise GridError('s_max_g_per_kj', self.s_max_g_per_kj,
                            f'must be >= s_min_g_per_kj ({self.s_min_g_per_kj!r})')
        if not self.s_min_g_per_kj <= self.s0_g_per_kj <= self.s_max_g_per_kj:
            raise GridError('s0_g_per_kj', self.s0_g_per_kj,
                            f'must lie in [s_min_g_per_kj, s_max_g_per_kj] = '
                            f'[{self.s_min_g_per_kj!r}, {self.s_max_g_per_kj!r}]')
        r = self.regen_share
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not 0.0 <= r <= 1.0:
            raise GridError('regen_share', r, 'must be a number in [0, 1]')
        t = self.soc_target
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) \
                or not soc_min < t < soc_max:
            raise GridError('soc_target', t, f'must lie inside the SoC bounds '
                            f'({soc_min!r}, {soc_max!r})')
        return self

    @classmethod
    def constant(cls, s_g_per_kj: float, soc_target: float = 0.6) -> 'EcmsParams':
        """A constant equivalence factor (no feedback): the hindsight ECMS."""
        return cls(s0_g_per_kj=s_g_per_kj, kp_g_per_kj=0.0, ki_g_per_kj_s=0.0,
                   soc_target=soc_target, s_min_g_per_kj=0.0,
                   s_max_g_per_kj=max(1.0, s_g_per_kj), regen_share=0.0)


DEFAULT_ECMS = EcmsParams()
"""Tuned on NEDC (docs/ecms.md): s0 = 0.075 g/kJ, a little above the hindsight s of NEDC
(0.071-0.072: the final SoC moves by some 0.25 over NEDC between s = 0.070 and 0.075, so the
gains are small): kp = 1.5 g/kJ per unit of SoC (0.015 g/kJ, a fifth of s0, at 0.01 below
the reference), ki = 0.003 g/kJ per (unit of SoC x s) (the integral adds 0.009 g/kJ after
300 s at 0.01 below), regen_share 0.4 (at 120 km/h the reference is 0.08 below the target:
the kinetic energy is 0.2 of the battery's charge)."""


def equivalence_from_costate(problem: HevDpProblem, costate_g_per_soc: float,
                             soc: float = 0.5) -> float:
    """The s (g/kJ) of a DP whose cost-to-go has the slope ``costate_g_per_soc`` (g per
    unit of SoC): s = Gamma_e - lambda / (U_o Q_b)."""
    u_q = float(problem.battery.ocv_v(soc)) * problem.params.battery.capacity_c   # J / SoC
    gamma = problem.params.cost.gamma_e_g_per_kj * 1e-3                          # g / J
    return (gamma - costate_g_per_soc / u_q) * 1e3


class EcmsPolicy:
    """The ECMS in the place of a :class:`PlanResult` for :class:`PlannerCore`.

    Answers :meth:`lookup` (the control of step k at a measured SoC and discrete state),
    :meth:`soc_change` and what the core reads of a plan (``problem``, ``grid``,
    ``n_steps``; ``mode``, ``tau_e_nm``, ``omega_e_rad_s`` for a step where no control is
    feasible: EV). The PI integral is kept per step, so a second look-up of a step (a
    command sent ahead from a predicted state, then again from the measured one) starts
    from the integral before that step again.
    """

    def __init__(self, problem: HevDpProblem, params: EcmsParams = DEFAULT_ECMS,
                 soc0: float = 0.6, cache_tables: int = 256) -> None:
        self.problem = problem
        self.grid = problem.grid
        self.ecms = params.validate(problem.grid.soc_min, problem.grid.soc_max)
        self.model: ModelKind = problem.model_kind
        self.case: int | None = next((c for c, g in CASES.items() if g == problem.grid), None)
        n = problem.n_steps
        self.n_steps = n
        self.mode = np.zeros(n, dtype=np.int8)          # fallback of PlannerCore: EV
        self.tau_e_nm = np.zeros(n)
        self.omega_e_rad_s = np.zeros(n)
        self.soc = np.array([float(soc0)])
        self._gamma_g_per_j = problem.params.cost.gamma_e_g_per_kj * 1e-3
        self._cap_c = problem.params.battery.capacity_c
        self._mass_kg = problem.params.body.mass_kg
        self._cache: OrderedDict[tuple[float, float], StageTable | ModalStage] = OrderedDict()
        self._row_cache: OrderedDict[tuple[float, float, int], StageTable] = OrderedDict()
        self._cache_size = max(1, int(cache_tables))
        self._integral: dict[int, float] = {}          # I_k after step k's update
        self.last_s_g_per_kj = params.s0_g_per_kj
        self.s_history: dict[int, float] = {}
        self.no_control_steps = 0
        self.tables_built = 0
        self.power_margin = True
        self._p_dis_w = problem.params.battery.max_discharge_power_w
        self.starting = False
        """Set by :class:`EcmsCore` from the measured state: power-split with the engine
        turning below its firing speed (a start under way)."""

    # -------------------------------------------------------------- tables
    def stage(self, k: int) -> StageTable | ModalStage:
        """The DP's stage table of step k (a bounded cache keyed by (v(k), v(k+1)))."""
        return self._cached(self._cache, self.problem._key(k), lambda: self.problem._stage(k))

    def _cached(self, cache: OrderedDict[Any, Any], key: Any, build: Callable[[], Any]) -> Any:
        """``cache[key]``, built (and counted in ``tables_built``) when missing; the least
        recently used entry goes beyond ``cache_tables`` entries."""
        t = cache.get(key)
        if t is None:
            t = build()
            self.tables_built += 1
            cache[key] = t
            if len(cache) > self._cache_size:
                cache.popitem(last=False)
        else:
            cache.move_to_end(key)
        return t

    def _table(self, k: int, d: int) -> StageTable:
        """The table of step k in the from-state the vehicle is in: built for that state
        alone (:meth:`HevDpProblem.stage_from`: one switch-cost integration instead of
        three), cached by (v(k), v(k+1), d)."""
        t: StageTable = self._cached(self._row_cache, (*self.problem._key(k), int(d)),
                                     lambda: self.problem.stage_from(k, int(d)))
        return t

    def _row(self, table: StageTable, soc: float) -> tuple[np.ndarray, np.ndarray]:
        """(cost, dSoC) of every control at ``soc`` (state-dependent tables: linear between
        the two grid rows around it)."""
        if not table.state_dependent:
            return table.cost, table.dx
        g = self.problem.soc_grid
        q = float(np.clip((soc - g[0]) / self.grid.dx_soc, 0.0, g.size - 1.0))
        i = min(int(q), g.size - 2)
        w = q - i
        with np.errstate(invalid='ignore'):
            cost = (1 - w) * table.cost[i] + w * table.cost[i + 1]
        return cost, (1 - w) * table.dx[i] + w * table.dx[i + 1]

    # -------------------------------------------------------------- feedback
    def soc_reference(self, k: int) -> float:
        """The SoC the feedback holds at step k: the target less the charge the kinetic
        energy at the route speed v(k) would bring back (``regen_share``)."""
        p = self.ecms
        if p.regen_share == 0.0:
            return p.soc_target
        v = float(self.problem.cycle.speed_m_s[k])
        u_q = float(self.problem.battery.ocv_v(p.soc_target)) * self._cap_c
        return p.soc_target - p.regen_share * 0.5 * self._mass_kg * v * v / u_q

    def equivalence(self, k: int, soc: float) -> float:
        """s_k (g/kJ) at the measured SoC, updating the integral of step k."""
        p = self.ecms
        prev = self._integral.get(k - 1)
        if prev is None:
            before = [i for i in self._integral if i < k]
            prev = self._integral[max(before)] if before else 0.0
        e = self.soc_reference(k) - float(soc)
        i_new = prev + e * self.problem.dt_s
        s_raw = p.s0_g_per_kj + p.kp_g_per_kj * e + p.ki_g_per_kj_s * i_new
        if (s_raw > p.s_max_g_per_kj and e > 0.0) or (s_raw < p.s_min_g_per_kj and e < 0.0):
            i_new = prev                               # anti-windup: conditional integration
            s_raw = p.s0_g_per_kj + p.kp_g_per_kj * e + p.ki_g_per_kj_s * i_new
        self._integral[k] = i_new
        for old in [i for i in self._integral if i < k - 16 or i > k]:
            del self._integral[old]                    # keep the recent past only
        s = min(max(s_raw, p.s_min_g_per_kj), p.s_max_g_per_kj)
        self.last_s_g_per_kj = s
        self.s_history[k] = s
        return s

    # -------------------------------------------------------------- the choice
    def choose(self, k: int, soc: float, d: int, s_g_per_kj: float) -> tuple[int, float]:
        """(control index, J_s in g) minimising fuel + s E at step k; (-1, inf) if none."""
        cost, dx = self._row(self._table(k, d), soc)
        u_q = float(self.problem.battery.ocv_v(soc)) * self._cap_c
        e_j = -u_q * dx                                 # electrochemical energy, J
        j_s = cost + (s_g_per_kj * 1e-3 - self._gamma_g_per_j) * e_j
        g = self.grid
        soc_next = soc + dx
        inside = (soc_next >= g.soc_min) & (soc_next <= g.soc_max)
        pools = [inside]
        if self.power_margin:
            # the step's electrochemical energy, switch energy included, at most the
            # battery's discharge limit times the step: the table checks the drive's
            # terminal power alone, and a start whose spin-up and drive exceed the limit is
            # slowed by the inverters; the electrochemical side keeps a margin of the
            # resistance losses below the limit (some 5 % at 12 kW)
            pools.insert(0, inside & (e_j <= self._p_dis_w * self.problem.dt_s))
        pools.append(np.ones_like(inside))   # neither can be held: the best of all
        for pool in pools:
            cand = np.where(pool, j_s, np.inf)
            j = int(np.argmin(cand))
            if math.isfinite(float(cand[j])):
                break
        else:
            return -1, math.inf
        return j, float(j_s[j])

    def lookup(self, k: int, soc: float, mode_before: Mode | int | None = None,
               soft: bool = False) -> PlannedControl | None:
        """The ECMS control of step k at the measured SoC in discrete state ``mode_before``
        (None: EV). ``soft`` is accepted for the planner core's call and has no effect."""
        if not 0 <= k < self.n_steps:
            raise GridError('k', k, f'is outside the route (0..{self.n_steps - 1})')
        d = int(Mode.EV) if mode_before is None else int(mode_before)
        if d == Mode.EV and self.starting:
            # the engine is being spun up (power-split, below its firing speed): its start
            # is under way, the spin-up energy spent; carry on from the power-split table
            # instead of pricing (and refusing) the same start again at every step
            d = int(Mode.SPLIT)
        s = self.equivalence(k, soc)
        j, value = self.choose(k, float(soc), d, s)
        if j < 0:
            self.no_control_steps += 1
            return None
        pr = self.problem
        mode, tau_e, omega_e = pr.operating_point(k, j)
        return PlannedControl(k, mode, tau_e, omega_e, value, j,
                              pr.formulation == 'drivable' and j == pr.j_ev_brake)

    def soc_change(self, k: int, j: int, soc: float, mode_before: Mode | int = Mode.EV) -> float:
        """SoC change over step k under control j as the table has it."""
        _, dx = self._row(self._table(k, int(mode_before)), soc)
        return float(dx[j])

    def start_soc_change(self, k: int, j: int, soc: float) -> float:
        return 0.0          # only the engine look-ahead asks, and it is off

    def reset(self) -> None:
        """Forget the feedback's history (a new run)."""
        self._integral.clear()
        self.s_history.clear()
        self.last_s_g_per_kj = self.ecms.s0_g_per_kj
        self.no_control_steps = 0


def make_ecms_core(params: VehicleParams, cycle: DriveCycle, grid: GridSpec | int = 2,
                   ecms: EcmsParams = DEFAULT_ECMS, model: ModelKind = 'exact',
                   formulation: Formulation = 'drivable', switch_penalty_g: float = 0.0,
                   soc0: float = 0.6, problem: HevDpProblem | None = None) -> 'EcmsCore':
    """The ECMS as a :class:`PlannerCore` (``core.plan`` is the :class:`EcmsPolicy`): its
    ``command(state)`` gives the commands the DP planner's core would give for the ECMS's
    choices. ``problem`` reuses the stage tables of a DP of the same route and grid."""
    spec = CASES[grid] if isinstance(grid, int) else grid
    if isinstance(grid, int) and grid not in CASES:
        raise GridError('case', grid, 'Table 2 has cases 1-4')
    if problem is None:
        problem = HevDpProblem(params, cycle, spec, model, formulation=formulation,
                               switch_penalty_g=switch_penalty_g)
    policy = EcmsPolicy(problem, ecms, soc0)
    return EcmsCore(policy, engine_lookahead=False,  # type: ignore[arg-type]
                    drift_correction=False)


class EcmsCore(PlannerCore):
    """:class:`PlannerCore` over an :class:`EcmsPolicy`: the same command path; the
    policy is told before each look-up whether an engine start is under way."""

    def command(self, state: PlantState) -> PowertrainCommand | None:
        policy: EcmsPolicy = self.plan      # type: ignore[assignment]
        eng = self.components.engine
        policy.starting = (int(state.mode) == Mode.SPLIT
                           and 0.0 < float(state.omega_e_rad_s) < eng.firing_speed_rad_s)
        return super().command(state)


# ------------------------------------------------------------------ open loop on the tables
@dataclass(frozen=True)
class EcmsForecast:
    """The ECMS run open loop on its tables from soc0 (arrays per step; soc N + 1)."""

    control: np.ndarray
    mode: np.ndarray
    d: np.ndarray               # discrete state at each step (N + 1)
    soc: np.ndarray
    cost_g: np.ndarray          # eq. (33) per step, from the tables
    s_g_per_kj: np.ndarray
    columns: dict[str, np.ndarray]

    @property
    def total_cost_g(self) -> float:
        return float(self.cost_g.sum())


def ecms_forecast(policy: EcmsPolicy, soc0: float) -> EcmsForecast:
    """Run ``policy`` over its route on the DP's tables (the vehicle follows the route, the
    SoC changes as the table says), from ``soc0`` in EV. The policy's feedback history is
    reset before and after."""
    pr = policy.problem
    n = pr.n_steps
    policy.reset()
    ctrl = np.zeros(n, dtype=np.int64)
    cost = np.zeros(n)
    s_hist = np.zeros(n)
    soc = np.zeros(n + 1)
    dstate = np.zeros(n + 1, dtype=np.int64)
    x, d = float(soc0), int(Mode.EV)
    soc[0], dstate[0] = x, d
    for k in range(n):
        s = policy.equivalence(k, x)
        j, _ = policy.choose(k, x, d, s)
        j = 0 if j < 0 else j
        c, dx = policy._row(policy._table(k, d), x)
        ctrl[k], cost[k], s_hist[k] = j, c[j], s
        x += float(dx[j])
        st = policy.stage(k)
        d = int(st.to_state[j]) if isinstance(st, ModalStage) else 0
        soc[k + 1], dstate[k + 1] = x, d
    policy.reset()
    out = {name: np.zeros(n) for name in ('tau_e_nm', 'omega_e_rad_s', 'tau_m_nm', 'tau_g_nm',
                                          'tau_b_nm', 'p_batt_w', 'fuel_g')}
    mode = np.zeros(n, dtype=np.int8)
    by_key: dict[tuple[float, float], list[int]] = {}
    for k in range(n):
        by_key.setdefault(pr._key(k), []).append(k)
    for steps in by_key.values():
        c, jj = pr.chosen_controls(steps[0], ctrl[steps])
        _decode(c, steps, jj, mode, out, pr.dt_s)
    return EcmsForecast(ctrl, mode, dstate, soc, cost, s_hist, out)


def forecast_message(policy: EcmsPolicy, fc: EcmsForecast, soc0: float):
    """The forecast as the PlannedTrajectory the ECMS node publishes once (``model_code``
    :data:`ECMS_MODEL_CODE`, ``total_cost_g`` the forecast's cost (33))."""
    from hev_msgs_py.schemas import PlannedTrajectory
    pr = policy.problem
    c = fc.columns
    return PlannedTrajectory.from_columns(
        dt_s=pr.dt_s, case_code=int(policy.case or 0), model_code=ECMS_MODEL_CODE,
        soc0=float(soc0), total_cost_g=fc.total_cost_g, time_s=pr.cycle.time_s[:-1],
        mode=fc.mode.astype(float), tau_e_nm=c['tau_e_nm'], omega_e_rad_s=c['omega_e_rad_s'],
        tau_m_nm=c['tau_m_nm'], tau_g_nm=c['tau_g_nm'], tau_b_nm=c['tau_b_nm'],
        soc=np.clip(fc.soc[1:], 0.0, 1.0), cost_g=fc.cost_g, v_m_s=pr.cycle.speed_m_s[:-1])


# ------------------------------------------------------------------ timing and hindsight
class TimedCore:
    """A planner core whose ``command`` calls are timed (per-step compute time)."""

    def __init__(self, core: PlannerCore) -> None:
        self.core = core
        self.seconds: list[float] = []

    def command(self, state: PlantState) -> PowertrainCommand | None:
        t0 = time.perf_counter()
        cmd = self.core.command(state)
        self.seconds.append(time.perf_counter() - t0)
        return cmd

    def __getattr__(self, name: str):
        return getattr(self.core, name)


@dataclass(frozen=True)
class HindsightResult:
    """The constant s whose closed loop meets the terminal window, and that closed loop."""

    s_g_per_kj: float
    result: ClosedLoopResult
    iterations: int
    in_window: bool
    trials: tuple[tuple[float, float], ...]      # (s, final SoC) of every closed loop run


def _closed_loop_with(problem: HevDpProblem, ecms: EcmsParams, soc0: float,
                      params: VehicleParams | None = None) -> ClosedLoopResult:
    core = make_ecms_core(problem.params, problem.cycle, problem.grid, ecms, soc0=soc0,
                          problem=problem)
    return run_closed_loop(core.plan, soc0=soc0, planner=core,  # type: ignore[arg-type]
                           params=params)


def hindsight_equivalence(problem: HevDpProblem, soc0: float = 0.6,
                          s_low: float = 0.04, s_high: float = 0.15,
                          tolerance_soc: float = 0.001, max_iterations: int = 14,
                          half_width: float = TERMINAL_HALF_WIDTH,
                          run: Callable[[float], ClosedLoopResult] | None = None
                          ) -> HindsightResult:
    """Bisection on a constant s (g/kJ, no feedback) for a final SoC within
    ``tolerance_soc`` of ``soc0`` in the closed loop (plant and ECMS in lockstep, this
    process). The final SoC grows with s (a dearer battery energy charges more); the
    bracket [s_low, s_high] is widened (x2) when it does not hold the target. Stops at the
    tolerance or after ``max_iterations`` closed loops and returns the trial that ends
    closest to soc0."""
    if run is None:
        def run(s: float) -> ClosedLoopResult:
            return _closed_loop_with(problem, EcmsParams.constant(s, soc0), soc0)
    trials: list[tuple[float, ClosedLoopResult]] = []

    def f(s: float) -> float:
        r = run(s)
        trials.append((s, r))
        return r.soc_final - soc0
    lo, hi = float(s_low), float(s_high)
    f_lo, f_hi = f(lo), f(hi)
    while f_lo > 0 and lo > 1e-4 and len(trials) < max_iterations:
        lo *= 0.5
        f_lo = f(lo)
    while f_hi < 0 and len(trials) < max_iterations:
        hi *= 2.0
        f_hi = f(hi)
    while len(trials) < max_iterations and min(abs(f_lo), abs(f_hi)) > tolerance_soc \
            and f_lo < 0 < f_hi:
        mid = 0.5 * (lo + hi)
        f_mid = f(mid)
        if f_mid < 0:
            lo, f_lo = mid, f_mid
        else:
            hi, f_hi = mid, f_mid
    s_best, r_best = min(trials, key=lambda t: abs(t[1].soc_final - soc0))
    inside = abs(r_best.soc_final - soc0) <= half_width
    return HindsightResult(s_best, r_best, len(trials), inside,
                           tuple((s, r.soc_final) for s, r in trials))
