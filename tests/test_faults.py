"""Faults through the real node graph: processes over Fast DDS (localhost, domains 80-89).

- the planner killed (SIGKILL) mid-route and started again;
- the plant killed mid-route and started again;
- a controller of its own that sends every kind of bad command (counted in the bag),
  one that floods the command topic at 100 Hz, one that never sends anything;
- the recorder killed (SIGKILL) with sqlite3 and with mcap storage, then recovered.
"""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

from faultkit import (
    GraphSpec,
    executable,
    Watch,
    controller_report,
    env_for,
    log_lines,
    pause,
    read_json,
    recovered_until_s,
    resume,
    start_controller,
    start_graph,
    start_node,
    stop_all,
    stop_process,
    wait_for,
    wait_planner_done,
    write_route,
)

from hev_sim_node.bag.bagio import BagReadError, read_bag  # noqa: E402
from hev_sim_node.model.params import load_vehicle_params  # noqa: E402

SUBSTEPS = 10
HOLD_TIMEOUT_S = 3.0
P = load_vehicle_params()
SAFE_BRAKE_NM = P.body.mass_kg * 2.0 * P.body.tire_radius_m


def _spec(tmp_path, route, ns, storage='mcap', **node_args):
    return GraphSpec(route=str(route), out=tmp_path / 'run', namespace=ns, storage=storage,
                     node_args=tuple((k, tuple(v)) for k, v in node_args.items()))


def _distinct_commands(commands, select=slice(None)) -> np.ndarray:
    """The step indices of the recorded commands, a command recorded twice counted once;
    two different commands for one step fail."""
    rows = commands.values[select]
    steps = rows[:, commands.columns.index('step_index')].astype(int)
    first: dict[int, tuple[float, ...]] = {}
    for k, row in zip(steps.tolist(), map(tuple, rows.tolist())):
        assert first.setdefault(k, row) == row, f'two different commands for step {k}'
    return np.array(sorted(first), dtype=int)


def _kill_and_restart(spec, env, domain, node, at_step, dead_s, stall_first=False):
    """Run the graph of ``spec``; once the plant is at ``at_step``, SIGKILL ``node``, leave it
    dead for ``dead_s``, start it again and wait for the route's end. Returns the plant's
    step at the kill and every process's exit code.

    ``stall_first`` (a controller): stop it (SIGSTOP) first and kill it once the plant has
    counted a miss, so the step of the gap is known from the watch (a process
    of its own, can lag a plant at lockstep speed by many steps, not one that waits)."""
    with Watch(domain, spec.namespace) as watch:
        procs = start_graph(spec, env)
        try:
            wait_for(lambda: watch.step >= at_step, f'step {at_step}', 120, procs)
            seen = len(watch.missed_seen_at)
            if stall_first:
                pause(procs[node])
                wait_for(lambda: len(watch.missed_seen_at) > seen, 'a miss', 60, procs)
            procs[node].kill()
            assert procs[node].wait(timeout=10) == -9
            killed_at = watch.missed_seen_at[seen] if stall_first else watch.step
            time.sleep(dead_s)
            procs[node] = start_node(spec, node, env)
            assert procs['plant'].wait(timeout=240) == 0, (spec.out_dir / 'plant.log').read_text()
            wait_planner_done(spec.out_dir, procs['planner'])    # its commands all delivered
        finally:
            codes = stop_all(procs)
    return killed_at, codes


def _route_done(spec) -> bool:
    return (spec.out_dir / 'plant_summary.json').is_file()


# -------------------------------------------------------------------------------------------
# planner killed and restarted


