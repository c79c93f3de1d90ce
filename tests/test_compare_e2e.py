"""End to end: the graph runs a short route with each planner model, then ``hev-compare``.

Real processes (recorder, planner, plant over Fast DDS, localhost discovery, a domain of
this module's own), one graph at a time; the installed ``hev-compare`` executable reads the
two bags the recorder wrote, and a corrupted copy of one of them.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import numpy as np
import pytest

from faultkit import env_for

from hev_bringup.graph import executable, run_comparison
from hev_sim_node.bag.bagio import read_bag
from hev_sim_node.model.cycles import get_cycle

DOMAIN = 36
NS = '/cmp'

# a 150 s route: two hills up to 70 km/h and 30 km/h, with stops (modal ramps, km/h)
ROUTE_POINTS_KMH = [(0, 0), (5, 0), (20, 50), (40, 50), (50, 70), (80, 70), (100, 0),
                    (105, 0), (115, 30), (130, 30), (140, 0), (150, 0)]


def _env() -> dict[str, str]:
    return env_for(DOMAIN)


@pytest.fixture(scope='module')
def route_file(tmp_path_factory):
    path = tmp_path_factory.mktemp('route') / 'two_hills.csv'
    path.write_text('# test route of test_compare_e2e.py\ntime_s,speed_kmh\n'
                    + ''.join(f'{t},{v}\n' for t, v in ROUTE_POINTS_KMH))
    return path


@pytest.fixture(scope='module')
def comparison(route_file, tmp_path_factory):
    out = tmp_path_factory.mktemp('compare') / 'run'
    return run_comparison(route=str(route_file), case=2, pacing='lockstep', out=out,
                          namespace=NS, timeout_s=300.0, env=_env(), quiet=True)


def test_both_models_run_and_the_report_is_written(comparison):
    c = comparison
    for model, r in c.runs.items():
        assert r.completed, (model, (r.out / 'plant.log').read_text()[-2000:])
        assert r.plant_rc == 0 and r.recorder_rc == 0
        assert r.out == c.report_dir.parent / model
    assert c.compare_rc == 0 and c.ok
    assert c.report == c.report_dir / 'report.md' and c.report.is_file()
    text = c.report.read_text()
    assert text.startswith('# Run comparison: exact (A) and baseline (B)\n')
    for name in ('speed', 'engine_speed', 'torques', 'modes', 'soc', 'fuel'):
        assert (c.report_dir / f'{name}.png').stat().st_size > 10_000


def test_report_metrics_are_the_recorded_numbers(comparison, route_file):
    c = comparison
    metrics = json.loads((c.report_dir / 'metrics.json').read_text())
    cycle = get_cycle(str(route_file))
    n_steps = int(round(cycle.duration_s))
    fuel = {}
    for entry, model in zip(metrics['runs'], ('exact', 'baseline')):
        assert entry['model'] == model and entry['case_code'] == 2
        m = entry['metrics']
        state = read_bag(c.runs[model].bag, topics=['state'])['state']
        last = state.records[-1]
        fuel[model] = last.fuel_g
        assert m['fuel_g'] == last.fuel_g > 5.0
        assert m['soc_final'] == last.soc
        assert m['fuel_g'] == pytest.approx(c.runs[model].summary['plant']['fuel_g'])
        # stated tolerance of the graph against the route: 0.15 m/s RMS, 1.0 m/s at most
        assert m['speed_rms_error_m_s'] < 0.15, m
        assert m['speed_max_error_m_s'] < 1.0, m
        t, v = state.column('time_s'), state.column('v_m_s')
        err = v - np.interp(t, cycle.time_s, cycle.speed_m_s)
        assert m['speed_max_error_m_s'] == pytest.approx(float(np.max(np.abs(err))), rel=1e-9)
        assert m['missed_commands'] == 0 and m['rejected_commands'] == 0
        # one command per step; the planner sends it again when the plant re-offers a state
        # while it waits (a loaded machine), so a step may have two messages
        steps = read_bag(c.runs[model].bag, topics=['command'])['command'].column('step_index')
        assert m['commands_recorded'] == steps.size >= n_steps
        assert np.array_equal(np.unique(steps), np.arange(n_steps))
        assert m['distance_km'] * 1000 == pytest.approx(cycle.distance_m, rel=0.01)
        assert entry['demand_torque']['steps_left_out'] == 0       # --route was given
        split = entry['demand_torque']['power-split']
        engine = entry['demand_torque']['power-split engine shaft']
        if split['steps']:
            # the engine-speed transient the 1-D model leaves out: tens of N m at least
            assert engine['max_abs_difference_nm'] > 20.0, engine
    assert metrics['difference_b_minus_a']['fuel_g'] == pytest.approx(
        fuel['baseline'] - fuel['exact'])
    assert any(e['demand_torque']['power-split']['steps'] for e in metrics['runs'])


def test_installed_executable_reads_the_bags(comparison, route_file, tmp_path):
    c = comparison
    exe = executable('hev_sim_node', 'hev-compare')
    out = tmp_path / 'again'
    bags = [str(c.runs[m].bag) for m in ('exact', 'baseline')]
    proc = subprocess.run([str(exe), *bags, '--out', str(out), '--route', str(route_file)],
                          env=_env(),
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert f'report {out / "report.md"}' in proc.stdout
    a = json.loads((c.report_dir / 'metrics.json').read_text())
    b = json.loads((out / 'metrics.json').read_text())
    assert a == b                                  # the same report, number for number


def test_corrupted_recorded_bag_is_exit_2_with_one_line(comparison, tmp_path):
    c = comparison
    broken = tmp_path / 'broken_bag'
    shutil.copytree(c.runs['baseline'].bag, broken)
    (storage,) = broken.glob('*.mcap')
    os.truncate(storage, storage.stat().st_size * 2 // 3)
    exe = executable('hev_sim_node', 'hev-compare')
    proc = subprocess.run([str(exe), str(c.runs['exact'].bag), str(broken), '--out',
                           str(tmp_path / 'r')], env=_env(), capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip('\n').split('\n')
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith('hev-compare: error: bag ')
    assert storage.name in lines[0] and 'truncated or corrupt' in lines[0]
    assert not (tmp_path / 'r' / 'report.md').exists()


def test_existing_bags_are_not_overwritten(comparison, route_file):
    c = comparison
    bag = c.runs['exact'].bag
    before = {p.name: p.stat().st_mtime_ns for p in bag.iterdir()}
    with pytest.raises(SystemExit, match='exists already.*--overwrite'):
        run_comparison(route=str(route_file), out=c.report_dir.parent, namespace=NS,
                       env=_env(), quiet=True)
    assert {p.name: p.stat().st_mtime_ns for p in bag.iterdir()} == before
