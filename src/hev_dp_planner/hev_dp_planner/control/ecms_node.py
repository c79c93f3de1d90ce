"""ECMS node: a causal energy manager on the planner's command topic (adaptive ECMS).

Executable ``ecms`` (``ros2 run hev_dp_planner ecms``)::

    ecms --ros-args -p route:=nedc -p case:=2 -p use_sim_time:=true

The same node as ``planner`` (:class:`~hev_dp_planner.control.planner_node.PlannerNode`: the same
command schema, the same lockstep and real-time behaviour, commands sent ahead from the
predicted states, joining, re-synchronisation, ``route done``) with another controller: at
every step boundary :mod:`hev_dp_planner.control.ecms_core` picks the control of the DP's stage
table of that step that minimises fuel + s(t) x the battery's electrochemical energy at the
measured SoC and discrete mode state, and turns it into the command the DP planner's core
would give for it. It needs no DP solve and reads the route only at the current and the next
step. At start it publishes once, on ``<ns>/plan``, its forecast: the ECMS run open loop on
the tables from ``soc0`` (``model_code`` 2), so ``hev-compare`` reads an ECMS bag like a
planner's.

Parameters: those of ``planner`` without ``infeasible`` and ``drift_correction``
(``vehicle_file``, ``route``, ``case`` (2: the candidate grid), ``model``, ``soc0``,
``namespace``, ``summary_file``, ``exit_when_done``, ``min_subscribers``, ``match_timeout_s``,
``early_steps``, ``formulation``, ``switch_penalty_g``), and the equivalence factor's
(:class:`~hev_dp_planner.control.ecms_core.EcmsParams`, defaults there): ``s0_g_per_kj``,
``kp_g_per_kj``, ``ki_g_per_kj_s``, ``soc_target`` (default: ``soc0``),
``s_min_g_per_kj``, ``s_max_g_per_kj``. A bad value (a negative gain, a target outside the
SoC bounds) stops the node with one line naming it, exit code 2.
"""

from __future__ import annotations

import sys
import time
from typing import Any

from rclpy.exceptions import ParameterException

from hev_msgs_py.schemas import PlannedTrajectory
from hev_sim_node.model.cycles import DriveCycle
from hev_sim_node.errors import HevModelError
from hev_sim_node.plant.node_params import NodeSpec
from hev_sim_node.model.params import VehicleParams
from hev_sim_node.plant.ros_executor import run_node

from hev_dp_planner.control.ecms_core import EcmsCore, EcmsParams, EcmsPolicy, ecms_forecast, \
    forecast_message, make_ecms_core
from hev_dp_planner.errors import DPError, GridError
from hev_dp_planner.control.planner_node import PlannerNode, _spin, write_summary
from hev_dp_planner.control.planner_params import ECMS
from hev_dp_planner.plan.problem import CASES

__all__ = ['EcmsNode', 'main', 'ECMS_PARAMETERS']

#: ROS parameter -> EcmsParams field (same names)
ECMS_PARAMETERS = ('s0_g_per_kj', 'kp_g_per_kj', 'ki_g_per_kj_s', 's_min_g_per_kj',
                   's_max_g_per_kj')


class EcmsNode(PlannerNode):
    """:class:`PlannerNode`'s wiring with :func:`make_ecms_core` as the controller."""

    NODE_NAME = 'ecms'
    SPEC: NodeSpec = ECMS

    def _make_controller(self, params: VehicleParams, cycle: DriveCycle, cfg: dict[str, Any]
                         ) -> tuple[EcmsPolicy, EcmsCore, PlannedTrajectory]:
        case, model, formulation = cfg['case'], cfg['model'], cfg['formulation']
        spec = CASES[case]
        soc0 = cfg['soc0']
        if not spec.soc_min <= soc0 <= spec.soc_max:
            raise GridError('soc0', soc0, f'is outside the SoC bounds [{spec.soc_min}, '
                            f'{spec.soc_max}]')
        target = cfg['soc_target']
        ecms = EcmsParams(**{name: cfg[name] for name in ECMS_PARAMETERS},
                          soc_target=soc0 if target < 0.0 else target)
        ecms.validate(spec.soc_min, spec.soc_max)
        log = self.get_logger()
        t0 = time.perf_counter()
        core = make_ecms_core(params, cycle, case, ecms, model,  # type: ignore[arg-type]
                              formulation, cfg['switch_penalty_g'], soc0)
        policy: EcmsPolicy = core.plan          # type: ignore[assignment]
        fc = ecms_forecast(policy, soc0)
        fuel = float(fc.columns['fuel_g'].sum())
        km = cycle.distance_m / 1000.0
        litres = fuel / params.cost.fuel_density_g_per_l
        summary = {
            'controller': 'ecms', 'case': case, 'cycle': cycle.name, 'model': model,
            'formulation': formulation, 'n_steps': policy.n_steps, 'ecms': ecms.__dict__,
            'solve_seconds': round(time.perf_counter() - t0, 4),
            'total_cost_g': fc.total_cost_g, 'fuel_g': fuel, 'distance_km': km,
            'km_per_l': km / litres if litres > 0 else float('inf'),
            'soc_initial': soc0, 'soc_final': float(fc.soc[-1]),
        }
        log.info(f"ecms: s0 {ecms.s0_g_per_kj:g} g/kJ, kp {ecms.kp_g_per_kj:g}, ki "
                 f"{ecms.ki_g_per_kj_s:g}, target SoC {ecms.soc_target:g}; forecast on the "
                 f"tables in {summary['solve_seconds']:.2f} s: cost {fc.total_cost_g:.2f} g, "
                 f"SoC {soc0:.4f} -> {fc.soc[-1]:.4f}")
        write_summary(cfg['summary_file'], summary)
        return policy, core, forecast_message(policy, fc, soc0)


def main(args: list[str] | None = None) -> int:
    return run_node('ecms', EcmsNode, _spin, (HevModelError, DPError, ParameterException),
                    args, spec=ECMS)


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
