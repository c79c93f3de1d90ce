#!/usr/bin/env python3
"""Benchmark: a 16-job hev-sweep serially and on the local Dask cluster, in the same run.

    python benchmarks/bench_sweep.py [--workers N] [--out out/bench_sweep]

The 16 jobs: Japan 10-15 (660 s) x cases 1, 2 x soc0 0.55, 0.6 x Gamma_e 0.0129, 0.05 x the
exact and baseline planners, each the DP then the closed loop (hev_dp_planner.studies.sweep_job).
Serially: every job in this process, one after the other. On the cluster: a LocalCluster of
``--workers`` processes (default: the cores), the sweep through run_sweep as hev-sweep runs
it (journal, tables, no plots). The two alternate ``--repeat`` times (the best of each
counts: the machine may be shared). Prints the speed-up with the number of cores beside it,
the share of the cores each run got (CPU time / wall time), the cluster's start-up, the
scheduler's overhead per job (the round trip of an empty task; and the worker time outside
the jobs, per job), and whether both give the same rows.
Run it after `. scripts/env.sh` on a built workspace.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import sys
import time
from pathlib import Path

SPEC = {'name': 'bench_sweep', 'routes': ['japan_10_15'], 'cases': [1, 2],
        'soc0': [0.55, 0.6], 'gamma_e': [0.0129, 0.05], 'models': ['exact', 'baseline']}
TIMING = ('solve_seconds', 'loop_drive_seconds', 'job_seconds', 'job_cpu_seconds', 'worker')


def _noop(i: int) -> int:
    return i


def _import_package() -> bool:
    import hev_dp_planner.studies.sweep_job  # noqa: F401
    import hev_dp_planner.control.closed_loop  # noqa: F401
    return True


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--workers', type=int, default=None)
    p.add_argument('--repeat', type=int, default=2,
                   help='serial and cluster runs, alternating; the best of each counts')
    p.add_argument('--out', type=Path, default=Path('out/bench_sweep'))
    args = p.parse_args(argv)
    from dask.distributed import Client, LocalCluster

    from hev_dp_planner.studies.sweep import run_serial, run_sweep
    from hev_dp_planner.studies.sweep_spec import spec_from_dict

    cores = os.cpu_count() or 1
    workers = args.workers or cores
    spec = spec_from_dict(SPEC)
    n = len(spec.jobs)
    print(f'bench_sweep: {n} jobs (Japan 10-15 x 2 cases x 2 soc0 x 2 Gamma_e x 2 models), '
          f'{cores} cores, {workers} workers, {args.repeat} alternating runs of each, load '
          f'average {os.getloadavg()[0]:.1f}', flush=True)

    t0 = time.perf_counter()
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           host='127.0.0.1', dashboard_address='127.0.0.1:0',
                           silence_logs=logging.ERROR)
    startup_s = time.perf_counter() - t0
    serial_runs, cluster_runs = [], []
    try:
        with Client(cluster) as client:
            # each fresh worker imports the package once (numpy, scipy, the model)
            t1 = time.perf_counter()
            client.run(_import_package)
            import_s = time.perf_counter() - t1
            # the scheduler's round trip for an empty task, after a warm-up
            client.gather(client.map(_noop, range(50), pure=False))
            t1 = time.perf_counter()
            client.gather(client.map(_noop, range(200), pure=False))
            noop_ms = 1e3 * (time.perf_counter() - t1) / 200
        for i in range(args.repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            serial = run_serial(spec)
            serial_runs.append((time.perf_counter() - t0, time.process_time() - c0, serial))
            print(f'  serial run {i + 1}          {serial_runs[-1][0]:7.2f} s wall, '
                  f'{serial_runs[-1][1]:.2f} s CPU', flush=True)
            out = args.out / f'cluster_{i + 1}'
            shutil.rmtree(out, ignore_errors=True)
            t1 = time.perf_counter()
            r = run_sweep(spec, out, scheduler=cluster.scheduler_address, progress=False,
                          report=False)
            wall = time.perf_counter() - t1
            rows = [json.loads(line) for line in (out / 'rows.jsonl').read_text().splitlines()]
            cluster_runs.append((wall, sum(row.get('job_cpu_seconds', 0.0) for row in rows),
                                 rows, r.failed))
            print(f'  cluster run {i + 1}         {wall:7.2f} s wall, '
                  f'{cluster_runs[-1][1]:.2f} s CPU in the jobs; {r.failed} failed', flush=True)
    finally:
        cluster.close()
    serial_s, serial_cpu, serial = min(serial_runs, key=lambda x: x[0])
    cluster_s, cluster_cpu, rows, failed = min(cluster_runs, key=lambda x: x[0])
    by_key = {row['job']: row for row in rows}
    cluster_job_s = sum(row.get('job_seconds', 0.0) for row in rows)
    overhead_ms = 1e3 * (cluster_s * workers - cluster_job_s) / n
    same = all({k: v for k, v in by_key[s['job']].items() if k not in TIMING}
               == {k: v for k, v in s.items() if k not in TIMING}
               for _, _, runs in serial_runs for s in runs)
    speedup = serial_s / cluster_s
    print(f'  best serial           {serial_s:7.2f} s ({serial_s / n:.2f} s per job; it had '
          f'{serial_cpu / serial_s:.0%} of a core)')
    print(f'  best local cluster    {cluster_s:7.2f} s with {workers} workers (the jobs had '
          f'{cluster_cpu / (cluster_s * workers):.0%} of {workers} cores; start-up '
          f'{startup_s:.2f} s and the workers\' import of the package {import_s:.2f} s '
          'before, not counted)')
    print(f'  speed-up              {speedup:7.2f}x on {cores} cores')
    print(f'  scheduler overhead    {noop_ms:7.1f} ms per job: the round trip of an empty task; '
          f'{overhead_ms:.0f} ms per job of worker time outside the jobs ((cluster wall x '
          'workers - jobs\' time) / jobs: transfers, the journal and tables, the last job\'s '
          'tail)')
    print(f'  load average          {os.getloadavg()[0]:.1f} at the end (other processes '
          'share the cores: the CPU shares above say how much the runs got)')
    print(f'  rows equal            {"yes" if same else "NO"} (serial vs cluster, timings aside)')
    args.out.mkdir(parents=True, exist_ok=True)
    result = {'jobs': n, 'cores': cores, 'workers': workers, 'serial_s': serial_s,
              'serial_cpu_s': serial_cpu, 'cluster_s': cluster_s, 'cluster_cpu_s': cluster_cpu,
              'cluster_startup_s': startup_s, 'worker_import_s': import_s,
              'speedup': speedup, 'overhead_ms_per_job': overhead_ms, 'noop_task_ms': noop_ms,
              'runs': {'serial_s': [x[0] for x in serial_runs],
                       'cluster_s': [x[0] for x in cluster_runs]},
              'rows_equal': same, 'load_average_end': os.getloadavg()[0]}
    (args.out / 'bench_sweep.json').write_text(json.dumps(result, indent=2) + '\n')
    print(f'  written {args.out / "bench_sweep.json"}')
    return 0 if same and all(c[3] == 0 for c in cluster_runs) else 1


if __name__ == '__main__':
    sys.exit(main())
