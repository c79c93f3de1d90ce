"""End to end: the ECMS node in the planner's place, with the plant and the recorder as real
processes over Fast DDS (localhost only, ROS domain 51), on a short route; then
``hev-compare`` reads its bag beside a planner's."""

from __future__ import annotations

import json
import subprocess

import pytest

from faultkit import env_for

from hev_bringup.graph import executable, run_graph, write_route
from hev_sim_node.bag.bagio import read_bag

N_STEPS = 120


@pytest.fixture(scope='module')
def route(tmp_path_factory):
    return write_route(tmp_path_factory.mktemp('ecms_route') / 'route.csv', N_STEPS,
                       cruise_kmh=50.0)


@pytest.fixture(scope='module')
def ecms_run(tmp_path_factory, route):
    out = tmp_path_factory.mktemp('ecms_graph') / 'ecms'
    return run_graph(route=str(route), case=2, pacing='lockstep', out=out, namespace='/ecms',
                     timeout_s=300.0, env=env_for(51), quiet=True, controller='ecms')


def test_ecms_node_drives_the_plant_and_everything_is_recorded(ecms_run):
    r = ecms_run
    assert r.completed, (r.out / 'planner.log').read_text()[-2000:]
    assert r.plant_rc == 0 and r.recorder_rc == 0 and r.planner_rc == 0
    counts = r.summary['bag']['counts']
    published = r.summary['plant']['published']
    assert counts['/ecms/state'] == published['state']
    cmds = read_bag(r.bag, topics=['command'])['command']
    assert sorted({c.step_index for c in cmds.records}) == list(range(N_STEPS))
    assert counts['/ecms/plan'] == 1 and counts['/ecms/route_done'] == 1
    assert r.summary['plant']['missed_commands'] == 0
    assert r.summary['plant']['rejected_commands'] == 0
    plan = r.summary['plan']
    assert plan['controller'] == 'ecms' and plan['n_steps'] == N_STEPS
    final = r.summary['bag']['final_state']
    # two minutes are too short for the feedback to bring the SoC back (NEDC: test_ecms.py)
    assert abs(final['soc'] - 0.6) < 0.1 and final['fuel_g'] >= 0.0
    log = (r.out / 'planner.log').read_text()
    assert 'route done' in log and 'ecms: s0' in log


def test_ecms_commands_equal_the_in_process_core(ecms_run, route):
    """The node's commands are those of the pure core in the closed loop without ROS (the
    commands sent ahead were all hits, so the plant ran exactly the core's commands)."""
    from hev_sim_node.model.cycles import get_cycle
    from hev_sim_node.model.params import load_vehicle_params
    from hev_dp_planner.control.closed_loop import run_closed_loop
    from hev_dp_planner.control.ecms_core import make_ecms_core

    params = load_vehicle_params()
    cycle = get_cycle(str(route), dt_s=1.0)
    core = make_ecms_core(params, cycle, 2)
    res = run_closed_loop(core.plan, soc0=0.6, planner=core)
    final = ecms_run.summary['bag']['final_state']
    assert final['soc'] == pytest.approx(res.soc_final, abs=1e-9)
    assert final['fuel_g'] == pytest.approx(res.fuel_g, abs=1e-6)


def test_hev_compare_reads_the_ecms_bag_beside_another(ecms_run, tmp_path):
    exe = executable('hev_sim_node', 'hev-compare')
    out = tmp_path / 'report'
    proc = subprocess.run([str(exe), str(ecms_run.bag), str(ecms_run.bag), str(ecms_run.bag),
                           '--out', str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((out / 'metrics.json').read_text())
    assert [r['label'] for r in metrics['runs']] == ['A', 'B', 'C']
    assert metrics['runs'][0]['model'] == 'ecms'
    assert set(metrics['difference_to_first']) == {'B', 'C'}
    report = (out / 'report.md').read_text()
    assert '| metric | A | B | C | B - A | C - A |' in report
