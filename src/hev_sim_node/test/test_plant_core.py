"""The plant's command rules without ROS: accept, reject, clamp, hold, safe command."""

from __future__ import annotations

import math

import pytest

from hev_msgs_py.errors import SchemaError
from hev_msgs_py.schemas import PowertrainCommand, decode

from hev_sim_node.model.cycles import get_cycle
from hev_sim_node.model.dynamics import Mode
from hev_sim_node.model.params import load_vehicle_params
from hev_sim_node.plant.plant_core import PLANT_ATOL, PlantCore
from hev_sim_node.model.simulation import Powertrain


@pytest.fixture()
def core():
    return PlantCore(load_vehicle_params(), get_cycle('japan_10_15'), soc0=0.6, substeps=5,
                     hold_timeout_s=2.0)


def _cmd(k, **kw):
    return PowertrainCommand.for_mode(kw.pop('mode', Mode.EV), step_index=k, **kw)


def test_accepted_command_drives_the_step(core):
    assert core.offer(_cmd(0, tau_m_nm=60.0)) is None
    assert core.has_command_for(0)
    core.begin_step()
    states = core.advance_step()
    assert len(states) == 5 and core.step_index == 1
    assert states[-1].time_s == 1.0 and states[-1].v_m_s > 0
    assert core.counters.missed_commands == 0


def test_stale_and_out_of_rating_commands_are_rejected(core):
    core.offer(_cmd(0, tau_m_nm=10.0))
    core.begin_step()
    core.advance_step()
    assert core.offer(_cmd(0, tau_m_nm=10.0)) == 'rejected_stale_step'
    assert core.offer(_cmd(1, tau_m_nm=1e4)) == 'rejected_torque_limit'
    assert core.offer(_cmd(1, mode=Mode.SPLIT, tau_e_nm=500.0)) == 'rejected_torque_limit'
    assert core.counters.rejected_stale_step == 1
    assert core.counters.rejected_torque_limit == 2
    assert core.state_message().rejected_commands == 3


def test_undecodable_messages_are_counted_by_reason(core):
    label = PowertrainCommand.SCHEMA.label
    for data, counter in (([0, 0, 0, 0, 0, 0, math.nan, 0], 'rejected_nonfinite'),
                          ([0, 1, 0, 0, 0, 0, 0, 0], 'rejected_bad_clutch'),
                          ([0, 0, 0], 'rejected_bad_schema')):
        with pytest.raises(SchemaError) as info:
            decode(label, data)
        assert core.reject(info.value) == counter
    msg = core.state_message()
    assert (msg.rejected_nonfinite, msg.rejected_bad_clutch, msg.rejected_bad_schema) == (1, 1, 1)


def test_torques_are_clamped_to_the_speed_dependent_limits(core):
    core.offer(_cmd(0, tau_m_nm=207.0))
    u = core.begin_step()
    assert u.tau_m_nm <= 207.0
    core.advance_step()
    # at speed, 207 Nm exceeds the power-limited torque: the applied command is clamped
    core.state = core.state.__class__(core.state.time_s, Mode.EV, 0.0, 20.0, 0.6, 0.0)
    core.offer(_cmd(1, tau_m_nm=207.0))
    u = core.begin_step()
    w_m = core.params.driveline.eps2 * core.powertrain.model.g_rf * 20.0
    assert u.tau_m_nm == pytest.approx(core.params.motor.max_torque_at(w_m))
    assert core.counters.clamped_commands >= 1


