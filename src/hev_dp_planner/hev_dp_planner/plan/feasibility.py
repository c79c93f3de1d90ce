"""Routes beyond the vehicle: which steps no control can meet, and the closest route it can.

A step from v(k) to v(k+1) that no control meets (motor, generator and engine torque, speed
and battery power limits, in every mode) makes problem (38) infeasible. With
``infeasible='best-effort'`` the planner drives instead the *achievable route*: forwards from
the start, each step keeps its route speed where some control meets it, and otherwise ends at
the highest speed that some control still reaches (maximum tractive effort); the next step
starts from there and catches up with the route as soon as it can. Every step whose end
speed falls short is a :class:`SpeedDeficit`, reported like a trace miss.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from hev_sim_node.model.cycles import DriveCycle

from hev_dp_planner.plan.problem import HevDpProblem

__all__ = ['InfeasiblePolicy', 'INFEASIBLE_POLICIES', 'SpeedDeficit', 'infeasible_steps',
           'achievable_route']

InfeasiblePolicy = Literal['error', 'best-effort']
INFEASIBLE_POLICIES: tuple[str, ...] = ('error', 'best-effort')

#: speed resolution of the search for the highest reachable end speed (m/s)
_SPEED_TOL_M_S = 1e-3


@dataclass(frozen=True)
class SpeedDeficit:
    """A step whose route speed the vehicle cannot reach."""

    step: int
    route_speed_m_s: float
    """v(k+1) of the route."""
    achievable_speed_m_s: float
    """The highest speed some control reaches at the end of the step (the plan's)."""

    @property
    def deficit_m_s(self) -> float:
        return self.route_speed_m_s - self.achievable_speed_m_s

    def as_dict(self) -> dict[str, float]:
        return {'step': self.step, 'route_speed_m_s': self.route_speed_m_s,
                'achievable_speed_m_s': self.achievable_speed_m_s,
                'deficit_m_s': self.deficit_m_s}


def infeasible_steps(problem: HevDpProblem) -> list[int]:
    """Steps of the route that no control meets."""
    v = problem.cycle.speed_m_s
    return [k for k in range(problem.n_steps)
            if not problem.step_feasible(float(v[k]), float(v[k + 1]))]


def _highest_reachable(problem: HevDpProblem, v0: float, v1: float) -> float:
    """The highest end speed in [0, v1] that some control reaches from v0 (bisection; the
    feasible end speeds from v0 form an interval whose top is below v1 here)."""
    if not problem.step_feasible(v0, 0.0):
        return v0        # not even braking to rest: hold the speed as the last resort
    lo, hi = 0.0, v1
    for _ in range(60):
        if hi - lo <= _SPEED_TOL_M_S:
            break
        mid = 0.5 * (lo + hi)
        if problem.step_feasible(v0, mid):
            lo = mid
        else:
            hi = mid
    return lo


def achievable_route(problem: HevDpProblem) -> tuple[DriveCycle, list[SpeedDeficit]]:
    """The closest route the vehicle can drive, and the steps where it falls short.

    Returns the problem's own cycle (and no deficit) when every step is feasible.
    """
    cycle = problem.cycle
    v_route = cycle.speed_m_s
    if not infeasible_steps(problem):
        return cycle, []
    v = v_route.astype(float).copy()
    deficits: list[SpeedDeficit] = []
    for k in range(problem.n_steps):
        if problem.step_feasible(float(v[k]), float(v_route[k + 1])):
            v[k + 1] = v_route[k + 1]
            continue
        v[k + 1] = _highest_reachable(problem, float(v[k]), float(v_route[k + 1]))
        deficits.append(SpeedDeficit(k, float(v_route[k + 1]), float(v[k + 1])))
    return DriveCycle(cycle.name, cycle.time_s.copy(), np.maximum(v, 0.0)), deficits