def test_planner_killed_mid_route_and_restarted(tmp_path):
    n = 240
    env = env_for(80)
    route = write_route(tmp_path / 'route.csv', n)
    # each step waits 1 s for its command (longer than the planner's re-send of a joining
    # command lost to discovery, JOIN_RESEND_S), so the gap is the planner's absence only
    spec = _spec(tmp_path, route, '/f_planner',
                 plant=['-p', 'lockstep_timeout_s:=1.0', '-p', 'min_subscribers:=3'])
    killed_at, codes = _kill_and_restart(spec, env, 80, 'planner', at_step=60, dead_s=3.0,
                                         stall_first=True)
    assert codes['recorder'] == 0
    summary = read_json(spec.out_dir / 'plant_summary.json')
    bag = read_bag(spec.bag)

    # the plant neither stopped nor published more or less than its states
    assert bag.counts['/f_planner/state'] == n * SUBSTEPS + 1 == summary['published']['state']
    # which steps the plant missed, from its own counters: a step's miss is counted as it
    # begins, so it shows in the boundary state that ends it
    t = bag['state'].column('time_s')
    boundary = np.isclose(t, np.round(t))
    k_b = np.round(t[boundary]).astype(int)
    assert k_b.tolist() == list(range(n + 1))
    missed_per_step = np.diff(bag['state'].column('missed_commands')[boundary])
    assert set(missed_per_step.tolist()) <= {0.0, 1.0}
    plant_missed = np.flatnonzero(missed_per_step).tolist()
    # the bag holds one command per step (a copy counted once) except a contiguous run of
    # steps: the gap, steps the plant missed, and before it possibly the last commands the
    # planner sent that the plant applied but the recorder had not yet received when the
    # planner was killed: a SIGKILLed writer cannot repair, so a recorder held up by load
    # loses them with it (measured: up to 10 steps). Nowhere else may a command be lacking.
    steps = _distinct_commands(bag['command'])
    missing = sorted(set(range(n)) - set(steps.tolist()))
    joins = log_lines(spec.out_dir / 'planner.log',
                      r'joining at step (\d+) \(t = [^)]*\), measured SoC ([0-9.]+)')
    gap_steps = sorted(set(missing) & set(plant_missed))
    lost = sorted(set(missing) - set(plant_missed))        # applied, died with the planner
    context = (f'missing {missing}, plant missed {plant_missed}, lost with the planner '
               f'{lost}, killed at {killed_at}, joins {[m.group(0) for m in joins]}, '
               f'summary {summary}')
    assert missing == list(range(missing[0], missing[-1] + 1)), context
    a, b = gap_steps[0], gap_steps[-1] + 1
    assert gap_steps == list(range(a, b)), context
    assert lost == list(range(a - len(lost), a)), context   # only right before the gap
    assert len(lost) <= 20, context
    # the plant's first miss is the step the watch first saw it in, or a step before (the
    # watch keeps the latest state only: it may see the next boundary first, or later)
    assert killed_at - 3 <= a <= killed_at, context
    gap = b - a
    assert gap >= 4, context                        # 3 s dead + the restart, 1 s per step
    # every step of the gap counted as missed (and a step whose command arrived only after
    # the plant had left it, late by discovery: it is rejected as stale, missed and in the
    # bag); after hold_timeout_s the safe command
    last = bag['state'].records[-1]
    late = summary['rejected']['rejected_stale_step']
    assert summary['rejected_commands'] == late <= 2, context
    assert last.missed_commands == summary['missed_commands'] == gap + late, context
    assert len(plant_missed) == gap + late and plant_missed[:gap] == gap_steps, context
    held = int(HOLD_TIMEOUT_S) - 1                 # steps a, a+1 hold the command of a-1
    assert summary['safe_steps'] == gap + late - held, context
    t = bag['state'].column('time_s')
    safe = (t > a + held + 1e-9) & (t <= b + 1e-9)
    for name in ('tau_e_nm', 'tau_g_nm', 'tau_m_nm', 'mode'):
        assert np.all(bag['state'].column(name)[safe] == 0.0), name
    brake = bag['state'].column('tau_b_nm')[safe]
    assert np.all(np.isclose(brake, SAFE_BRAKE_NM) | (brake == 0.0)), brake
    assert np.any(np.isclose(brake, SAFE_BRAKE_NM))
    # the restarted planner re-planned and joined at the plant's step, from the measured SoC
    assert bag.counts['/f_planner/plan'] == 2
    assert [int(m.group(1)) for m in joins] == [0, b], context
    at_b = bag['state'].records[int(np.flatnonzero(np.isclose(t, b))[0])]
    assert float(joins[1].group(2)) == pytest.approx(at_b.soc, abs=1e-6)