def test_missing_commands_hold_then_safe_command(core):
    core.offer(_cmd(0, tau_m_nm=80.0))
    core.begin_step()
    core.advance_step()
    held = core.begin_step()                         # no command for step 1: hold it
    assert held.tau_m_nm == pytest.approx(80.0)
    core.advance_step()
    assert core.counters.missed_commands == 1
    v_before = core.state.v_m_s
    assert v_before > 1.0
    # hold_timeout_s = 2 s after the last accepted command (t = 0): the safe command
    safe = core.begin_step()
    assert safe.mode == Mode.EV and safe.tau_m_nm == 0.0 and safe.tau_b_nm > 0.0
    assert core.counters.safe_steps == 1 and core.counters.missed_commands == 2
    core.advance_step()
    assert core.state.v_m_s == 0.0                   # braked to standstill, never negative
    # a fresh command ends the safe state
    core.offer(_cmd(core.step_index, tau_m_nm=50.0))
    assert core.begin_step().tau_m_nm == pytest.approx(50.0)


def test_state_rows_equal_the_state_records(core):
    """The batch rows the node publishes equal state_message_for, state by state."""
    from hev_msgs_py.schemas import PlantState as PlantStateMsg
    from hev_msgs_py.schemas import records_from_rows
    core.offer(_cmd(0, tau_m_nm=60.0))
    core.begin_step()
    core.advance_step()
    core.offer(_cmd(1, mode=Mode.SPLIT, tau_e_nm=40.0, tau_g_nm=-10.0, tau_m_nm=30.0))
    core.begin_step()
    states = core.advance_step()
    rows = core.state_rows(states, core.substep_flows)
    assert rows.shape == (5, PlantStateMsg.SCHEMA.n_fields)
    recs = records_from_rows(PlantStateMsg, rows)
    for s, f, rec in zip(states, core.substep_flows, recs):
        ref = core.state_message_for(s, f)
        for name in PlantStateMsg.SCHEMA.field_names:
            want = pytest.approx(getattr(ref, name), rel=1e-12, abs=1e-9)
            assert getattr(rec, name) == want, name
    assert recs[-1].mode == Mode.SPLIT and recs[-1].step_index == 2


def test_a_flood_of_commands_is_bounded(core):
    """Any number of commands: at most max_lookahead_steps wait, one per step, the last
    received wins; the others are counted as stale (too far ahead or already run)."""
    window = core.max_lookahead_steps
    for k in range(1000):
        core.offer(_cmd(k, tau_m_nm=10.0))
    for _ in range(50):                                # a controller repeating itself
        core.offer(_cmd(3, tau_m_nm=20.0))
    assert len(core.pending) == window == core.counters.pending_max
    assert core.counters.rejected_stale_step == 1000 - window
    assert core.offer(_cmd(2**31, tau_m_nm=1.0)) == 'rejected_stale_step'
    applied = []
    for k in range(5):
        applied.append(core.begin_step().tau_m_nm)
        core.advance_step()
    assert applied == [10.0, 10.0, 10.0, 20.0, 10.0]
    assert sorted(core.pending) == list(range(5, window))
    assert core.counters.missed_commands == 0
    assert core.offer(_cmd(4, tau_m_nm=1.0)) == 'rejected_stale_step'   # already run
    assert core.offer(_cmd(5 + window - 1, tau_m_nm=1.0)) is None        # window moved on


def test_torque_beyond_the_limit_at_the_current_speed_is_rejected(core):
    """207 Nm is within the motor's rating, but far beyond what it gives at 20 m/s: the
    command is rejected when its step starts, the step holds the last command."""
    core.offer(_cmd(0, tau_m_nm=30.0))
    core.begin_step()
    core.advance_step()
    core.state = core.state.__class__(core.state.time_s, Mode.EV, 0.0, 20.0, 0.6, 0.0)
    w_m = core.params.driveline.eps2 * core.powertrain.model.g_rf * 20.0
    limit = float(core.params.motor.max_torque_at(w_m))
    assert limit < 150.0
    assert core.offer(_cmd(1, tau_m_nm=207.0)) is None       # within the rating: waits
    u = core.begin_step()
    assert core.counters.rejected_torque_limit == 1
    assert core.counters.missed_commands == 1
    assert u.tau_m_nm == pytest.approx(30.0)                 # the last command held
    assert core.state_message().rejected_torque_limit == 1
    # just within the tolerance: clamped to the limit, not rejected
    core.advance_step()
    core.state = core.state.__class__(core.state.time_s, Mode.EV, 0.0, 20.0, 0.6, 0.0)
    core.offer(_cmd(2, tau_m_nm=limit * 1.03))
    u = core.begin_step()
    assert u.tau_m_nm == pytest.approx(limit) and core.counters.rejected_torque_limit == 1


