"""The plant's next boundary state, predicted with the plant's own code (no ROS).

The planner sends the command for step k + 1 as soon as it has answered step k: it runs
:class:`hev_sim_node.plant.plant_core.PlantCore` (the plant's command rules and integrator) from the
measured state at k with the command for k and asks the policy at the predicted state. The
plant's integrator has no history (its result depends on the state, the command and the step
only), so when the plant ran step k with that command the prediction is the plant's state to
the last bit, and the early command is the one the measured state would have given; the
plant then never waits for it (lockstep) and never starts a step on the previous command
(real-time pacing). When the plant did something else (a vehicle file or coefficients of its
own, a command it did not get in time), the next prediction starts from the measured state
again, and the planner counts the miss.
"""

from __future__ import annotations

from hev_msgs_py.errors import SchemaError
from hev_msgs_py.schemas import PlantState as PlantStateMsg
from hev_msgs_py.schemas import PowertrainCommand, records_from_rows

from hev_sim_node.model.cycles import DriveCycle
from hev_sim_node.model.dynamics import Mode
from hev_sim_node.errors import HevModelError
from hev_sim_node.model.params import VehicleParams
from hev_sim_node.plant.plant_core import PlantCore
from hev_sim_node.model.simulation import PlantState

__all__ = ['PlantPredictor', 'same_physical_state']

_PHYSICAL = ('time_s', 'v_m_s', 'omega_e_rad_s', 'soc', 'fuel_g', 'mode', 'clutch_loss_j')


def same_physical_state(a: PlantStateMsg, b: PlantStateMsg) -> bool:
    """The same time, speeds, SoC, fuel, mode and clutch loss (the command counters aside)."""
    return all(getattr(a, n) == getattr(b, n) for n in _PHYSICAL)


class PlantPredictor:
    """One plant step ahead, with the plant's defaults (coefficients, tolerances, rules)."""

    def __init__(self, params: VehicleParams, cycle: DriveCycle, control_dt_s: float = 1.0,
                 coefficients: str = 'consistent') -> None:
        # one output per step: the end state does not depend on the number of sub-steps
        self.core = PlantCore(params, cycle, control_dt_s=control_dt_s, substeps=1,
                              coefficients=coefficients)

    def predict(self, state: PlantStateMsg, cmd: PowertrainCommand) -> PlantStateMsg | None:
        """The boundary state after step ``state.step_index`` run with ``cmd``; None when
        the plant would not run it as given (stale, beyond the limits, a failed step)."""
        core = self.core
        k = int(state.step_index)
        if cmd.step_index != k or k >= core.n_steps:
            return None
        core.state = PlantState(float(state.time_s), Mode(int(state.mode)),
                                float(state.omega_e_rad_s), float(state.v_m_s),
                                float(state.soc), float(state.fuel_g),
                                float(state.clutch_loss_j))
        core.step_index, core.substep_index = k, 0
        core.pending.clear()
        core.last_command = None
        missed = core.counters.missed_commands
        if core.offer(cmd) is not None:
            return None
        core.begin_step()
        if core.counters.missed_commands != missed:
            return None
        try:
            states = core.advance_step()
            rows = core.state_rows(states, core.substep_flows)
            return records_from_rows(PlantStateMsg, rows)[-1]
        except (HevModelError, SchemaError, ValueError, RuntimeError):
            return None
