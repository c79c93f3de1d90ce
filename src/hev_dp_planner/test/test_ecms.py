"""The adaptive ECMS (:mod:`hev_dp_planner.control.ecms_core`): against the DP where the DP's
equivalence factor is known, its SoC feedback on NEDC, its parameters, its command path."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from hev_sim_node.model.cycles import DriveCycle, get_cycle
from hev_sim_node.model.dynamics import Mode
from hev_sim_node.model.params import load_vehicle_params

from hev_dp_planner.control.closed_loop import run_closed_loop
from hev_dp_planner.control.ecms_core import (DEFAULT_ECMS, EcmsParams, EcmsPolicy, ecms_forecast,
                                              equivalence_from_costate, hindsight_equivalence,
                                              make_ecms_core)
from hev_dp_planner.errors import GridError
from hev_dp_planner.control.planner_core import PlannerCore
from hev_dp_planner.plan.planning import plan_route
from hev_dp_planner.plan.problem import CASES, HevDpProblem

PARAMS = load_vehicle_params()
N_WAVE = 121


def _wave() -> DriveCycle:
    """Two minutes between 45 and 75 km/h: EV, parallel and power-split all optimal
    somewhere, and every step's table different."""
    t = np.arange(float(N_WAVE))
    return DriveCycle('wave', t, (60.0 + 15.0 * np.sin(t / 10.0)) / 3.6)


def _ece() -> DriveCycle:
    nedc = get_cycle('nedc')
    return DriveCycle('ece_120s', nedc.time_s[:N_WAVE].copy(), nedc.speed_m_s[:N_WAVE].copy())


@pytest.mark.parametrize('formulation', ['paper', 'drivable'])
@pytest.mark.parametrize('gamma_g_per_kj', [None, 0.07])
@pytest.mark.parametrize('route', [_wave, _ece])
def test_ecms_reproduces_the_dp_where_its_costate_is_constant(formulation, gamma_g_per_kj,
                                                              route):
    """A route on which the DP's optimal s is constant, and ECMS with that s.

    Construction: the battery model is the paper's (constant U_o, R_b), so no stage cost
    depends on the SoC; the route is two minutes long and the terminal window |SoC(N) -
    SoC(0)| <= 0.35, wider than any SoC the vehicle reaches in two minutes (checked below:
    the plan stays strictly inside it and inside the grid's bounds). Then V_{k+1}(x, d) does
    not depend on x on the reachable set: the costate lambda = dV/dx is 0 at every step
    (checked: below 0.01 g per unit of SoC, against some 250 on NEDC), and
    the DP's decision ``argmin cost_j + V_{k+1}(x + dx_j, d_j)`` is ``argmin cost_j +
    lambda dx_j + (an offset per discrete state)`` with the one constant s = Gamma_e -
    lambda / (U_o Q_b) = Gamma_e (:func:`equivalence_from_costate`). With Gamma_e = 0.07
    g/kJ the DP runs on a vehicle of that Gamma_e and the ECMS on the tables of the default
    vehicle (Gamma_e 0.0129): its s = 0.07 then makes up the whole price of the battery's
    energy, the (s - Gamma_e) E term of the ECMS cost. In the drivable formulation the
    offsets between discrete states (the future switch costs) are what the ECMS does not
    see; the issue asks for 95 % of the steps; all of them agree here."""
    cycle = route()
    dp_params = PARAMS if gamma_g_per_kj is None else replace(
        PARAMS, cost=replace(PARAMS.cost, gamma_e_g_per_kj=gamma_g_per_kj))
    # the ECMS runs on the mode-only discrete state: the DP it is compared with too
    plan = plan_route(dp_params, cycle, 2, formulation=formulation, soc0=0.6,
                      terminal_half_width=0.35, workers=0, speed_band_rpm=0.0)
    # the construction holds: nothing binds
    assert 0.25 + 0.02 < plan.soc.min() and plan.soc.max() < 0.95 - 0.02, plan.soc
    sol = plan.solution
    d_next = plan.mode_before if plan.mode_before is not None else np.zeros(plan.n_steps)
    for k in range(1, plan.n_steps, 10):          # V_k flat around the trajectory
        x = float(plan.soc[k])
        if plan.mode_before is not None:
            vals = [sol.value_at(k, x + h, int(d_next[k])) for h in (-0.01, 0.0, 0.01)]
        else:
            vals = [sol.value_at(k, x + h) for h in (-0.01, 0.0, 0.01)]
        assert max(vals) - min(vals) < 1e-4, (k, vals)   # |lambda| < 0.01 g per unit SoC
    s = dp_params.cost.gamma_e_g_per_kj
    assert equivalence_from_costate(plan.problem, 0.0) == pytest.approx(s)
    problem = HevDpProblem(PARAMS, cycle, CASES[2], formulation=formulation)
    policy = EcmsPolicy(problem, EcmsParams.constant(s))
    policy.power_margin = False        # the ECMS's own rule (the DP has no such margin)
    same = [policy.choose(k, float(plan.soc[k]), int(d_next[k]), s)[0] == int(plan.control[k])
            for k in range(plan.n_steps)]
    assert np.mean(same) >= 0.95, np.flatnonzero(~np.asarray(same))


