"""Where the closed loop leaves the plan: the plant's cost and SoC against the DP's tables,
step by step, summed by the kind of step.

At every step the planner looks its control up at the measured state; the DP's table says
what that control costs (eq. 33 with the switch costs of the discrete state) and how it
changes the SoC. The plant then does it. When the table is right, the closed loop costs what
the DP's value promised; where it is not, the plant's SoC drifts from what the table said and
the policy pays later to bring it back into the terminal window. This module drives the
closed loop (:func:`~hev_dp_planner.control.closed_loop.run_closed_loop`) and books each
step's plant cost (fuel plus Gamma_e times the battery energy) and SoC change against the
table's, by category:

- ``<from> -> <to>``: the discrete state the step began in and the mode the policy chose
  (``EV``, ``PAR``, ``SPLIT``, ``PAR_CUT``);
- power-split steps that stay in power-split split by the engine-speed change the planner
  asked for: ``SPLIT -> SPLIT, speed up`` / ``slow down`` (more than
  :data:`RAMP_RAD_S` either way) / ``held``;
- ``EV, engine spun up`` and ``SPLIT, engine spun down``: the planner's own steps before a
  start and before leaving power-split (the DP books these at the switch).

The SoC drift of a category times the DP's marginal value of SoC is roughly what the
category costs the closed loop. ``benchmarks/bench_closed_loop.py --breakdown`` prints it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hev_msgs_py.schemas import PlantState, PowertrainCommand
from hev_sim_node.model.battery import Battery
from hev_sim_node.model.dynamics import Mode

from hev_dp_planner.control.closed_loop import run_closed_loop
from hev_dp_planner.control.planner_core import PlannerCore
from hev_dp_planner.plan.planning import PlanResult
from hev_dp_planner.plan.problem import STATE_PARALLEL_CUT

__all__ = ['GapRow', 'GapBreakdown', 'gap_breakdown', 'RAMP_RAD_S']

RAMP_RAD_S = 20.0
"""Engine-speed change (rad/s) within a power-split step above which it counts as a ramp."""

_STATE_NAMES = {int(Mode.EV): 'EV', int(Mode.PARALLEL): 'PAR', int(Mode.SPLIT): 'SPLIT',
                STATE_PARALLEL_CUT: 'PAR_CUT'}


@dataclass(frozen=True)
class GapRow:
    """One category's steps: the plant against the DP's tables."""

    category: str
    steps: int
    plant_cost_g: float
    """Fuel plus Gamma_e times the battery energy, over the category's steps."""
    table_cost_g: float
    """The tables' stage costs of the controls applied (switch costs included)."""
    soc_drift: float
    """Sum of (the plant's SoC change - the tables' SoC change); a start the planner spins
    up one step early is booked where it spends it, as the drift correction books it."""


@dataclass(frozen=True)
class GapBreakdown:
    """The categories, with the loop's totals."""

    rows: tuple[GapRow, ...]
    plan_cost_g: float
    plant_cost_g: float
    plant_soc_final: float

    def table(self) -> str:
        """A plain-text table, largest SoC drift first."""
        lines = [f'{"step kind":30s} {"steps":>6s} {"plant g":>9s} {"table g":>9s} '
                 f'{"plant-table g":>13s} {"SoC drift":>10s}']
        for r in sorted(self.rows, key=lambda r: -abs(r.soc_drift)):
            lines.append(f'{r.category:30s} {r.steps:6d} {r.plant_cost_g:9.2f} '
                         f'{r.table_cost_g:9.2f} {r.plant_cost_g - r.table_cost_g:13.2f} '
                         f'{r.soc_drift:+10.4f}')
        lines.append(f'{"all steps":30s} {sum(r.steps for r in self.rows):6d} '
                     f'{sum(r.plant_cost_g for r in self.rows):9.2f} '
                     f'{sum(r.table_cost_g for r in self.rows):9.2f} '
                     f'{"":13s} {sum(r.soc_drift for r in self.rows):+10.4f}')
        lines.append(f'plan total {self.plan_cost_g:.2f} g; plant {self.plant_cost_g:.2f} g; '
                     f'plant final SoC {self.plant_soc_final:.4f}')
        return '\n'.join(lines)


def _category(d_before: int, planned: Mode, commanded: int, w_meas: float,
              w_asked: float) -> str:
    frm = _STATE_NAMES.get(d_before, str(d_before))
    if planned == Mode.EV and commanded == Mode.SPLIT:
        return 'EV, engine spun up'
    if d_before == Mode.SPLIT and planned != Mode.SPLIT and commanded == Mode.SPLIT:
        return 'SPLIT, engine spun down'
    if d_before == Mode.SPLIT and planned == Mode.SPLIT:
        dw = w_asked - w_meas
        kind = 'speed up' if dw > RAMP_RAD_S else 'slow down' if dw < -RAMP_RAD_S else 'held'
        return f'SPLIT -> SPLIT, {kind}'
    return f'{frm} -> {_STATE_NAMES.get(int(planned), str(int(planned)))}'



def gap_breakdown(plan: PlanResult, substeps: int = 10,
                  planner: PlannerCore | None = None) -> GapBreakdown:
    """Drive the plan's route in lockstep in this process (:func:`run_closed_loop`) and book
    every step against the DP's table. Only for the drivable formulation (its tables carry
    the discrete state)."""
    if plan.formulation != 'drivable':
        raise ValueError(f"formulation = {plan.formulation!r}: the breakdown needs the "
                         "drivable formulation's tables (plan with formulation='drivable')")
    params = plan.problem.params
    planner = PlannerCore(plan) if planner is None else planner
    battery = Battery.from_vehicle(params)
    gamma = params.cost.gamma_e_g_per_kj * 1e-3
    sums: dict[str, list[float]] = {}

    def book(state: PlantState, cmd: PowertrainCommand | None, after: PlantState) -> None:
        pc = planner.last_lookup
        if cmd is None or pc is None or pc.control_index < 0:
            return
        k, d = int(state.step_index), planner.last_state_index
        # an engine-speed band of power-split counts as power-split
        d_kind = STATE_PARALLEL_CUT if d == STATE_PARALLEL_CUT else int(
            plan.problem.state_mode[d])
        soc0, soc1 = float(state.soc), float(after.soc)
        plant = (float(after.fuel_g) - float(state.fuel_g)
                 + gamma * battery.electric_energy_j([soc0, soc1]))
        table_cost = plan.stage_cost(k, pc.control_index, soc0, d)
        booked = planner.booked
        if booked is not None and booked[0] == k:
            table_dx = booked[2]
        else:
            table_dx = plan.soc_change(k, pc.control_index, soc0, d)
        cat = _category(d_kind, pc.mode, int(cmd.mode), float(state.omega_e_rad_s),
                        float(cmd.omega_e_ref_rad_s))
        acc = sums.setdefault(cat, [0, 0.0, 0.0, 0.0])
        acc[0] += 1
        acc[1] += plant
        acc[2] += table_cost if np.isfinite(table_cost) else 0.0
        acc[3] += (soc1 - soc0) - table_dx

    cl = run_closed_loop(plan, substeps=substeps, planner=planner, on_step=book)
    return GapBreakdown(tuple(GapRow(c, int(a[0]), a[1], a[2], a[3]) for c, a in sums.items()),
                        plan.total_cost_g, cl.equivalent_cost_g, cl.soc_final)
