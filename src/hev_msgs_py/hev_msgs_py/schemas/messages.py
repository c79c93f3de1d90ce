"""The plant's state and the controller's command: :class:`PlantState`,
:class:`PowertrainCommand`."""

from __future__ import annotations

from .description import Schema
from .modes import Mode, clutches_of, mode_from_clutches
from .records import Record, _record, count, flag, spec
from .validation import _CLUTCH_CHECK, _MODE_CHECK

__all__ = ['PlantState', 'PowertrainCommand', 'PLANT_STATE', 'POWERTRAIN_COMMAND']


@_record(
    'PlantState',
    1,
    description='state of the plant after a step, published once per plant step',
    checks=(_CLUTCH_CHECK, _MODE_CHECK),
)
class PlantState(Record):
    """State of the simulated two-PG HEV after ``step_index`` steps (``hev_msgs_py/PlantState@1``).

    Speeds in rad/s, torques in N*m (motoring positive for the machines), power in W (battery
    discharging positive), fuel in g, time in s. Counters are cumulative since the plant start.
    """

    time_s: float = spec('s', 'simulation time of this state (= step_index * dt_s)', minimum=0.0)
    v_m_s: float = spec('m/s', 'vehicle speed')
    omega_e_rad_s: float = spec('rad/s', 'engine speed')
    omega_g_rad_s: float = spec('rad/s', 'generator (MG1) speed')
    omega_m_rad_s: float = spec('rad/s', 'motor (MG2) speed')
    tau_e_nm: float = spec('N*m', 'engine torque applied over the last step')
    tau_g_nm: float = spec('N*m', 'generator torque applied over the last step; > 0 motoring')
    tau_m_nm: float = spec('N*m', 'motor torque applied over the last step; > 0 motoring')
    tau_b_nm: float = spec(
        'N*m', 'friction brake torque at the wheels; a magnitude, >= 0', minimum=0.0
    )
    soc: float = spec(
        '1', 'battery state of charge; a fraction in [0, 1]', minimum=0.0, maximum=1.0
    )
    p_batt_w: float = spec('W', 'battery power over the last step; > 0 discharging')
    fuel_rate_g_s: float = spec('g/s', 'fuel mass flow over the last step', minimum=0.0)
    fuel_g: float = spec('g', 'fuel burned since the start of the route', minimum=0.0)
    mode: Mode = spec(
        '-', 'operating mode = mode_from_clutches(u_c1, u_c2): 0 EV, 1 parallel, 2 power-split',
        enum=Mode,
    )
    u_c1: int = flag('clutch 1 state: 0 open, 1 engaged')
    u_c2: int = flag('clutch 2 state: 0 open, 1 engaged')
    clutch_loss_j: float = spec(
        'J', 'energy dissipated by clutch engagements since the start', minimum=0.0
    )
    step_index: int = count(
        'steps completed; the command for the next step carries this step_index'
    )
    rejected_commands: int = count('commands rejected, all reasons')
    missed_commands: int = count(
        'steps run without a valid command for that step (last one held)'
    )
    rejected_bad_schema: int = count(
        'rejected: wrong label/version/length/layout or a BadValue other than the clutches'
    )
    rejected_nonfinite: int = count('rejected: NaN or inf in a field')
    rejected_bad_clutch: int = count('rejected: clutch flag not 0/1 or the pair (1, 0)')
    rejected_torque_limit: int = count(
        'rejected by the plant: torque or speed outside the component limits'
    )
    rejected_stale_step: int = count(
        'rejected by the plant: step_index below the plant step_index (stale) or '
        'max_lookahead_steps or more ahead of it'
    )


@_record(
    'PowertrainCommand',
    1,
    description='control for one plant step, published by the planner',
    checks=(_CLUTCH_CHECK,),
)
class PowertrainCommand(Record):
    """Control of one plant step (``hev_msgs_py/PowertrainCommand@1``); torques in N*m.

    ``step_index`` k: the command applies over [k*dt_s, (k+1)*dt_s], taking the plant from
    the PlantState with step_index k to k+1.
    """

    step_index: int = count(
        'plant step this command is for (stale if below the plant step_index)'
    )
    u_c1: int = flag('clutch 1: 0 open, 1 engaged')
    u_c2: int = flag('clutch 2: 0 open, 1 engaged; (u_c1, u_c2) in (0,0) (1,1) (0,1)')
    tau_e_nm: float = spec('N*m', 'engine torque request; < 0 asks a fuel cut (the engine is '
                           'then dragged)')
    omega_e_ref_rad_s: float = spec(
        'rad/s', 'engine speed reference (power-split, where engine speed is a free state)'
    )
    tau_g_nm: float = spec('N*m', 'generator (MG1) torque request; > 0 motoring')
    tau_m_nm: float = spec('N*m', 'motor (MG2) torque request; > 0 motoring')
    tau_b_nm: float = spec(
        'N*m', 'friction brake torque at the wheels; a magnitude, >= 0', minimum=0.0
    )

    @property
    def mode(self) -> Mode:
        """Mode of the clutch pair."""
        return mode_from_clutches(self.u_c1, self.u_c2)

    @classmethod
    def for_mode(
        cls,
        mode: Mode | int,
        *,
        step_index: int,
        tau_e_nm: float = 0.0,
        omega_e_ref_rad_s: float = 0.0,
        tau_g_nm: float = 0.0,
        tau_m_nm: float = 0.0,
        tau_b_nm: float = 0.0,
    ) -> PowertrainCommand:
        """Command with the clutch pair of ``mode`` (:func:`clutches_of`)."""
        c1, c2 = clutches_of(mode)
        return cls(
            step_index=step_index,
            u_c1=c1,
            u_c2=c2,
            tau_e_nm=tau_e_nm,
            omega_e_ref_rad_s=omega_e_ref_rad_s,
            tau_g_nm=tau_g_nm,
            tau_m_nm=tau_m_nm,
            tau_b_nm=tau_b_nm,
        )


PLANT_STATE: Schema[PlantState] = PlantState.SCHEMA
POWERTRAIN_COMMAND: Schema[PowertrainCommand] = PowertrainCommand.SCHEMA
