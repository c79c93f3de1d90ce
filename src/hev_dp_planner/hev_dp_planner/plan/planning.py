"""Solve problem (38)-(39) for a route and simulate the optimal policy forward.

:func:`plan_route` builds the HEV stage tables (:class:`~hev_dp_planner.plan.problem.HevDpProblem`),
solves the DP with the boundary-line terminal constraint, runs the policy forward from the
initial SoC with continuous (off-grid) SoC, and returns a :class:`PlanResult` with the
trajectory, the totals and the timing. :meth:`PlanResult.lookup` is the closed-loop policy:
the optimal control for step k at a measured SoC.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from hev_msgs_py.schemas import PLAN_TERMINAL_HALF_WIDTH
from hev_sim_node.model.cycles import DriveCycle
from hev_sim_node.model.dynamics import Mode
from hev_sim_node.model.params import VehicleParams

from hev_dp_planner.solver.dp_core import (DPGrid, DPSolution, StageTable, TerminalWindow, forward,
                                           lookup, solve)
from hev_dp_planner.solver.dp_modal import (ModalSolution, ModalStage, _realised_modal,
                                            forward_modal, lookup_modal, solve_modal)
from hev_dp_planner.errors import GridError, InfeasibleError
from hev_dp_planner.plan.feasibility import (INFEASIBLE_POLICIES, InfeasiblePolicy, SpeedDeficit,
                                             achievable_route, infeasible_steps)
from hev_dp_planner.plan.problem import (CASES, DEFAULT_SPEED_BAND_RPM, ControlSet, Formulation,
                                         GridSpec, HevDpProblem, ModelKind)
from hev_dp_planner.plan.table_worker import (WORKER_NICE, TableWorker, slot_bytes,
                                              workers_wanted)

__all__ = ['PlanResult', 'PlannedControl', 'plan_route', 'TERMINAL_HALF_WIDTH']

#: |SoC(N) - SoC(0)| <= 0.005, problem (38); defined with the plan message (hev_msgs_py)
TERMINAL_HALF_WIDTH = PLAN_TERMINAL_HALF_WIDTH
#: soft look-up outside the feasible SoC tube: g of fuel per unit of SoC beyond it (10 g per
#: 0.001 of SoC, some 50 times the marginal value of charge along the routes measured)
OUTSIDE_PENALTY_G = 1.0e4

# below this many distinct tables the fork costs more than the worker saves
_MIN_TABLES_FOR_WORKER = 8


class _CachedStages:
    """Stage provider that keeps every table (needed by the forward pass and by lookups).

    With a :class:`TableWorker` the tables come from it (built here or by the worker
    process); ``build_seconds`` is the main process's time spent getting tables.
    """

    def __init__(self, problem: HevDpProblem, worker: TableWorker | None = None) -> None:
        self.problem = problem
        self.worker = worker
        self.tables: dict[int, StageTable | ModalStage] = {}
        self.build_seconds = 0.0

    @property
    def n_steps(self) -> int:
        return self.problem.n_steps

    def stage(self, k: int) -> StageTable | ModalStage:
        table = self.tables.get(k)
        if table is None:
            t0 = time.perf_counter()
            if self.worker is not None:
                key = self.problem._key(k)
                # one copy of each table: the one built here (the pre-scan's, a chunk's)
                # or the worker's, which the problem then memoises too
                table = self.problem._tables.get(key)
                if table is None:
                    table = self.worker.get(key)
                    self.problem._tables[key] = table
                else:
                    self.worker.forget(key)
            else:
                table = self.problem.stage(k)
            self.build_seconds += time.perf_counter() - t0
            self.tables[k] = table
        return table


def _worker_hooks(problem: HevDpProblem) -> tuple[Callable[[], None], Callable[[int], None]]:
    """What the table worker lets go of (its memory counts beside this process's): the
    tables it was forked with (this process has them) at its start, and each table once
    sent. The keys stay memoised (as None), so that its chunks do not build them again."""
    memo = problem._tables

    def start() -> None:
        for key in memo:
            memo[key] = None

    def sent(k: int) -> None:
        memo[problem._key(k)] = None
    return start, sent


def _batch_builder(problem: HevDpProblem) -> Callable[[list[int]], list] | None:
    """The tables of several steps built as one batch, not memoised (what the table worker
    and this process claim in runs); None where tables are built one step at a time."""
    if problem.table_path != 'batch' or problem.state_dependent:
        return None
    return problem.batch_tables().tables


def _shared_slot_bytes(problem: HevDpProblem) -> int:
    """The size of a table as the worker sends it (its arrays in shared memory), from a
    table built already (the feasibility pre-scan's); 0 (the pipe) when there is none, or
    for the stages that list their controls: their arrays are small (synthetic 1800, case
    2: 60 kB with the switch prices), and writing them into fresh shared pages cost the
    worker 137 us a table (0.15 s of its 0.84 s), more than the pipe's copies."""
    for table in problem._tables.values():
        if table is not None:
            if isinstance(table, ModalStage) and table.listed is not None:
                return 0
            return slot_bytes(problem.pack_stage(table))
    return 0


def _backward_order(problem: HevDpProblem) -> list[tuple[tuple[float, float], int]]:
    """Distinct table keys not built yet (by the feasibility pre-scan) with a step each, in
    the order the backward pass needs them."""
    seen: dict[tuple[float, float], int] = {}
    for k in range(problem.n_steps - 1, -1, -1):
        seen.setdefault(problem._key(k), k)
    return [(key, k) for key, k in seen.items() if key not in problem._tables]


@dataclass(frozen=True)
class PlannedControl:
    """One control of the policy: the mode and the engine operating point (the machine
    torques follow from the demand-torque inversion at the measured state)."""

    step: int
    mode: Mode
    tau_e_nm: float
    omega_e_rad_s: float
    expected_cost_to_go_g: float
    control_index: int = -1
    """Index of the control in the step's candidate list (:meth:`HevDpProblem.controls`)."""
    friction_brake_only: bool = False
    """The control brakes with the friction brake alone (no regeneration)."""


@dataclass
class PlanResult:
    """The DP solution of one route and its forward simulation (one entry per step k)."""

    case: int | None
    cycle_name: str
    model: ModelKind
    grid: GridSpec
    problem: HevDpProblem
    solution: DPSolution | ModalSolution
    time_s: np.ndarray
    v_m_s: np.ndarray
    mode: np.ndarray
    tau_e_nm: np.ndarray
    omega_e_rad_s: np.ndarray
    tau_m_nm: np.ndarray
    tau_g_nm: np.ndarray
    tau_b_nm: np.ndarray
    p_batt_w: np.ndarray
    fuel_g: np.ndarray          # per step
    cost_g: np.ndarray          # per step
    soc: np.ndarray             # N + 1 values
    control: np.ndarray         # per step: the chosen index into problem.controls(k)
    solve_seconds: float
    forward_seconds: float
    _stages: _CachedStages = field(repr=False)
    mode_before: np.ndarray | None = None
    """Drivable formulation: the discrete state (mode of the previous step) at each step k."""
    deficits: list[SpeedDeficit] = field(default_factory=list)
    """Steps beyond the vehicle (``infeasible='best-effort'``): the plan's ``v_m_s`` is the
    achievable route there."""
    route: DriveCycle | None = None
    """The route as asked (``problem.cycle`` is the achievable one when they differ)."""

    @property
    def formulation(self) -> Formulation:
        return self.problem.formulation

    @property
    def fired(self) -> np.ndarray:
        """Steps whose engine is fuelled (power-split, or parallel at a torque >= 0 and at
        least its firing speed)."""
        w_par = self.problem.exact.parallel_engine_speed_rad_s(self.v_m_s[:-1])
        firing = self.problem.components.engine.firing_speed_rad_s
        return (self.mode == Mode.SPLIT) | ((self.mode == Mode.PARALLEL)
                                            & (self.tau_e_nm >= 0.0) & (w_par >= firing))

    @property
    def engine_starts(self) -> int:
        """Steps whose engine is fuelled after one where it was not (the plant's rule)."""
        f = self.fired
        return int(np.sum(f & ~np.concatenate([[False], f[:-1]])))

    @property
    def mode_switches(self) -> int:
        return int(np.sum(self.mode[1:] != self.mode[:-1]) + (self.mode[0] != Mode.EV))

    # ------------------------------------------------------------------ totals
    @property
    def n_steps(self) -> int:
        return int(self.mode.size)

    @property
    def total_cost_g(self) -> float:
        return float(self.cost_g.sum())

    @property
    def total_fuel_g(self) -> float:
        return float(self.fuel_g.sum())

    @property
    def electric_cost_g(self) -> float:
        return self.total_cost_g - self.total_fuel_g

    @property
    def distance_km(self) -> float:
        return self.problem.cycle.distance_m / 1000.0

    @property
    def km_per_l(self) -> float:
        litres = self.total_fuel_g / self.problem.params.cost.fuel_density_g_per_l
        return self.distance_km / litres if litres > 0 else float('inf')

    @property
    def mode_counts(self) -> dict[str, int]:
        return {'ev': int(np.sum(self.mode == Mode.EV)),
                'parallel': int(np.sum(self.mode == Mode.PARALLEL)),
                'split': int(np.sum(self.mode == Mode.SPLIT))}

    def summary(self) -> dict[str, object]:
        """The totals, with the keys of ``hev-dp --json``."""
        return {
            'case': self.case, 'cycle': self.cycle_name, 'model': self.model,
            'n_steps': self.n_steps, 'n_soc': int(self.problem.soc_grid.size),
            'n_controls_max': int(self.problem.n_controls_max),
            'solve_seconds': round(self.solve_seconds, 4),
            'total_cost_g': self.total_cost_g, 'fuel_g': self.total_fuel_g,
            'electric_cost_g': self.electric_cost_g, 'distance_km': self.distance_km,
            'km_per_l': self.km_per_l, 'soc_initial': float(self.soc[0]),
            'soc_final': float(self.soc[-1]), 'mode_counts': self.mode_counts,
            'infeasible_steps': [int(k) for k in self.solution.infeasible_steps],
            'formulation': self.formulation, 'engine_starts': self.engine_starts,
            'speed_band_rpm': self.problem.speed_band_rpm,
            'n_discrete_states': int(self.problem.n_discrete),
            'mode_switches': self.mode_switches,
            'deficit_steps': [d.as_dict() for d in self.deficits],
            'grid': {'dx_soc': self.grid.dx_soc, 'dtau_e_nm': self.grid.dtau_e_nm,
                     'domega_e_rpm': self.grid.domega_e_rpm},
        }

    # ------------------------------------------------------------------ closed loop
    def lookup(self, k: int, soc: float, mode_before: Mode | int | None = None,
               soft: bool = False) -> PlannedControl | None:
        """Optimal control of step k at a measured SoC (not on the grid) with the mode the
        vehicle is in (the drivable formulation's discrete state; the paper's ignores it);
        None if no control keeps the terminal window reachable. ``mode_before`` None: the
        discrete state the plan itself has at step k.

        With ``soft`` (drivable formulation), a SoC outside the feasible tube gets the control
        that leads back to it (:data:`OUTSIDE_PENALTY_G` per unit of SoC beyond) instead of
        None."""
        if not 0 <= k < self.n_steps:
            raise GridError('k', k, f'is outside the route (0..{self.n_steps - 1})')
        table = self._stages.stage(k)
        if isinstance(table, ModalStage):
            assert isinstance(self.solution, ModalSolution)
            if mode_before is not None:
                d = int(mode_before)
            else:
                d = int(self.mode_before[k]) if self.mode_before is not None else 0
            j, expected = lookup_modal(self.solution, table, k, float(soc), d)
            if j < 0 and soft:
                j, expected = lookup_modal(self.solution, table, k, float(soc), d,
                                           outside_penalty=OUTSIDE_PENALTY_G)
        else:
            assert isinstance(self.solution, DPSolution)
            j, expected = lookup(self.solution, table, k, float(soc))
        if j < 0:
            return None
        mode, tau_e, omega_e = self.problem.operating_point(k, j)
        return PlannedControl(k, mode, tau_e, omega_e, float(expected), j,
                              self.problem.formulation == 'drivable'
                              and j == self.problem.j_ev_brake)

    def start_soc_change(self, k: int, j: int, soc: float) -> float:
        """The SoC change the drivable formulation books for starting the engine into
        control j of step k from EV (0 for the paper's formulation)."""
        if self.formulation != 'drivable':
            return 0.0
        table = self._stages.stage(k)
        # against the state that holds the control's engine speed (no price)
        held = int(table.to_state[j]) if isinstance(table, ModalStage) else int(Mode.SPLIT)
        return (self.soc_change(k, j, soc, Mode.EV)
                - self.soc_change(k, j, soc, held))

    def _table_entry(self, k: int, j: int, soc: float, mode_before: Mode | int,
                     field: str) -> float:
        """``cost`` or ``dx`` of control j at step k in the table of ``mode_before`` (for a
        state-dependent table, at the grid state nearest ``soc``)."""
        table = self._stages.stage(k)
        if isinstance(table, ModalStage):
            if table.compact and not table.state_dependent:
                # one entry of a compact stage, without materialising the from-state's table
                cost, dx = _realised_modal(table, self.solution.grid, int(mode_before), j,
                                           float(soc))
                return cost if field == 'cost' else dx
            table = table.table(int(mode_before))
        values = getattr(table, field)
        if values.ndim == 1:
            return float(values[j])
        i = int(np.argmin(np.abs(self.problem.soc_grid - soc)))
        return float(values[i, j])

    def stage_cost(self, k: int, j: int, soc: float, mode_before: Mode | int = Mode.EV) -> float:
        """Stage cost (g) of control j at step k as the DP's table has it (switch costs from
        ``mode_before`` included; for a state-dependent table, at the grid state nearest
        ``soc``); +inf where the control is infeasible."""
        return self._table_entry(k, j, soc, mode_before, 'cost')

    def soc_change(self, k: int, j: int, soc: float, mode_before: Mode | int = Mode.EV) -> float:
        """SoC change over step k under control j as the DP's table has it (for a
        state-dependent table, at the grid state nearest ``soc``)."""
        return self._table_entry(k, j, soc, mode_before, 'dx')


def _decode(c: ControlSet, steps: list[int], j: np.ndarray, mode: np.ndarray,
            out: dict[str, np.ndarray], dt_s: float) -> None:
    """Write what the controls ``c[j]`` chosen at ``steps`` mean."""
    k = np.asarray(steps)
    mode[k] = c.mode[j]
    out['tau_e_nm'][k] = c.tau_e_nm[j]
    out['omega_e_rad_s'][k] = c.omega_e_rad_s[j]
    out['tau_m_nm'][k] = c.tau_m_nm[j]
    out['tau_g_nm'][k] = c.tau_g_nm[j]
    out['tau_b_nm'][k] = c.tau_b_nm[j]
    out['p_batt_w'][k] = c.p_batt_w[j]
    out['fuel_g'][k] = c.fuel_rate_g_s[j] * dt_s


def plan_route(params: VehicleParams, cycle: DriveCycle, grid: GridSpec | int = 2,
               model: ModelKind = 'exact', soc0: float = 0.6,
               terminal_half_width: float = TERMINAL_HALF_WIDTH,
               progress: Callable[[int, int], None] | None = None,
               workers: int | None = None, formulation: Formulation = 'drivable',
               switch_penalty_g: float = 0.0,
               infeasible: InfeasiblePolicy = 'error',
               speed_band_rpm: float | None = None) -> PlanResult:
    """Solve the DP for a route and simulate the optimal policy from ``soc0``.

    Args:
        params: the vehicle.
        cycle: the route at the control step (1 s).
        grid: a :class:`GridSpec` or a case number of Table 2 (1-4).
        model: ``'exact'`` or ``'baseline'`` demand torques.
        soc0: initial SoC, inside the grid bounds.
        terminal_half_width: |SoC(N) - SoC(0)| bound (0.005 in the paper).
        progress: called as ``progress(done, total)`` during the backward pass.
        workers: 1 to build stage tables in a forked second process during the backward
            pass, 0 not to; default :func:`~hev_dp_planner.plan.table_worker.workers_wanted`
            (on two or more cores; with the engine-speed state only when a core is free,
            at the lowest priority; ``HEV_DP_WORKERS`` overrides). Same result either way.
        formulation: ``'drivable'`` (default: x = (SoC, mode of the previous step), switch
            costs, engine drag, brake blending) or ``'paper'`` (problem 38-39 as printed).
        switch_penalty_g: drivability penalty per mode switch (g of fuel), drivable only.
        infeasible: ``'error'``: a step that no control meets is an InfeasibleError naming
            the steps; ``'best-effort'``: plan the closest achievable route instead
            (:func:`~hev_dp_planner.plan.feasibility.achievable_route`) and list its
            :attr:`PlanResult.deficits`.
        speed_band_rpm: drivable only: the width of the engine-speed bands of the discrete
            state in power-split, so that the DP prices every change of engine speed
            (docs/drivable.md); 0: no engine-speed state; default
            :data:`~hev_dp_planner.plan.problem.DEFAULT_SPEED_BAND_RPM` (drivable), 0 (paper).

    Raises:
        GridError: a grid that makes no sense, or soc0 outside the bounds.
        InfeasibleError: the terminal window is unreachable (names the step).
    """
    case = grid if isinstance(grid, int) else None
    if isinstance(grid, int):
        if grid not in CASES:
            raise GridError('case', grid, 'Table 2 has cases 1-4')
        spec = CASES[grid]
    else:
        spec = grid
    if not (spec.soc_min <= soc0 <= spec.soc_max):
        raise GridError('soc0', soc0, f'is outside the SoC bounds [{spec.soc_min}, '
                        f'{spec.soc_max}]')
    if infeasible not in INFEASIBLE_POLICIES:
        raise GridError('infeasible', infeasible, f'use one of {list(INFEASIBLE_POLICIES)}')
    if speed_band_rpm is None:
        speed_band_rpm = DEFAULT_SPEED_BAND_RPM if formulation == 'drivable' else 0.0
    problem = HevDpProblem(params, cycle, spec, model, formulation=formulation,
                           switch_penalty_g=switch_penalty_g, speed_band_rpm=speed_band_rpm)
    bad = infeasible_steps(problem)
    deficits: list[SpeedDeficit] = []
    if bad and infeasible == 'error':
        listed = ', '.join(map(str, bad[:10])) + (' ...' if len(bad) > 10 else '')
        raise InfeasibleError(f'the route asks more than the vehicle can give at {len(bad)} '
                              f'step(s): k = {listed} (no control meets them; '
                              "infeasible='best-effort' drives the closest achievable route)",
                              step=bad[0])
    if bad:
        achievable, deficits = achievable_route(problem)
        problem = HevDpProblem(params, achievable, spec, model, formulation=formulation,
                               switch_penalty_g=switch_penalty_g,
                               speed_band_rpm=speed_band_rpm)
    dp_grid = DPGrid(spec.soc_min, spec.soc_max, spec.dx_soc)
    window = TerminalWindow(soc0 - terminal_half_width, soc0 + terminal_half_width)
    t0 = time.perf_counter()
    order = _backward_order(problem)
    # the engine-speed state's tables are cheap beside its backward pass: a worker then
    # only where a core is free, at the lowest priority; other tables are most of the
    # solve: a worker of this process's priority, busy machine or not
    cheap_tables = formulation == 'drivable' and problem.speed_state
    use_worker = (workers_wanted(when_busy=not cheap_tables) if workers is None
                  else int(workers)) > 0 and len(order) >= _MIN_TABLES_FOR_WORKER
    if use_worker and not problem._tables:
        # one table to size the worker's shared slots by (the first the pass needs)
        problem.build_stages([order[0][1]])
        order = order[1:]
    worker = TableWorker(problem.stage, order, problem.pack_stage, problem.unpack_stage,
                         *_worker_hooks(problem), build_many=_batch_builder(problem),
                         chunk=problem.chunk_steps,
                         slot_bytes=_shared_slot_bytes(problem),
                         nice=WORKER_NICE if cheap_tables else 0) if use_worker else None
    stages = _CachedStages(problem, worker)
    modal = formulation == 'drivable'
    solution: DPSolution | ModalSolution
    try:
        if modal:
            solution = solve_modal(stages, dp_grid, window, progress=progress)
        else:
            solution = solve(stages, dp_grid, window, progress=progress)
    finally:
        if worker is not None:
            worker.close()
    solve_s = time.perf_counter() - t0
    if not solution.feasible:
        raise InfeasibleError(solution.message)
    t1 = time.perf_counter()
    mode_before = None
    if isinstance(solution, ModalSolution):
        mtraj = forward_modal(solution, stages, soc0, int(Mode.EV))
        x_traj, ctrl, stage_cost = mtraj.x, mtraj.control, mtraj.stage_cost
        mode_before = mtraj.d[:-1].astype(np.int8)
    else:
        traj = forward(solution, stages, dp_grid, window, soc0)
        x_traj, ctrl, stage_cost = traj.x, traj.control, traj.stage_cost
    n = problem.n_steps
    out = {name: np.zeros(n) for name in ('tau_e_nm', 'omega_e_rad_s', 'tau_m_nm', 'tau_g_nm',
                                          'tau_b_nm', 'p_batt_w', 'fuel_g')}
    mode = np.zeros(n, dtype=np.int8)
    # what the chosen control of every step does, all steps at once
    c = problem.decode(np.arange(n), np.asarray(ctrl))
    _decode(c, list(range(n)), np.arange(n), mode, out, problem.dt_s)
    forward_s = time.perf_counter() - t1
    result = PlanResult(case, cycle.name, model, spec, problem, solution,
                      cycle.time_s[:-1].copy(), problem.cycle.speed_m_s.copy(), mode,
                      out['tau_e_nm'], out['omega_e_rad_s'], out['tau_m_nm'], out['tau_g_nm'],
                      out['tau_b_nm'], out['p_batt_w'], out['fuel_g'],
                      np.asarray(stage_cost, dtype=float), np.asarray(x_traj, dtype=float),
                      np.asarray(ctrl, dtype=np.int64), solve_s, forward_s, stages, mode_before,
                        deficits, cycle)
    if mode_before is not None:
        # the start fuel the switch costs charge (HevDpProblem._modal_stage), in the step
        f = result.fired
        result.fuel_g[f & ~np.concatenate([[False], f[:-1]])] += params.engine.start_fuel_g
    return result