def test_feedback_brings_soc_055_back_into_the_window_of_06_on_nedc():
    """The default gains: a run from SoC 0.55 (target 0.6) ends NEDC within 0.6 +- 0.005,
    in the closed loop with the plant; so does one from 0.6."""
    cycle = get_cycle('nedc')
    problem = HevDpProblem(PARAMS, cycle, CASES[2], formulation='drivable')
    for soc0 in (0.55, 0.6):
        core = make_ecms_core(PARAMS, cycle, 2, DEFAULT_ECMS, problem=problem, soc0=soc0)
        r = run_closed_loop(core.plan, soc0=soc0, planner=core)
        assert abs(r.soc_final - 0.6) <= 0.005, (soc0, r.soc_final)
        assert r.missed_commands == 0 and r.rejected_commands == 0
        assert r.engine_starts > 0


@pytest.mark.parametrize('field, value, fragment', [
    ('kp_g_per_kj', -1.0, 'kp_g_per_kj = -1.0'),
    ('ki_g_per_kj_s', -0.1, 'ki_g_per_kj_s = -0.1'),
    ('s0_g_per_kj', math.nan, 's0_g_per_kj = nan'),
    ('soc_target', 1.5, 'soc_target = 1.5'),
    ('soc_target', 0.005, 'soc_target = 0.005'),
    ('regen_share', 2.0, 'regen_share = 2.0'),
    ('s_max_g_per_kj', 0.01, 's0_g_per_kj = 0.075'),
])
def test_bad_parameters_name_field_and_value(field, value, fragment):
    bad = replace(DEFAULT_ECMS, **{field: value})
    with pytest.raises(GridError) as exc:
        bad.validate(0.01, 0.99)
    assert fragment in str(exc.value)


@pytest.fixture(scope='module')
def short_problem():
    return HevDpProblem(PARAMS, _ece(), CASES[2], formulation='drivable')


def test_pi_law_with_a_second_lookup_of_a_step_and_anti_windup(short_problem):
    p = EcmsParams(s0_g_per_kj=0.1, kp_g_per_kj=2.0, ki_g_per_kj_s=0.01, soc_target=0.6,
                   s_min_g_per_kj=0.0, s_max_g_per_kj=0.2, regen_share=0.0)
    pol = EcmsPolicy(short_problem, p)
    assert pol.equivalence(0, 0.6) == pytest.approx(0.1)
    s1 = pol.equivalence(1, 0.59)                    # e = 0.01: 0.1 + 0.02 + 0.01 * 0.01
    assert s1 == pytest.approx(0.1 + 2.0 * 0.01 + 0.01 * 0.01)
    assert pol.equivalence(1, 0.59) == pytest.approx(s1)      # again: from I_0, not I_1
    assert pol.equivalence(2, 0.59) == pytest.approx(0.1 + 0.02 + 0.01 * 0.02)
    # far below the target: s saturates and the integral stops growing
    assert pol.equivalence(3, 0.3) == pytest.approx(0.2)
    held = pol._integral[3]
    assert held == pytest.approx(pol._integral[2])
    for k in range(4, 40):
        assert pol.equivalence(k, 0.3) == pytest.approx(0.2)
    assert pol._integral[39] == pytest.approx(held)
    # back at the target the integral left is what it was before saturating
    assert pol.equivalence(40, 0.6) == pytest.approx(0.1 + 0.01 * held)