# -------------------------------------------------------------------------------------------
# plant killed and restarted


def test_plant_restarted_planner_resynchronises(tmp_path):
    n = 120
    env = env_for(81)
    route = write_route(tmp_path / 'route.csv', n)
    # recorder time stamps on the wall clock: the order of arrival across the restart
    spec = _spec(tmp_path, route, '/f_plant', recorder=['-p', 'use_sim_time:=false'],
                 plant=['-p', 'min_subscribers:=3'])
    killed_at, codes = _kill_and_restart(spec, env, 81, 'plant', at_step=50, dead_s=0.5)
    assert codes['recorder'] == 0
    summary = read_json(spec.out_dir / 'plant_summary.json')    # the second plant's
    # none was missing; the only rejection allowed is a copy of the joining command that
    # arrived after its step (re-sent, the first copy delivered late by discovery)
    assert summary['missed_commands'] == 0, summary
    late = summary['rejected']['rejected_stale_step']
    resent = log_lines(spec.out_dir / 'planner.log', r'no state after the joining command')
    assert summary['rejected_commands'] == late <= len(resent), (summary, len(resent))
    assert summary['published']['state'] == n * SUBSTEPS + 1

    bag = read_bag(spec.bag)
    state, cmd = bag['state'], bag['command']
    t, stamps = state.column('time_s'), state.stamps_ns
    back = np.flatnonzero(np.diff(t) < 0)
    assert len(back) == 1, back                     # one restart, time went back once
    i = int(back[0]) + 1
    assert t[i] == 0.0 and t[i - 1] >= killed_at - 2
    restart_ns = int(stamps[i])
    new_t, new_k, new_stamps = t[i:], state.column('step_index')[i:], stamps[i:]
    boundary = np.isclose(new_t, new_k)
    boundary_stamp = dict(zip(new_k[boundary].astype(int).tolist(),
                              new_stamps[boundary].tolist()))
    assert sorted(boundary_stamp) == list(range(n + 1))
    after = cmd.stamps_ns >= restart_ns
    k_after = _distinct_commands(cmd, after)
    # every command after the restart is for a step the new plant had just published ...
    assert sorted(k_after.tolist()) == list(range(n))
    assert set(k_after.tolist()) <= set(boundary_stamp)
    # ... and the planner said it re-synchronised
    text = (spec.out_dir / 'planner.log').read_text()
    assert 'plant restarted' in text and 're-synchronising' in text
    assert [int(m.group(1)) for m in log_lines(spec.out_dir / 'planner.log',
                                               r'joining at step (\d+)')] == [0, 0]


# -------------------------------------------------------------------------------------------
# controllers of their own: bad commands, a flood, silence


def _plant_with_controller(tmp_path, domain, ns, mode, route, limit_s, plant_args):
    env = env_for(domain)
    spec = _spec(tmp_path, route, ns, plant=['-p', 'min_subscribers:=2',
                                             '-p', 'min_clock_subscribers:=1', *plant_args])
    spec.out_dir.mkdir(parents=True)
    procs = {'recorder': start_node(spec, 'recorder', env, append=False)}
    t0 = time.monotonic()
    try:
        controller = start_controller(tmp_path, ns, mode, limit_s, env)
        procs['controller'] = controller
        procs['plant'] = start_node(spec, 'plant', env, append=False)
        rc = procs['plant'].wait(timeout=limit_s + 60)
        wall = time.monotonic() - t0
        report = controller_report(controller, 30)
    finally:
        codes = stop_all(procs)
    assert rc == 0, (spec.out_dir / 'plant.log').read_text()
    assert codes['recorder'] == 0
    return spec, report, wall