def test_engine_torque_below_idle_is_clamped_not_rejected(core):
    """Power-split with engine torque while the engine still stands: MG1 spins it up, the
    engine torque is 0 until it fires (a controller may ask for it early)."""
    core.offer(_cmd(0, mode=Mode.SPLIT, tau_e_nm=40.0, tau_g_nm=10.0, tau_m_nm=30.0))
    u = core.begin_step()
    assert u.tau_e_nm == 0.0 and core.counters.rejected_torque_limit == 0
    assert core.counters.clamped_commands == 1


def test_bad_core_arguments_name_the_field():
    params, cycle = load_vehicle_params(), get_cycle('japan_10_15')
    with pytest.raises(ValueError, match='max_lookahead_steps = 0'):
        PlantCore(params, cycle, max_lookahead_steps=0)
    with pytest.raises(ValueError, match='hold_timeout_s = nan'):
        PlantCore(params, cycle, hold_timeout_s=math.nan)


def _substep_core():
    return PlantCore(load_vehicle_params(), get_cycle('japan_10_15'), soc0=0.6, substeps=10,
                     hold_timeout_s=5.0)


def test_substeps_with_one_command_equal_the_whole_step():
    whole, parts = _substep_core(), _substep_core()
    for c in (whole, parts):
        c.offer(_cmd(0, tau_m_nm=80.0))
        c.begin_step()
    states = whole.advance_step()
    for i in range(10):
        s = parts.advance_substep()
        assert s == states[i], i                    # the same solve, handed out piecewise
    assert parts.step_index == 1 and parts.substep_index == 0 and s.time_s == 1.0


def test_a_command_changed_mid_step_acts_from_the_next_substep():
    """Real-time pacing: a command taking effect after 3 of 10 sub-steps. The cached rest of
    the step is dropped; the result equals integrating sub-step by sub-step (to the
    integration tolerance), and differs from keeping the first command."""
    p = load_vehicle_params()
    fast, kept = _substep_core(), _substep_core()
    for c in (fast, kept):
        c.offer(_cmd(0, tau_m_nm=20.0))
        c.begin_step()
    reference = fast.powertrain.initial_state(0.6, 0.0)
    ref_pt = Powertrain(p, coefficients=fast.coefficients)
    first, second = fast.applied, None
    for i in range(10):
        if i == 3:
            assert fast.offer(_cmd(0, tau_m_nm=120.0)) is None
            fast.apply_latest()                     # real-time pacing takes it now
            second = fast.applied
            assert second != first
        u = first if i < 3 else second
        reference = ref_pt.step(reference, u, 0.1, rtol=fast.rtol, atol=PLANT_ATOL).state
        s = fast.advance_substep()
        kept.advance_substep()
        assert s.v_m_s == pytest.approx(reference.v_m_s, rel=1e-5, abs=1e-7), i
        assert s.soc == pytest.approx(reference.soc, rel=1e-7), i
    assert fast.state.v_m_s > kept.state.v_m_s + 0.1


def test_rollback_undoes_an_advance_and_drops_the_rest_of_the_step():
    c = _substep_core()
    c.offer(_cmd(0, tau_m_nm=80.0))
    c.begin_step()
    c.advance_substep()
    mark = c.checkpoint()
    bad = c.advance_substep()
    c.rollback(mark)
    assert (c.state, c.step_index, c.substep_index) == mark[:3] and c.state != bad
    again = c.advance_substep()                     # integrated afresh from the checkpoint
    assert again.time_s == pytest.approx(bad.time_s)


