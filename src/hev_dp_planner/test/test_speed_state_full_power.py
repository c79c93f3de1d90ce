"""A step at about the engine's full power with the engine-speed state (issue 11): the
bands' centre speeds miss it, a column between two centres meets it, and the step is driven
there rather than declared beyond the vehicle.

The step is synthetic 7200's step 4411 (``bench_dp_cases.py --routes synthetic-7200``, case
2): 15.66 m/s at 1.47 m/s^2. Power-split meets it only at 3250-3350 rpm with 130-135 Nm
(battery at 9.4-11.8 kW of its 12 kW); at the centre 3200 rpm the torque grid's 130 Nm
leaves the battery at 13.2 kW (the engine's 134.7 Nm there lies between grid points), and
from 3400 rpm up MG1 overspeeds."""

from __future__ import annotations

import numpy as np
import pytest

from hev_sim_node.model.cycles import DriveCycle
from hev_sim_node.model.dynamics import Mode
from hev_sim_node.model.params import load_vehicle_params

from hev_dp_planner.plan.feasibility import infeasible_steps
from hev_dp_planner.plan.planning import plan_route
from hev_dp_planner.plan.problem import CASES, HevDpProblem

V0, V1 = 14.924424544291405, 16.392468915632865     # synthetic 7200, step 4411


@pytest.fixture(scope='module')
def route() -> DriveCycle:
    # cruise, the full-power step, cruise
    v = np.array([14.5, V0, V1, 16.4, 16.4, 16.0])
    return DriveCycle('full-power-step', np.arange(v.size, dtype=float), v)


@pytest.fixture(scope='module')
def params():
    return load_vehicle_params()


def _split_rpm(pr: HevDpProblem, k: int, finite: np.ndarray) -> set[float]:
    return {round(pr.operating_point(k, int(j))[2] * 30.0 / np.pi)
            for j in np.flatnonzero(finite) if pr.operating_point(k, int(j))[0] == Mode.SPLIT}


def test_full_power_step_is_met_between_the_centres(params, route):
    pr = HevDpProblem(params, route, CASES[2], formulation='drivable', speed_band_rpm=200.0)
    c = pr._controls_between(V0, V1)
    met = pr._limits_ok(c)
    # only power-split off the centres meets the step: the vehicle can drive it
    assert met.any()
    assert set(np.round(c.omega_e_rad_s[met] * 30.0 / np.pi)) <= {3250.0, 3300.0, 3350.0}
    assert not pr.column_is_centre[np.rint(c.omega_e_rad_s[met] / (
        pr.grid.domega_e_rpm * np.pi / 30.0)).astype(int)].any()
    assert pr.step_feasible(V0, V1)
    assert infeasible_steps(pr) == []
    # that step's table offers those columns, each leading to its nearest band; the
    # others keep power-split at the centres only
    st = pr.stage(1)
    fin = np.isfinite(st.base.cost)
    assert _split_rpm(pr, 1, fin) == {3250, 3300, 3350}
    for j in np.flatnonzero(fin):
        _, _, w_e = pr.operating_point(1, int(j))
        b = int(pr.band_of_column[int(round(w_e / (pr.grid.domega_e_rpm * np.pi / 30.0)))])
        assert st.to_state[j] == pr.band_state[b]
        assert abs(pr.band_speed_rad_s[b] - w_e) <= 100.0 * np.pi / 30.0 + 1e-9
    for k in (0, 2, 3, 4):
        rpm = _split_rpm(pr, k, np.isfinite(pr.stage(k).base.cost))
        assert rpm and all(r % 200 == 0 for r in rpm)


def test_full_power_step_is_planned_with_the_engine_speed_state(params, route):
    r = plan_route(params, route, 2, 'exact', 0.6, formulation='drivable', workers=0)
    assert r.problem.speed_state
    assert np.isfinite(r.total_cost_g)
    assert int(r.mode[1]) == Mode.SPLIT
    assert round(float(r.omega_e_rad_s[1]) * 30.0 / np.pi) in (3250, 3300, 3350)
    # the mode-only state plans it too (it always offered every column)
    r0 = plan_route(params, route, 2, 'exact', 0.6, formulation='drivable', workers=0,
                    speed_band_rpm=0.0)
    assert np.isfinite(r0.total_cost_g)