def test_every_kind_of_bad_command_is_counted_in_state_and_bag(tmp_path):
    n = 50
    route = write_route(tmp_path / 'route.csv', n, cruise_kmh=60.0)
    spec, sent, _ = _plant_with_controller(tmp_path, 82, '/f_bad', 'scripted', route, 120, [])
    assert sent['torque_at_speed'] == 1, sent       # the vehicle got above 15 m/s
    k_speed = sent['steps'][0]
    bag = read_bag(spec.bag)
    last = bag['state'].records[-1]
    expected = {'rejected_bad_schema': 2, 'rejected_nonfinite': 2, 'rejected_bad_clutch': 1,
                'rejected_torque_limit': 2, 'rejected_stale_step': 2}
    assert {k: getattr(last, k) for k in expected} == expected
    assert last.rejected_commands == sum(expected.values())
    assert last.missed_commands == 1                # the step of the over-limit torque
    summary = read_json(spec.out_dir / 'plant_summary.json')
    assert summary['rejected'] == expected and summary['missed_commands'] == 1
    assert bag.counts['/f_bad/state'] == n * SUBSTEPS + 1
    assert bag.counts['/f_bad/command'] == sent['total']      # all of them recorded
    # each counter moves at the step of its message: e.g. the clutch pair came at step 4
    # each counter moves with the step of its message (sent before that step's command):
    # the states up to that step's boundary show 0, the first state of the step shows 1
    state = bag['state']
    t = state.column('time_s')
    for name, step in (('rejected_bad_clutch', 4), ('rejected_stale_step', 6)):
        col = state.column(name)
        assert col[t <= step + 1e-9].max() == 0, name
        assert col[np.isclose(t, step + 0.1)][0] == 1, name
    col = state.column('rejected_torque_limit')
    assert col[np.isclose(t, k_speed)][0] == 1 and col[np.isclose(t, k_speed + 0.1)][0] == 2


def test_controller_at_100_hz_neither_floods_nor_stalls_the_plant(tmp_path):
    n = 60
    route = write_route(tmp_path / 'route.csv', n)
    spec, sent, _ = _plant_with_controller(tmp_path, 83, '/f_flood', 'flood', route, 120, [])
    summary = read_json(spec.out_dir / 'plant_summary.json')
    # the plant published its states once, whatever came in
    # (SoC and speed once per control step in lockstep: each is a field of every state)
    assert summary['published'] == {'state': n * SUBSTEPS + 1, 'clock': n * SUBSTEPS + 1,
                                    'soc': n + 1, 'speed': n + 1}
    assert summary['missed_commands'] == 0
    assert summary['pending_max'] <= 10             # max_lookahead_steps: memory bounded
    assert sent['too_far_ahead'] > 0 and summary['rejected']['rejected_stale_step'] > 0
    assert summary['rejected']['rejected_bad_schema'] == 0
    # never held up to the time-out: no step waited that long for its command
    latency = summary['command_latency_s']
    assert latency['max'] < summary['lockstep_timeout_s'], latency
    bag = read_bag(spec.bag)
    assert bag.counts['/f_flood/state'] == n * SUBSTEPS + 1
    assert bag.counts['/f_flood/command'] == sent['total']


def test_silent_controller_plant_completes_with_the_safe_command(tmp_path):
    n = 40
    route = write_route(tmp_path / 'route.csv', n, start_kmh=36.0)
    spec, sent, _ = _plant_with_controller(tmp_path, 84, '/f_silent', 'silent', route, 60,
                                           ['-p', 'lockstep_timeout_s:=0.1',
                                            '-p', 'lockstep_start_timeout_s:=0.1'])
    assert sent['total'] == 0
    summary = read_json(spec.out_dir / 'plant_summary.json')
    assert summary['missed_commands'] == n and summary['safe_steps'] == n
    assert summary['published']['state'] == n * SUBSTEPS + 1
    # every step waited its time-out (the plant's own account), then went on
    assert summary['lockstep_timeout_s'] == 0.1
    assert summary['timing_s']['wait_s'] >= n * 0.1 * 0.99, summary['timing_s']
    bag = read_bag(spec.bag)
    state = bag['state']
    v = state.column('v_m_s')
    assert v[0] == pytest.approx(10.0)
    assert np.all(np.diff(v) <= 1e-9)                 # braked, never driven
    stop = int(np.argmax(v == 0.0))
    assert v[stop] == 0.0 and state.column('time_s')[stop] == pytest.approx(5.0, abs=0.15)