def test_soc_reference_lowers_with_the_kinetic_energy(short_problem):
    pol = EcmsPolicy(short_problem, replace(DEFAULT_ECMS, regen_share=0.5))
    v = short_problem.cycle.speed_m_s
    k_rest, k_fast = int(np.argmin(v[:-1])), int(np.argmax(v[:-1]))
    assert pol.soc_reference(k_rest) == pytest.approx(0.6) if v[k_rest] == 0 else True
    u_q = float(short_problem.battery.ocv_v(0.6)) * PARAMS.battery.capacity_c
    assert pol.soc_reference(k_fast) == pytest.approx(
        0.6 - 0.5 * 0.5 * PARAMS.body.mass_kg * v[k_fast] ** 2 / u_q)


def test_power_margin_keeps_the_step_energy_within_the_discharge_limit(short_problem):
    """Where a control's electrochemical energy over the step (a start's spin-up included)
    is within the battery's discharge limit times the step, the ECMS takes one of those."""
    pol = EcmsPolicy(short_problem, EcmsParams.constant(0.02))     # cheap battery energy
    u_q = float(short_problem.battery.ocv_v(0.6)) * PARAMS.battery.capacity_c
    limit_j = PARAMS.battery.max_discharge_power_w * short_problem.dt_s
    over = 0
    for k in range(short_problem.n_steps):
        table = short_problem.stage(k).tables[Mode.EV]
        e = -u_q * table.dx
        finite = np.isfinite(table.cost)
        over += int(np.any(finite & (e > limit_j)))
        j, _ = pol.choose(k, 0.6, int(Mode.EV), 0.02)
        if np.any(finite & (e <= limit_j)):
            assert e[j] <= limit_j, (k, e[j])
    assert over > 0            # the rule had something to exclude on this route


def test_ecms_cost_is_the_table_cost_at_gamma(short_problem):
    """At s = Gamma_e the ECMS cost of every control is the DP's stage cost (33)."""
    pol = EcmsPolicy(short_problem, EcmsParams.constant(PARAMS.cost.gamma_e_g_per_kj))
    k = 30
    for d in range(4):
        table = short_problem.stage(k).tables[d]
        j, value = pol.choose(k, 0.6, d, PARAMS.cost.gamma_e_g_per_kj)
        assert value == pytest.approx(float(np.min(table.cost)))


def test_commands_come_from_the_planner_core_path(short_problem):
    """The ECMS core is a PlannerCore over the ECMS policy: its command for a state is the
    one PlannerCore builds from the same control (engine look-ahead off)."""
    core = make_ecms_core(PARAMS, short_problem.cycle, 2, problem=short_problem)
    assert isinstance(core, PlannerCore)
    assert core.engine_lookahead is False and core.drift_correction is False
    r = run_closed_loop(core.plan, soc0=0.6, planner=core)
    assert r.missed_commands == 0 and r.rejected_commands == 0 and r.lookups_failed == 0
    assert r.max_speed_deficit_m_s < 1.5, r
    assert r.engine_starts >= 1


def test_forecast_and_hindsight(short_problem):
    pol = EcmsPolicy(short_problem, DEFAULT_ECMS)
    fc = ecms_forecast(pol, 0.6)
    assert fc.soc.size == short_problem.n_steps + 1 and fc.control.size == short_problem.n_steps
    assert np.all(np.isfinite(fc.cost_g))
    assert set(np.unique(fc.mode)) <= {Mode.EV, Mode.PARALLEL, Mode.SPLIT}
    h = hindsight_equivalence(short_problem, 0.6, max_iterations=8)
    trials = sorted(h.trials)
    # the bisection brackets the target (the final SoC grows with s) and returns the trial
    # closest to it; on two minutes of ECE the final SoC jumps by 0.06 between two s 0.002
    # apart (one more charging engine run), so the window itself is not met here
    # (benchmarks/bench_ecms.py finds it on the whole routes)
    assert trials[0][1] < 0.6 < trials[-1][1], trials
    assert abs(h.result.soc_final - 0.6) == min(abs(f - 0.6) for _, f in trials)
    assert h.iterations == len(trials) <= 8


def test_table_of_one_from_state_equals_the_stage_s():
    """What the ECMS builds per step (the from-state it is in, one switch-cost integration)
    is the DP stage's table of that state, to the bit."""
    cycle = get_cycle('nedc')
    problem = HevDpProblem(PARAMS, cycle, CASES[2], formulation='drivable')
    for k in (0, 60, 200, 540):
        stage = problem._stage(k)
        for d in range(stage.n_discrete):
            one = problem.stage_from(k, d)
            np.testing.assert_array_equal(one.cost, stage.table(d).cost)
            np.testing.assert_array_equal(one.dx, stage.table(d).dx)
    with pytest.raises(GridError, match='d = 7'):
        problem.stage_from(0, 7)
