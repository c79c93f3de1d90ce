"""hev-sweep on a real dask.distributed LocalCluster (2 worker processes), no mocks.

- a 2 x 2 sweep whose rows equal `hev-dp --json` plus the in-process closed loop of the same
  jobs, run one by one in this process;
- a worker killed (SIGKILL) while it runs a job: every job still ends with exactly one row;
- an interrupted sweep, then --resume: only the missing jobs run.

Jobs are small: a 60 s trapezoid route (run_graph.write_route), DP case 1.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import psutil
import pyarrow.parquet as pq
import pytest

from conftest import ROOT

from hev_bringup.graph import write_route
from hev_dp_planner import cli
from hev_dp_planner.control.closed_loop import run_closed_loop
from hev_dp_planner.plan.planning import plan_route
from hev_dp_planner.studies.sweep import ROWS_FILE, run_sweep
from hev_dp_planner.studies.sweep_spec import SpecError, load_spec
from hev_sim_node.model.cycles import get_cycle
from hev_sim_node.model.params import load_vehicle_params

SWEEP = ROOT / 'install' / 'hev_dp_planner' / 'lib' / 'hev_dp_planner' / 'hev-sweep'
TIMING = {'solve_seconds', 'loop_drive_seconds', 'job_seconds', 'job_cpu_seconds'}


@pytest.fixture(scope='module')
def cluster():
    from dask.distributed import LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host='127.0.0.1',
                      dashboard_address='127.0.0.1:0') as c:
        yield c


def _study(folder: Path, text: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    write_route(folder / 'r60.csv', 60)
    path = folder / 'study.yaml'
    path.write_text(text)
    return path


def _journal(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / ROWS_FILE).read_text().splitlines()]


def test_sweep_rows_equal_single_runs(tmp_path, cluster):
    spec = load_spec(_study(tmp_path, 'routes: [r60.csv]\ncases: [1]\n'
                                      'models: [exact, baseline]\nsoc0: [0.55, 0.6]\n'))
    assert len(spec.jobs) == 4 and spec.swept == ('soc0', 'model')
    r = run_sweep(spec, tmp_path / 'out', scheduler=cluster.scheduler_address, progress=False)
    assert (r.n_jobs, r.failed, len(r.ran)) == (4, 0, 4)
    table = pq.read_table(tmp_path / 'out' / 'results.parquet').to_pylist()
    assert [row['job'] for row in table] == [j.key for j in spec.jobs]
    assert len({row['worker'] for row in table}) == 2            # both workers ran jobs
    params = load_vehicle_params()
    cycle = get_cycle(str(tmp_path / 'r60.csv'))
    for job, row in zip(spec.jobs, table):
        model, soc0 = job.labels['model'], job.labels['soc0']
        assert row['status'] == 'ok', row['error']
        # hev-dp, the command-line tool, on the same job
        js = tmp_path / f'{job.key}.json'
        assert cli.main(['--cycle', str(tmp_path / 'r60.csv'), '--case', '1', '--model', model,
                         '--soc0', str(soc0), '--json', str(js), '--quiet']) == 0
        dp = json.loads(js.read_text())
        for key, value in dp.items():
            if key in TIMING:
                continue
            if isinstance(value, dict):
                for k, v in value.items():
                    assert row[f'{key}.{k}'] == v, (key, k)
            elif isinstance(value, list):
                assert json.loads(row[key]) == value, key
            else:
                assert row[key] == value, key
        # the in-process closed loop of the same plan
        loop = run_closed_loop(plan_route(params, cycle, 1, model, soc0), soc0=soc0).as_dict()
        for key, value in loop.items():
            if f'loop_{key}' not in TIMING:
                assert row[f'loop_{key}'] == value, key
        assert row['loop_n_steps'] == 60 and row['loop_drive_seconds'] > 0
    summary = (tmp_path / 'out' / 'summary.md').read_text()
    for name in ('results.parquet', 'cost_vs_soc0.png', 'cost_vs_model.png',
                 'pareto_fuel_battery.png', 'heatmap_soc0__model.png'):
        assert (tmp_path / 'out' / name).is_file() and f'({name})' in summary, name
    assert (tmp_path / 'out' / 'results.csv').read_text().count('\n') == 5


def test_a_failed_job_is_a_row_with_its_error(tmp_path, cluster):
    path = _study(tmp_path, 'routes: [r60.csv, fast.csv]\ncases: [1]\n')
    write_route(tmp_path / 'fast.csv', 60, cruise_kmh=250)     # beyond the vehicle's power
    spec = load_spec(path)
    r = run_sweep(spec, tmp_path / 'out', scheduler=cluster.scheduler_address, progress=False)
    assert (r.n_jobs, r.failed) == (2, 1)
    ok, bad = pq.read_table(tmp_path / 'out' / 'results.parquet').to_pylist()
    assert ok['status'] == 'ok' and ok['loop_fuel_g'] > 0
    assert bad['status'] == 'error' and bad['route'] == 'fast.csv'
    assert bad['error'].startswith('dp: InfeasibleError: the route asks more than the vehicle '
                                   'can give')
    assert bad['total_cost_g'] is None and '\n' not in bad['error']
    summary = (tmp_path / 'out' / 'summary.md').read_text()
    assert '1 ok, 1 failed' in summary and bad['job'] in summary
    # a job's own error is its result: --resume does not run it again
    again = run_sweep(spec, tmp_path / 'out', scheduler=cluster.scheduler_address,
                      resume=True, progress=False, report=False)
    assert again.ran == [] and again.skipped == 2


def _worker_pids(client) -> dict[str, int]:
    return client.run(os.getpid)


def test_worker_killed_mid_sweep_every_job_one_row(tmp_path, cluster):
    spec = load_spec(_study(tmp_path, 'routes: [r60.csv]\ncases: [1]\nmodels: [exact, baseline]'
                                      '\nsoc0: [0.5, 0.55, 0.6]\n'))
    killed: dict[str, object] = {}

    def kill_one_busy_worker(row, client):
        if killed:
            return
        pids = _worker_pids(client)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            busy = {w: keys for w, keys in client.processing().items() if keys and w in pids}
            if busy:
                worker, keys = next(iter(busy.items()))
                os.kill(pids[worker], signal.SIGKILL)
                killed.update(pid=pids[worker], keys=list(keys))
                return
            time.sleep(0.05)

    r = run_sweep(spec, tmp_path / 'out', scheduler=cluster.scheduler_address, progress=False,
                  on_row=kill_one_busy_worker, report=False)
    assert killed, 'no worker was busy to be killed'
    rows = _journal(tmp_path / 'out')
    assert sorted(row['job'] for row in rows) == sorted(j.key for j in spec.jobs)
    assert all(row['status'] == 'ok' for row in rows), [row['error'] for row in rows]
    assert r.failed == 0
    interrupted = {k.removeprefix('hev-sweep-') for k in killed['keys']}
    assert interrupted and interrupted <= {row['job'] for row in rows}
    # the jobs that were running on the killed worker finished on another one
    for row in rows:
        if row['job'] in interrupted:
            assert not row['worker'].endswith(f':{killed["pid"]}')


def test_resume_after_interrupt_runs_only_the_missing_jobs(tmp_path):
    path = _study(tmp_path, 'routes: [r60.csv]\ncases: [1]\nmodels: [exact, baseline]\n'
                            'soc0: [0.5, 0.55, 0.6]\n')
    spec = load_spec(path)
    out = tmp_path / 'out'

    def interrupt_after_two(row, client):
        if len(_journal(out)) == 2:
            raise KeyboardInterrupt

    # the default engine: a LocalCluster of its own, here 2 worker processes
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, out, workers=2, progress=False, on_row=interrupt_after_two)
    first = {row['job'] for row in _journal(out)}
    assert len(first) == 2
    assert pq.read_table(out / 'results.parquet').num_rows == 2   # tables written at the stop
    with pytest.raises(SpecError, match='--resume'):
        run_sweep(spec, out, workers=2, progress=False)           # no silent overwrite
    r = run_sweep(spec, out, workers=2, resume=True, progress=False)
    assert r.skipped == 2 and sorted(r.ran) == sorted({j.key for j in spec.jobs} - first)
    rows = _journal(out)
    assert len(rows) == 6 and len({row['job'] for row in rows}) == 6
    assert pq.read_table(out / 'results.parquet').num_rows == 6
    # the command line: everything is there, so --resume runs nothing (no cluster started)
    proc = subprocess.run([str(SWEEP), str(path), '--out', str(out), '--resume', '--quiet'],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert 'ran 0' in proc.stdout and '6 ok' in proc.stdout
    assert len(_journal(out)) == 6


def test_cli_sigint_then_resume_on_a_running_cluster(tmp_path, cluster):
    """The console script as a user runs it: Ctrl-C (SIGINT) mid-sweep exits 130 with the
    finished rows kept and its local cluster gone; --resume --scheduler finishes the rest."""
    path = _study(tmp_path, 'routes: [r60.csv]\ncases: [1]\nmodels: [exact, baseline]\n'
                            'soc0: [0.45, 0.5, 0.55, 0.6]\n')
    keys = {j.key for j in load_spec(path).jobs}
    out = tmp_path / 'out'
    proc = subprocess.Popen([str(SWEEP), str(path), '--out', str(out), '--workers', '2',
                             '--quiet'], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        deadline = time.monotonic() + 120
        while not ((out / ROWS_FILE).is_file() and _journal(out)):
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.1)
        children = psutil.Process(proc.pid).children(recursive=True)
        assert children                               # the local cluster's processes
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    _, alive = psutil.wait_procs(children, timeout=15)
    assert not alive, alive
    assert '--resume' in err.strip().splitlines()[-1]
    before = {row['job'] for row in _journal(out)}
    assert 1 <= len(before) < len(keys)
    assert pq.read_table(out / 'results.parquet').num_rows == len(before)
    done = subprocess.run([str(SWEEP), str(path), '--out', str(out), '--resume', '--quiet',
                           '--scheduler', cluster.scheduler_address],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f'ran {len(keys) - len(before)} ' in done.stdout, done.stdout
    rows = _journal(out)
    assert sorted(row['job'] for row in rows) == sorted(keys)
    assert all(row['status'] == 'ok' for row in rows)


def test_bad_spec_exits_2_before_anything_runs(tmp_path):
    path = _study(tmp_path, 'routes: [r60.csv, nowhere.csv]\n')
    proc = subprocess.run([str(SWEEP), str(path), '--out', str(tmp_path / 'out')],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and 'routes' in lines[0] and 'nowhere.csv' in lines[0], proc.stderr
    assert not (tmp_path / 'out').exists()
