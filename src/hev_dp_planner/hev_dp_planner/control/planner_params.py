"""The planner node's parameters (ROS-free): declared, validated and shown by ``--help``
through :class:`hev_sim_node.plant.node_params.NodeSpec`, like those of the other three nodes."""

from __future__ import annotations

from hev_sim_node.plant.node_params import NAMESPACE, ROUTE, VEHICLE_FILE, NodeSpec, ParamSpec

from hev_dp_planner.plan.feasibility import INFEASIBLE_POLICIES
from hev_dp_planner.plan.problem import DEFAULT_SPEED_BAND_RPM, FORMULATIONS

__all__ = ['EARLY_STEPS', 'PLANNER', 'ECMS']

EARLY_STEPS = 3
"""Commands the planner sends ahead of their step (a stall of the planner or the plant of up
to two steps of wall time then costs no command)."""


PLANNER = NodeSpec(
    prog='planner',
    summary='Solves the DP for the route, publishes the plan once (latched) and answers '
            'every step-boundary state of the plant with the command of that step.',
    example='planner --ros-args -r __ns:=/car1 -p route:=nedc -p case:=2 -p use_sim_time:=true',
    params=(
        VEHICLE_FILE,
        ROUTE,
        ParamSpec('case', 2, 'DP grid of Table 2 (1-4)', 1, 4, rule='Table 2 has cases 1-4'),
        ParamSpec('model', 'exact', "the planner's model", choices=('exact', 'baseline')),
        ParamSpec('soc0', 0.6, 'initial SoC of the plan', 0.0, 1.0,
                  rule='outside the SoC bounds [0, 1]'),
        NAMESPACE,
        ParamSpec('summary_file', '', "JSON file for the plan's totals ('' = none)"),
        ParamSpec('exit_when_done', False, 'exit after the route'),
        ParamSpec('min_subscribers', 1, 'matched command subscriptions to wait for before the '
                  'first command', 1, 10000, rule='needs at least 1 (the plant)'),
        ParamSpec('match_timeout_s', 10.0, 'wall time to wait for min_subscribers, s', 0.0,
                  86400.0, low_open=True, rule='must be a positive number of seconds'),
        ParamSpec('formulation', 'drivable', "'drivable' (SoC and mode as state, switch costs, "
                  "engine drag) or 'paper' (problem 38-39)", choices=tuple(FORMULATIONS)),
        ParamSpec('switch_penalty_g', 0.0, 'drivability penalty per mode switch, g', 0.0, 1e6),
        ParamSpec('speed_band_rpm', DEFAULT_SPEED_BAND_RPM, 'drivable: width of the '
                  "engine-speed bands of the DP's state in power-split, rpm (0: mode only)",
                  0.0, 5000.0, rule='must be 0 (no engine-speed state) or a width in rpm'),
        ParamSpec('infeasible', 'error', "'error' or 'best-effort' for steps beyond the "
                  'vehicle', choices=tuple(INFEASIBLE_POLICIES)),
        ParamSpec('drift_correction', True, 'hold the terminal window in closed loop'),
        ParamSpec('early_steps', EARLY_STEPS, 'commands sent ahead of their step, from the '
                  'predicted states (0: none)', 0, 9,
                  rule='an integer in 0..9 (the plant keeps 10 steps of commands)'),
    ),
)


def _check_soc_target(value: float) -> None:
    if value >= 0.0 and not 0.0 <= value <= 1.0:
        raise ValueError(f'soc_target = {value!r}: must lie inside the SoC bounds [0, 1] '
                         '(or < 0: soc0)')


def _ecms_params() -> tuple[ParamSpec, ...]:
    from hev_dp_planner.control.ecms_core import DEFAULT_ECMS
    shared = tuple(p for p in PLANNER.params
                   if p.name not in ('infeasible', 'drift_correction', 'speed_band_rpm'))
    gains = (
        ('s0_g_per_kj', 's at the target SoC, g of fuel per kJ of electrochemical energy'),
        ('kp_g_per_kj', 'proportional gain, g/kJ per unit of SoC below the target'),
        ('ki_g_per_kj_s', 'integral gain, g/kJ per (unit of SoC x s)'),
        ('s_min_g_per_kj', 'lower clamp of s, g/kJ'),
        ('s_max_g_per_kj', 'upper clamp of s, g/kJ'),
    )
    return shared + tuple(
        ParamSpec(name, float(getattr(DEFAULT_ECMS, name)), text, 0.0, None,
                  rule='must be a finite number >= 0') for name, text in gains) + (
        ParamSpec('soc_target', -1.0, 'SoC the feedback holds (< 0: soc0)',
                  check=_check_soc_target),)


ECMS = NodeSpec(
    prog='ecms',
    summary='Adaptive ECMS on the planner\'s command topic: at every step boundary the control '
            "of the step's stage table that minimises fuel + s(t) x the battery's "
            'electrochemical energy, s(t) from a PI on the SoC; causal (the route\'s current '
            'and next speed only). Publishes its open-loop forecast as the plan.',
    example='ecms --ros-args -r __ns:=/car1 -p route:=nedc -p case:=2 -p use_sim_time:=true',
    params=_ecms_params(),
)
