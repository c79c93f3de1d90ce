"""The planner core, the DP problem's control sets and the plan's decoded torques agree with
the model's one limited demand (:func:`hev_sim_node.model.limited_demand.limited_demand`).

Each test recomputes the limited demand from the inputs the caller had and asks for the same
torques to the bit, so a caller with its own copy of the speeds, the inversion (30)-(32), the
machine limits or the brake share fails here as soon as the copy differs anywhere on the
route.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hev_sim_node.model.cycles import get_cycle
from hev_sim_node.model.dynamics import Mode
from hev_sim_node.model.limited_demand import limited_demand
from hev_sim_node.model.params import load_vehicle_params

from hev_dp_planner.control.closed_loop import run_closed_loop
from hev_dp_planner.control.planner_core import PlannerCore
from hev_dp_planner.plan.planning import plan_route


@pytest.fixture(scope='module')
def params():
    return load_vehicle_params()


@pytest.fixture(scope='module', params=[('exact', 'drivable'), ('baseline', 'drivable'),
                                        ('exact', 'paper')], ids=lambda x: '-'.join(x))
def plan(request, params):
    model, formulation = request.param
    return plan_route(params, get_cycle('japan_10_15'), 2, model, formulation=formulation)


def _step(problem, k):
    v0, v1 = float(problem.cycle.speed_m_s[k]), float(problem.cycle.speed_m_s[k + 1])
    return 0.5 * (v0 + v1), (v1 - v0) / problem.dt_s, bool(v0 > 0 or v1 > 0)


def _charge(problem, j):
    brake_only = problem.formulation == 'drivable' and j == problem.j_ev_brake
    return 0.0 if brake_only else problem.params.battery.max_charge_power_w


class _CommandCheck:
    """Recompute the limited demand of a planner's command from the inputs the planner had:
    the step's mean speed (the measured one and the route's next), the acceleration to the
    route's next speed, the engine torque it asked for (the ramp's drag when it spins the
    engine without fuel) and, in power-split, the engine acceleration to the planned speed
    (MG1's speed at the ramp's mean engine speed when it spins the engine down); the
    command's torques must be its own. A spin-up the battery would leave below idle asks
    MG1 for more (:mod:`hev_dp_planner.control.spin_up`), one that would overshoot its target
    for less: another MG1 torque, the brake unchanged."""

    def __init__(self, planner: PlannerCore) -> None:
        self.planner = planner
        self.seen = {m: 0 for m in Mode}
        self.binding = 0
        self._spin_ups = planner.lookahead_steps
        self._syncs = planner.sync_steps
        self._boosted = planner.spin_up.boosted + planner.spin_up.lowered
        self.boosted = 0
        self.spin_down_at_start = 0

    def __call__(self, state, cmd) -> None:
        planner, pr = self.planner, self.planner.problem
        dt = pr.dt_s
        spin_up = planner.lookahead_steps > self._spin_ups
        self._spin_ups = planner.lookahead_steps
        spin_down = planner.sync_steps > self._syncs
        self._syncs = planner.sync_steps
        searched = planner.spin_up.boosted + planner.spin_up.lowered
        boosted = searched > self._boosted
        self._boosted = searched
        if cmd is None:
            return
        k, mode = cmd.step_index, cmd.mode
        v = max(float(state.v_m_s), 0.0)
        v_next = float(pr.cycle.speed_m_s[k + 1])
        w_meas = float(state.omega_e_rad_s) if int(state.mode) == Mode.SPLIT else 0.0
        w_e, dwe, tau_e = 0.0, 0.0, 0.0
        if mode == Mode.PARALLEL:
            w_e = pr.exact.parallel_engine_speed_rad_s(v)
        elif mode == Mode.SPLIT:
            w_e, dwe = w_meas, (cmd.omega_e_ref_rad_s - w_meas) / dt
        if mode != Mode.EV:
            target = cmd.omega_e_ref_rad_s if mode == Mode.SPLIT else w_e
            # a fired (idling at 0) or fuel-cut engine: the commanded torque; an engine MG1
            # spins up, or too slow to fire: the ramp's drag
            unfired = spin_up or (cmd.tau_e_nm == 0.0
                                  and not pr.components.engine.fuelled(w_e, 0.0))
            tau_e = min(pr.switch_costs.mean_ramp_torque_nm(w_e, target), -1e-3) if unfired \
                else cmd.tau_e_nm
        look = planner.last_lookup
        brake_only = look is not None and look.friction_brake_only and mode == Mode.EV
        def demand(w_at):
            return limited_demand(pr.model, mode, 0.5 * (v + v_next), (v_next - v) / dt,
                                  tau_e_nm=tau_e, omega_e_rad_s=w_at, domega_e_rad_s2=dwe,
                                  moving=v > 0.0 or v_next > 0.0,
                                  charge_limit_w=0.0 if brake_only
                                  else pr.params.battery.max_charge_power_w,
                                  engine_within_generator=True)
        ld = demand(max(w_e + 0.5 * dwe * dt, 0.0) if spin_down else w_e)
        if spin_down and abs(ld.tau_g_nm) > pr.params.generator.max_torque_at(
                pr.exact.generator_speed_rad_s(w_e, v)) + 1e-9:
            ld = demand(w_e)     # MG1's limit at its speed at the step's start
            self.spin_down_at_start += 1
        got = (cmd.tau_m_nm, cmd.tau_g_nm, cmd.tau_b_nm)
        if boosted:
            # a spin-up the preview aimed elsewhere: another engine acceleration (the same
            # MG1 torque where its limit binds both), the same brake
            assert spin_up and mode == Mode.SPLIT, (k, mode)
            assert cmd.tau_b_nm == ld.tau_b_nm, (k, got, ld)
            self.boosted += 1
            return
        assert got == (ld.tau_m_nm, ld.tau_g_nm, ld.tau_b_nm), (k, mode, got, ld)
        if cmd.tau_e_nm > 0.0:
            assert cmd.tau_e_nm == ld.tau_e_nm, (k, cmd.tau_e_nm, ld.tau_e_nm)
        self.seen[mode] += 1
        self.binding += bool(ld.motor_beyond_limit or ld.generator_beyond_limit
                             or ld.engine_limited)


def test_planner_commands_are_the_limited_demand(plan):
    """Every command of the closed loop (no machine limit binds there: measured 0 of 660),
    then commands for states off the route (the speed a few m/s below or above it, the engine
    slow or fast), where the machine limits bind and the engine torque is lowered to what
    MG1 can react."""
    planner = PlannerCore(plan)
    check = _CommandCheck(planner)
    states = []

    def on_step(state, cmd, _after):
        check(state, cmd)
        states.append(state)

    cl = run_closed_loop(plan, planner=planner, on_step=on_step)
    assert sum(check.seen.values()) + check.boosted == cl.n_steps
    assert check.boosted > 0 or plan.formulation == 'paper', check.boosted
    assert check.seen[Mode.EV] > 50 and check.seen[Mode.SPLIT] > 20, check.seen
    off = PlannerCore(plan)
    check = _CommandCheck(off)
    for state in states[::3]:
        for dv, w_e in ((-6.0, 0.0), (-3.0, 120.0), (-3.0, 420.0), (4.0, 250.0)):
            split = {'omega_e_rad_s': w_e, 'mode': Mode.SPLIT, 'u_c1': 0, 'u_c2': 1}
            moved = replace(state, v_m_s=max(state.v_m_s + dv, 0.0),
                            **(split if w_e > 0.0 else {}))
            check(moved, off.command(moved))
    assert check.binding > 20 and check.seen[Mode.SPLIT] > 100, (check.binding, check.seen)


def test_problem_control_sets_are_the_limited_demand(plan):
    """Every candidate of every step the DP keeps has the limited demand's torques, and no
    candidate whose demand goes beyond a machine's torque limit is kept (on this route and
    grid MG1's torque limit binds, about 330 000 times, only where its own or the engine's
    speed limit rejects the candidate as well)."""
    pr = plan.problem
    kept = rejected = 0
    for k in range(pr.n_steps):
        c = pr.controls(k)
        v, a, moving = _step(pr, k)
        charges = np.array([_charge(pr, j) for j in range(c.size)])
        for mode in Mode:
            for charge in set(charges[c.mode == mode]):
                sel = np.flatnonzero((c.mode == mode) & (charges == charge))
                ld = limited_demand(pr.model, mode, np.full(sel.size, v), np.full(sel.size, a),
                                    tau_e_nm=c.tau_e_nm[sel], omega_e_rad_s=c.omega_e_rad_s[sel],
                                    domega_e_rad_s2=0.0, moving=moving, charge_limit_w=charge)
                ok = c.feasible[sel]
                within = np.broadcast_to(ld.within_limits, sel.shape)
                assert not (ok & ~within).any(), (k, mode)
                for f in ('tau_m_nm', 'tau_g_nm', 'tau_b_nm', 'omega_e_rad_s'):
                    want = np.broadcast_to(getattr(ld, f), sel.shape)[ok]
                    np.testing.assert_array_equal(getattr(c, f)[sel][ok], want,
                                                  err_msg=f'step {k}, {mode.name}, {f}')
                kept += int(ok.sum())
                rejected += int((~within).sum())
    assert kept > 1000 and rejected > 0


def test_plan_torques_are_the_limited_demand(plan):
    """The plan's decoded torques (the batch decoder's) at the chosen control of each step."""
    pr = plan.problem
    for k in range(pr.n_steps):
        v, a, moving = _step(pr, k)
        j = int(plan.control[k])
        ld = limited_demand(pr.model, int(plan.mode[k]), v, a,
                            tau_e_nm=float(plan.tau_e_nm[k]),
                            omega_e_rad_s=float(plan.omega_e_rad_s[k]), moving=moving,
                            charge_limit_w=_charge(pr, j))
        assert ld.within_limits, k
        got = (plan.tau_m_nm[k], plan.tau_g_nm[k], plan.tau_b_nm[k], plan.omega_e_rad_s[k])
        assert got == (ld.tau_m_nm, ld.tau_g_nm, ld.tau_b_nm, ld.omega_e_rad_s), (k, got, ld)
