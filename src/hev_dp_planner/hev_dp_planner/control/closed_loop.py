"""The closed loop in one process, without ROS: the planner's core commands the plant's core.

The graph's lockstep loop (plant, planner; no recorder) with the same two classes the nodes
wrap: :class:`~hev_dp_planner.control.planner_core.PlannerCore` answers every step-boundary state,
:class:`~hev_sim_node.plant.plant_core.PlantCore` takes the command and integrates the step. The
plant's state rows are built as the node builds them (not sent), so the last state is the
one the graph would publish, and the graph gives the same fuel and SoC to the last digit.
A step that cannot be integrated runs on the safe command, as the plant node does. Used by
``benchmarks/bench_graph.py`` (the in-process reference), ``benchmarks/bench_closed_loop.py``
and ``hev-sweep`` (every job's drive).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Callable, Optional

import numpy as np

from hev_msgs_py.schemas import (PlantState, PowertrainCommand, check_rows, records_from_rows,
                                 schema_of)
from hev_sim_node.model.battery import Battery
from hev_sim_node.model.cycles import DriveCycle
from hev_sim_node.model.dynamics import Mode
from hev_sim_node.model.params import VehicleParams
from hev_sim_node.plant.plant_core import PlantCore

from hev_dp_planner.control.planner_core import PlannerCore
from hev_dp_planner.plan.planning import PlanResult

__all__ = ['ClosedLoopResult', 'run_closed_loop', 'StepObserver', 'DEFICIT_TOLERANCE_M_S']

DEFICIT_TOLERANCE_M_S = 2.0 / 3.6
"""A step whose end speed is below the route's by more than this is a deficit step: the
+-2 km/h speed-trace tolerance of the regulatory chassis-dynamometer tests (UN ECE R83
Annex 4a, WLTP GTR 15)."""

# columns of the PlantState wire rows (PlantCore.state_rows)
_COLUMNS = [schema_of(PlantState).index(n) for n in ('v_m_s', 'omega_e_rad_s', 'soc', 'fuel_g',
                                                    'mode')]


@dataclass(frozen=True)
class ClosedLoopResult:
    """What the plant did under the planner over the whole route."""

    fuel_g: float
    equivalent_cost_g: float
    """Fuel plus Gamma_e times the battery energy drawn, eq. (33) with (36)."""
    battery_energy_kj: float
    """Electric energy drawn from the battery (> 0 discharged, < 0 charged), kJ."""
    soc_final: float
    engine_starts: int
    """The plant's count: steps that began with the engine fuelled after one without."""
    mode_switches: int
    """Changes of the plant's mode from step to step (from EV at the start)."""
    deficit_steps: int
    """Steps that end more than :data:`DEFICIT_TOLERANCE_M_S` below the route speed."""
    max_speed_deficit_m_s: float
    missed_commands: int
    rejected_commands: int
    lookups_failed: int
    abandoned_steps: int
    """Steps that could not be integrated and ran on the safe command (as the node does)."""
    n_steps: int
    route_s: float
    drive_seconds: float
    """Wall time of the loop (the DP solve not included)."""
    soc: np.ndarray = field(repr=False, compare=False)
    """SoC at every step boundary (n_steps + 1 values)."""

    @property
    def real_time_factor(self) -> float:
        return self.route_s / self.drive_seconds if self.drive_seconds > 0 else float('inf')

    def as_dict(self) -> dict[str, float | int]:
        out = asdict(self)
        del out['soc']
        return out


StepObserver = Callable[[PlantState, Optional[PowertrainCommand], PlantState], None]
"""What :func:`run_closed_loop` calls after each step: state before, command, state after."""


def _check_state_rows(rows: np.ndarray) -> np.ndarray:
    return check_rows(PlantState, rows)


def run_closed_loop(plan: PlanResult, soc0: float | None = None, substeps: int = 10,
                    params: VehicleParams | None = None, cycle: DriveCycle | None = None,
                    planner: PlannerCore | None = None,
                    on_step: StepObserver | None = None) -> ClosedLoopResult:
    """Drive the plan's route with the plant in lockstep, in this process.

    Args:
        plan: the DP plan (its policy is looked up at the measured state).
        soc0: the plant's initial SoC; default the plan's.
        substeps: plant sub-steps per control step (10, the graph's 10 Hz states).
        params: the plant's vehicle; default the plan's.
        cycle: the plant's route; default the plan's (the achievable route of a best-effort
            plan: the route as asked is ``plan.route``).
        planner: the planner core (default ``PlannerCore(plan)``).
        on_step: called after every step as ``on_step(state_before, command, state_after)``
            (the command None when the planner had none); its time counts in the loop's.
    """
    params = plan.problem.params if params is None else params
    cycle = plan.problem.cycle if cycle is None else cycle
    soc0 = float(plan.soc[0]) if soc0 is None else float(soc0)
    planner = PlannerCore(plan) if planner is None else planner
    core = PlantCore(params, cycle, soc0, plan.problem.dt_s, substeps)
    state = core.state_message()
    first = np.array([[state.v_m_s, state.omega_e_rad_s, state.soc, state.fuel_g,
                       float(state.mode)]])
    blocks = []
    t0 = time.perf_counter()
    while not core.done:
        cmd = planner.command(state)
        if cmd is not None:
            core.offer(cmd)
        core.begin_step()
        # as the plant node does: every row checked (a NaN abandons the step for the safe
        # command); the planner needs the record of the last one only
        rows, _, _, _ = core.run_or_safe(core.advance_step, _check_state_rows)
        after = records_from_rows(PlantState, rows[-1:])[0]
        if on_step is not None:
            on_step(state, cmd, after)
        state = after
        blocks.append(rows)
    wall = time.perf_counter() - t0
    cols = np.vstack([first] + [b[:, _COLUMNS] for b in blocks])
    v, soc, mode = cols[:, 0], cols[:, 2], cols[:, 4].astype(np.int64)
    battery_j = Battery.from_vehicle(params).electric_energy_j(soc)
    fuel = float(state.fuel_g)
    # speed and mode at the end of each step against the route there
    v_end = v[::substeps][1:core.n_steps + 1]
    mode_end = mode[::substeps][1:core.n_steps + 1]
    deficit = np.asarray(cycle.speed_m_s[1:v_end.size + 1]) - v_end
    switches = int(np.sum(mode_end[1:] != mode_end[:-1]) + (mode_end[0] != Mode.EV))
    return ClosedLoopResult(
        fuel_g=fuel,
        equivalent_cost_g=fuel + params.cost.gamma_e_g_per_kj * 1e-3 * battery_j,
        battery_energy_kj=battery_j * 1e-3, soc_final=float(state.soc),
        engine_starts=core.counters.engine_starts, mode_switches=switches,
        deficit_steps=int(np.count_nonzero(deficit > DEFICIT_TOLERANCE_M_S)),
        max_speed_deficit_m_s=float(max(deficit.max(initial=0.0), 0.0)),
        missed_commands=core.counters.missed_commands,
        rejected_commands=core.counters.rejected_commands,
        lookups_failed=planner.lookups_failed,
        abandoned_steps=core.counters.abandoned_steps,
        n_steps=core.n_steps, route_s=core.n_steps * core.control_dt_s, drive_seconds=wall,
        soc=soc[::substeps].copy())
