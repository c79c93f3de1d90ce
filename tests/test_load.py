"""A busy machine makes a lockstep run slower, never different (ROS domain 38).

The same short route through the real graph (recorder, planner and plant as processes over
Fast DDS, localhost only), started by the launcher twice: once on the machine as it is, once
under ``scripts/with_load.sh`` with a CPU hog on each core. The two bags hold the same number
of messages on every topic and the same states, commands, plan, SoC, speed and ``/clock``
values to the last bit; the plant's summaries agree in fuel, SoC and every counter but the depth
of its command queue (timing, like the wall time). Only the
wall time (and the recorder's receive stamps) may differ.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time

import numpy as np

import pytest

from conftest import ROOT
from faultkit import (GraphSpec, Watch, env_for, pause, read_json, resume, start_graph,
                      stop_all, wait_for, wait_planner_done, write_route)

from hev_sim_node.bag.bagio import read_bag  # noqa: E402

DOMAIN = 38
N_STEPS = 90
# not 'pending_max': how many commands the plant held at most is how far the planner's early
# commands (sent from predicted states) ran ahead of the plant, a matter of timing (a plant
# stopped for 1.5 s held 3 once, 1 in the undisturbed run); what they command is compared
SAME = ('fuel_g', 'soc', 'clutch_loss_j', 'published', 'missed_commands', 'rejected_commands',
        'rejected', 'accepted_commands', 'clamped_commands', 'safe_steps', 'late_commands',
        'n_steps', 'substeps')


def _run(tmp_path, name: str, hogs: int) -> tuple[dict, list[int], str]:
    """The launcher on the route under ``hogs`` busy processes; (summary, hog PIDs, stderr)."""
    out = tmp_path / name
    cmd = ['bash', str(ROOT / 'scripts' / 'with_load.sh'), str(hogs), sys.executable,
           str(ROOT / 'launch_scripts' / 'run_graph.py'), '--route', str(tmp_path / 'route.csv'),
           '--out', str(out), '--namespace', '/load', '--domain-id', str(DOMAIN),
           '--timeout', '300']
    proc = subprocess.run(cmd, env=env_for(DOMAIN), capture_output=True, text=True,
                          timeout=400)
    assert proc.returncode == 0, (proc.stdout[-3000:], proc.stderr[-3000:])
    pids = [int(p) for p in re.findall(r'\d+', proc.stderr.split('busy process(es):', 1)[1]
                                       .split('\n', 1)[0])]
    return json.loads((out / 'summary.json').read_text()), pids, proc.stderr


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.fixture(scope='module')
def idle(tmp_path_factory):
    """The route's run on the machine as it is (the launcher under with_load.sh 0)."""
    tmp = tmp_path_factory.mktemp('load')
    write_route(tmp / 'route.csv', N_STEPS)
    summary, pids, _ = _run(tmp, 'idle', 0)
    assert pids == []
    return tmp, summary


def _same_run(a_summary: dict, a_bag, b_summary: dict, b_bag) -> None:
    """Plant summaries agree in SAME; the bags in every count and every value."""
    assert {k: a_summary[k] for k in SAME} == {k: b_summary[k] for k in SAME}
    bag_a, bag_b = read_bag(a_bag), read_bag(b_bag)
    assert bag_a.counts == bag_b.counts
    for topic in bag_a.counts:
        va, vb = bag_a[topic].values, bag_b[topic].values
        if va is not None and va.dtype != object:
            assert va.shape == vb.shape and np.array_equal(va, vb), topic
        else:
            assert list(bag_a[topic].records) == list(bag_b[topic].records), topic
    assert bag_b['state'].records[-1].fuel_g == b_summary['fuel_g']


def test_lockstep_run_under_cpu_load_equals_the_idle_run(idle):
    tmp_path, idle = idle
    cores = os.cpu_count() or 1
    loaded, hogs, _ = _run(tmp_path, 'loaded', cores)
    assert len(hogs) == cores
    assert not any(_alive(p) for p in hogs), hogs            # stopped by PID on exit
    print(f'\nidle {idle["wall_s"]} s, loaded ({cores} hogs) {loaded["wall_s"]} s wall; '
          f'plant command latency max {idle["plant"]["command_latency_s"]["max"]} / '
          f'{loaded["plant"]["command_latency_s"]["max"]} s, stalls '
          f'{loaded["plant"]["lockstep_stalls"]}')

    a = idle['plant']
    assert a['missed_commands'] == 0 and a['rejected_commands'] == 0
    assert a['published']['state'] == N_STEPS * 10 + 1
    assert idle['bag']['counts']['/load/state'] == N_STEPS * 10 + 1
    assert idle['bag']['counts']['/load/command'] == N_STEPS
    _same_run(a, idle['bag']['path'], loaded['plant'], loaded['bag']['path'])


@pytest.mark.parametrize(('node', 'at_step', 'stop_s'),
                         [('planner', 30, 3.0), ('plant', 30, 1.5), ('recorder', 30, 0.5)])
def test_a_process_stopped_for_a_while_changes_nothing(idle, node, at_step, stop_s):
    """The slowest a process can be: stopped (SIGSTOP) for ``stop_s`` mid-route, then
    continued. The planner longer than the former 2 s time-out; the plant; the recorder for
    less than its keep-last depth covers (1000 messages per topic: 100 steps of lockstep,
    about 1 s at 100x). The run equals the idle one."""
    tmp_path, idle_summary = idle
    # the plant waits for the watch too (min_subscribers 3): it sees step 30 come
    spec = GraphSpec(route=str(tmp_path / 'route.csv'), out=tmp_path / f'stop_{node}',
                     namespace='/load', node_args=(('plant', ('-p', 'min_subscribers:=3')),))
    env = env_for(DOMAIN)
    with Watch(DOMAIN, '/load') as watch:
        procs = start_graph(spec, env)
        try:
            wait_for(lambda: watch.step >= at_step, f'step {at_step}', 120, procs)
            pause(procs[node])
            try:
                time.sleep(stop_s)   # the fault itself: the process does not run meanwhile
            finally:
                resume(procs[node])
            assert procs['plant'].wait(timeout=240) == 0, (spec.out_dir / 'plant.log').read_text()
            assert wait_planner_done(spec.out_dir, procs['planner'])
        finally:
            codes = stop_all(procs)
    assert codes['recorder'] == 0 and codes['planner'] == 0, codes
    summary = read_json(spec.out_dir / 'plant_summary.json')
    _same_run(idle_summary['plant'], idle_summary['bag']['path'], summary, spec.bag)