def _run_substeps(c, n):
    """Real-time pacing as the node runs it: the latest command, one sub-step, the step's end."""
    for _ in range(n):
        c.apply_latest()
        c.advance_substep()
        if c.at_step_boundary:
            c.end_step()


def test_realtime_late_command_within_grace_is_accepted_and_counted(core):
    """A command for the step just left is late, not stale, when the node says it came within
    the grace time and it is newer than the applied one; its step still counts a miss."""
    core.offer(_cmd(0, tau_m_nm=60.0))
    _run_substeps(core, 5)                          # step 0 on its command
    assert core.counters.missed_commands == 0 and core.step_index == 1
    _run_substeps(core, 5)                          # step 1 without one: a miss, held
    assert core.counters.missed_commands == 1 and core.step_index == 2
    assert core.offer(_cmd(1, tau_m_nm=90.0)) == 'rejected_stale_step'     # no grace
    assert core.offer(_cmd(1, tau_m_nm=90.0), late_ok=True) is None
    assert core.counters.late_commands == 1
    core.apply_latest()
    assert core.applied.tau_m_nm == 90.0 and core.last_command.step_index == 1
    # older than the applied one, or two steps back: stale even within the grace
    assert core.offer(_cmd(1, tau_m_nm=10.0), late_ok=True) == 'rejected_stale_step'
    assert core.offer(_cmd(0, tau_m_nm=10.0), late_ok=True) == 'rejected_stale_step'
    assert core.counters.rejected_stale_step == 3 and core.counters.late_commands == 1
    _run_substeps(core, 5)                          # step 2 ran on the late one: still a miss
    assert core.counters.missed_commands == 2


def test_realtime_safe_steps_are_counted_once_per_step_and_the_last_step_counts(core):
    """Real-time pacing applies the safe command in apply_latest: each step that ran under it
    counts once in safe_steps (lockstep counts them in begin_step), and the route's last step
    counts its miss too."""
    short = PlantCore(load_vehicle_params(), core.cycle, soc0=0.6, substeps=5,
                      hold_timeout_s=2.0)
    short.n_steps = 4
    _run_substeps(short, 5 * 4)                     # nobody commands
    assert short.done
    assert short.counters.safe_steps == 4           # from the start: no command yet
    assert short.counters.missed_commands == 4      # steps 0..3, the last one included
    held = PlantCore(load_vehicle_params(), core.cycle, soc0=0.6, substeps=5,
                     hold_timeout_s=2.0)
    held.offer(_cmd(0, tau_m_nm=60.0))
    _run_substeps(held, 5 * 5)                      # held in step 1, safe from t = 2 s
    assert held.counters.missed_commands == 4
    assert held.counters.safe_steps == 3


def test_a_failed_step_runs_again_on_the_safe_command(core):
    """run_or_safe: the step that fails is run again at once on the safe command (counted),
    from the state it started from; a failure on the safe command too is raised, the state
    kept."""
    from hev_sim_node.model.simulation import IntegrationError
    core.begin_step()
    start = core.state
    calls = []

    def flaky():
        calls.append(core.applied)
        if len(calls) == 1:
            core.advance_step()                      # moved on, then failed: rolled back
            raise IntegrationError('chattering input')
        return core.advance_step()
    rows, checked, advance_s, error = core.run_or_safe(flaky)
    assert isinstance(error, IntegrationError) and advance_s >= 0.0
    assert calls[1] == core.safe_command() == core.applied
    assert core.counters.abandoned_steps == 1
    assert rows is checked and rows.shape[0] == core.substeps
    assert core.step_index == 1 and rows[0][0] > start.time_s

    def broken():
        raise IntegrationError('always')
    before = core.checkpoint()
    with pytest.raises(IntegrationError):
        core.run_or_safe(broken)
    assert core.checkpoint() == before and core.counters.abandoned_steps == 2