# -------------------------------------------------------------------------------------------
# recorder killed


@pytest.mark.parametrize(('storage', 'domain'), [('sqlite3', 85), ('mcap', 86)])
def test_recorder_killed_bag_recovers_up_to_1_s_before(tmp_path, storage, domain):
    """The wall-time flush is set to 60 s so that only the simulated-time flush (every 0.8 s
    of /clock) can keep the data: the recovered bag reaches within 1 s of the kill."""
    n = 240
    env = env_for(domain)
    route = write_route(tmp_path / 'route.csv', n)
    spec = _spec(tmp_path, route, '/f_rec', storage=storage,
                 recorder=['-p', 'flush_period_s:=60.0'],
                 plant=['-p', 'min_subscribers:=3', '-p', 'lockstep_timeout_s:=30.0'])
    with Watch(domain, '/f_rec') as watch:
        procs = start_graph(spec, env)
        try:
            wait_for(lambda: watch.step >= 100, 'step 100', 120, procs)
            # hold the graph still (the plant waits at a step boundary for a command that
            # cannot come), wait until the recorder has made the bag durable to within 1 s
            # of the plant's time (the simulated-time flush; a loaded recorder lags), then
            # kill it: the plant's time at the kill is known
            pause(procs['planner'])
            scratch = tmp_path / 'flushed'

            def settled_and_flushed() -> bool:
                t = watch.time_s
                return t == round(t) and recovered_until_s(spec.bag, scratch) >= t - 1.0
            wait_for(settled_and_flushed, 'the bag durable to within 1 s of the plant', 120,
                     procs, poll_s=0.3)
            t_kill = watch.time_s
            procs['recorder'].kill()
            assert procs['recorder'].wait(timeout=10) == -9
            resume(procs['planner'])
            assert procs['plant'].wait(timeout=120) == 0
        finally:
            if procs['planner'].poll() is None:
                resume(procs['planner'])
            codes = stop_all({k: v for k, v in procs.items() if k != 'recorder'})
            if procs['recorder'].poll() is None:      # the test failed before its kill
                stop_process(procs['recorder'])
    assert codes['planner'] == 0
    assert t_kill >= 100.0
    assert not (spec.bag / 'metadata.yaml').exists()
    with pytest.raises(BagReadError, match='no metadata.yaml'):
        read_bag(spec.bag)
    # what a user does: the recover command, then any reader (here hev-compare)
    fixed = tmp_path / 'recovered'
    rec = subprocess.run([sys.executable, '-m', 'hev_sim_node.bag.bagio', 'recover', str(spec.bag),
                          str(fixed)], env=env, capture_output=True, text=True, timeout=120)
    assert rec.returncode == 0, rec.stderr
    bag = read_bag(fixed)
    t = bag['state'].column('time_s')
    assert t_kill - 1.0 <= t[-1] <= t_kill, (t[-1], t_kill)
    assert np.allclose(np.diff(t), 1.0 / SUBSTEPS)    # nothing missing before that
    assert abs(bag['/clock'].count - bag['state'].count) <= 1   # /clock goes first
    report = subprocess.run([str(executable('hev_sim_node', 'hev-compare')), str(fixed),
                             '--out', str(tmp_path / 'report')], env=env, capture_output=True,
                            text=True, timeout=300)
    assert report.returncode == 0, report.stderr
    assert (tmp_path / 'report' / 'report.md').is_file()
