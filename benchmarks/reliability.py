#!/usr/bin/env python3
"""Reliability under load: several vehicles at once, many runs in a row, a long route.

    python benchmarks/reliability.py multi  [--vehicles 8] [--route japan_10_15]
    python benchmarks/reliability.py repeat [--runs 20] [--route-s 300]
    python benchmarks/reliability.py long   [--nedcs 3]
    python benchmarks/reliability.py soak   [--runs 20] [--route nedc] [--max-growth-pct 5]
    python benchmarks/reliability.py load   [--hogs N] [--rounds 1] [--suite]
    python benchmarks/reliability.py multi --shared-clock --vehicles 2   # the cross-talk
    (common: --out out/reliability --domain-id 90 --timeout 1800)

multi   N graphs (plant, planner, recorder) at once on one ROS domain, vehicle i in its own
        namespace /veh<i> with its own simulation time (``/clock`` remapped to
        ``/veh<i>/clock``, run_graph's ``--namespaced-clock``), its own bag. Checks: no
        cross-talk (every topic of bag i is under /veh<i>, its recorder's time stamps follow
        its own plant's clock), every route completes, published == recorded per topic.
repeat  N lockstep runs in a row of the first ``--route-s`` s of NEDC. Checks per run and
        topic: published (the plant's counts) == recorded, no duplicate (every state time,
        command step and /clock value once), zero missed and rejected commands.
long    ``--nedcs`` NEDCs back to back as one route CSV (written under --out); VmRSS and
        VmHWM of every node from /proc/<pid>/status, sampled every 0.25 s, reported at the
        start of the route (the planner's first command), at 25/50/75 % and at the end (98 %
        of the run), with the peak (VmHWM) at the start and at the end.

soak    ``--runs`` lockstep runs of the route with one planner process for all of them (it
        joins each new plant as it joins a restarted one; the DP is solved once), a plant
        and a recorder started afresh per run. After each run the RSS and open file
        descriptors of every node (the plant at its route's end, when its summary appears).
        Checks: growth from run 1 to the last below --max-growth-pct, the same fuel and SoC
        in every run, published == recorded, one command per step, nothing missed.
load    tests/test_node_graph.py, test_faults.py and test_load.py (``--suite``: the whole
        suite, scripts/run_tests.sh) under ``scripts/with_load.sh HOGS`` (default: a busy
        process per core), ``--rounds`` times; time and result of each round, the output in
        ``<out>/load/round_<i>.log``.

Prints a table of figures and writes ``<out>/<command>.json``. Every run is bounded by
--timeout; the script stops only the processes it started, by PID. Run it after
``. scripts/env.sh`` on a built workspace. Exit code 0 when every check passed, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from hev_bringup.graph import (
    GraphSpec,
    domain_env,
    _summarise,
    run_graph,
    start_graph,
    start_node,
    stop_process,
    wait_planner_done,
)

from hev_sim_node.bag.bagio import read_bag
from hev_sim_node.model.cycles import get_cycle

PLANT_TOPICS = ('state', 'clock', 'soc', 'speed')


def _write_route(path: Path, time_s: np.ndarray, speed_m_s: np.ndarray, title: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = '\n'.join(f'{t:g},{v:.6f}' for t, v in zip(time_s, speed_m_s))
    path.write_text(f'# {title}\ntime_s,speed_mps\n{rows}\n')
    return path


def _counts_check(summary: dict, namespace: str) -> dict:
    """Published (plant) against recorded (bag) per plant topic, and per-topic bag counts."""
    published = summary.get('plant', {}).get('published', {})
    counts = summary.get('bag', {}).get('counts', {})
    clock = f'{namespace}/clock' if f'{namespace}/clock' in counts else '/clock'
    recorded = {k: counts.get(clock if k == 'clock' else f'{namespace}/{k}', 0)
                for k in PLANT_TOPICS}
    return {'published': published, 'recorded': recorded,
            'lost': {k: published.get(k, 0) - recorded[k] for k in PLANT_TOPICS}}


def _duplicates(bag_path: Path) -> dict[str, int]:
    """Messages that repeat another one: state time, command step, /clock value."""
    bag = read_bag(bag_path)
    clock = next(n for n in bag.counts if n.endswith('/clock'))
    return {'state': int(bag['state'].count - len(np.unique(bag['state'].column('time_s')))),
            'command': int(bag['command'].count
                           - len(np.unique(bag['command'].column('step_index')))),
            'clock': int(bag[clock].count - len(np.unique(bag[clock].values)))}


def _table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    line = lambda r: '  '.join(str(c).rjust(w) for c, w in zip(r, widths))  # noqa: E731
    return '\n'.join([line(header), line(['-' * w for w in widths]), *map(line, rows)])


def _save(out: Path, name: str, data: dict) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    path = out / f'{name}.json'
    path.write_text(json.dumps(data, indent=2) + '\n')
    return path


# -------------------------------------------------------------------------------------------
# multi


def cmd_multi(args: argparse.Namespace) -> int:
    out = args.out / ('multi_shared_clock' if args.shared_clock else 'multi')
    env = domain_env(args.domain_id)
    cycle = get_cycle(args.route)
    names = [f'/veh{i + 1}' for i in range(args.vehicles)]
    clock = 'one shared /clock (cross-talk expected)' if args.shared_clock else \
        'namespaced /clock'
    print(f'reliability multi: {args.vehicles} vehicles on domain {args.domain_id}, route '
          f'{cycle.name} ({cycle.duration_s:g} s), lockstep, {clock} ...', flush=True)

    def one(ns: str):
        return run_graph(route=args.route, case=2, pacing='lockstep',
                         out=out / ns.strip('/'), namespace=ns, overwrite=True,
                         timeout_s=args.timeout, env=env, quiet=True,
                         namespaced_clock=not args.shared_clock)

    t0 = time.monotonic()
    with ThreadPoolExecutor(max_workers=args.vehicles) as pool:
        runs = list(pool.map(one, names))
    wall = time.monotonic() - t0
    ok = True
    rows, per = [], {}
    for ns, r in zip(names, runs):
        bag_topics: list[str] = list(r.summary.get('bag', {}).get('counts', {}))
        foreign = [t for t in bag_topics if not t.startswith(ns + '/')]
        checks = _counts_check(r.summary, ns)
        stamps_ok = False
        try:
            bag = read_bag(r.bag)
            st = bag['state'].stamps_ns
            # the recorder's sim-time stamps are its own plant's clock: monotone, ending at
            # the route's end (another vehicle's clock would make them jump back and forth)
            stamps_ok = bool(np.all(np.diff(st) >= 0)
                             and abs(st[-1] * 1e-9 - cycle.duration_s) <= 0.2)
        except Exception as exc:  # noqa: BLE001 - reported as a failed check
            print(f'  {ns}: cannot read the bag: {exc}')
        plant = r.summary.get('plant', {})
        good = (r.completed and not foreign and stamps_ok
                and all(v == 0 for v in checks['lost'].values())
                and plant.get('missed_commands') == 0 and plant.get('rejected_commands') == 0)
        ok &= good
        per[ns] = {'completed': r.completed, 'wall_s': round(r.wall_s, 2),
                   'foreign_topics': foreign, 'clock_stamps_own': stamps_ok,
                   'missed': plant.get('missed_commands'),
                   'rejected': plant.get('rejected_commands'), **checks,
                   'bag_topics': bag_topics}
        rows.append([ns, 'yes' if r.completed else 'NO', f'{r.wall_s:.1f}', len(bag_topics),
                     len(foreign), 'yes' if stamps_ok else 'NO',
                     sum(checks['published'].values()), sum(checks['recorded'].values()),
                     plant.get('missed_commands'), 'PASS' if good else 'FAIL'])
    print(_table(rows, ['vehicle', 'done', 'wall s', 'topics', 'foreign', 'own clock',
                        'published', 'recorded', 'missed', 'check']))
    print(f'  all {args.vehicles} at once: {wall:.1f} s wall for {cycle.duration_s:g} s of '
          f'route each ({args.vehicles * cycle.duration_s / wall:.1f} vehicle-seconds per '
          'second)')
    path = _save(args.out, 'multi_shared_clock' if args.shared_clock else 'multi',
                 {'shared_clock': args.shared_clock, 'vehicles': args.vehicles, 'route': cycle.name,
                                     'route_s': cycle.duration_s, 'wall_s': round(wall, 2),
                                     'passed': ok, 'per_vehicle': per})
    print(f'  {"PASS" if ok else "FAIL"}; written {path}')
    return 0 if ok else 1


# -------------------------------------------------------------------------------------------
# repeat


def cmd_repeat(args: argparse.Namespace) -> int:
    out = args.out / 'repeat'
    nedc = get_cycle('nedc')
    keep = nedc.time_s <= args.route_s
    route = _write_route(out / f'nedc_first_{args.route_s}s.csv', nedc.time_s[keep],
                         nedc.speed_m_s[keep], f'NEDC, first {args.route_s} s')
    env = domain_env(args.domain_id)
    print(f'reliability repeat: {args.runs} lockstep runs of {route.name} in a row ...',
          flush=True)
    rows, per, ok = [], [], True
    totals = {'published': 0, 'recorded': 0, 'lost': 0, 'duplicated': 0, 'missed': 0,
              'rejected': 0}
    t0 = time.monotonic()
    for i in range(args.runs):
        r = run_graph(route=str(route), case=2, pacing='lockstep', out=out / f'run_{i + 1:02d}',
                      namespace='/rep', overwrite=True, timeout_s=args.timeout, env=env,
                      quiet=True)
        checks = _counts_check(r.summary, '/rep')
        try:
            dups = _duplicates(r.bag)
        except Exception as exc:  # noqa: BLE001 - reported as a failed check
            dups = {'error': str(exc)}
        plant = r.summary.get('plant', {})
        bag_counts = r.summary.get('bag', {}).get('counts', {})
        n_steps = plant.get('n_steps', 0)
        cmd_ok = bag_counts.get('/rep/command') == n_steps
        lost = sum(checks['lost'].values())
        dup = sum(v for v in dups.values() if isinstance(v, int)) if 'error' not in dups else -1
        good = (r.completed and lost == 0 and dup == 0 and cmd_ok
                and plant.get('missed_commands') == 0 and plant.get('rejected_commands') == 0)
        ok &= good
        totals['published'] += sum(checks['published'].values())
        totals['recorded'] += sum(checks['recorded'].values())
        totals['lost'] += lost
        totals['duplicated'] += max(dup, 0)
        totals['missed'] += plant.get('missed_commands') or 0
        totals['rejected'] += plant.get('rejected_commands') or 0
        per.append({'run': i + 1, 'completed': r.completed, 'wall_s': round(r.wall_s, 2),
                    'real_time_factor': plant.get('real_time_factor'), **checks,
                    'duplicates': dups, 'commands_recorded': bag_counts.get('/rep/command'),
                    'n_steps': n_steps, 'missed': plant.get('missed_commands'),
                    'rejected': plant.get('rejected_commands'), 'passed': good})
        rows.append([i + 1, 'yes' if r.completed else 'NO', f'{r.wall_s:.1f}',
                     f'{plant.get("real_time_factor", 0):.0f}x',
                     sum(checks['published'].values()), sum(checks['recorded'].values()),
                     lost, dup, bag_counts.get('/rep/command'), plant.get('missed_commands'),
                     'PASS' if good else 'FAIL'])
        print(f'  run {i + 1}: {"PASS" if good else "FAIL"} ({r.wall_s:.1f} s)', flush=True)
    wall = time.monotonic() - t0
    print(_table(rows, ['run', 'done', 'wall s', 'speed', 'published', 'recorded', 'lost',
                        'dup', 'commands', 'missed', 'check']))
    print(f'  {args.runs} runs in {wall:.1f} s: published {totals["published"]}, recorded '
          f'{totals["recorded"]}, lost {totals["lost"]}, duplicated {totals["duplicated"]}, '
          f'missed {totals["missed"]}, rejected {totals["rejected"]}')
    path = _save(args.out, 'repeat', {'runs': args.runs, 'route': str(route),
                                      'route_s': args.route_s, 'wall_s': round(wall, 2),
                                      'totals': totals, 'passed': ok, 'per_run': per})
    print(f'  {"PASS" if ok else "FAIL"}; written {path}')
    return 0 if ok else 1


# -------------------------------------------------------------------------------------------
# long


def _proc_status(pid: int) -> dict[str, int] | None:
    """VmRSS and VmHWM (kB) of a live process, None when it is gone."""
    try:
        text = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return None
    out = {}
    for line in text.splitlines():
        key, _, value = line.partition(':')
        if key in ('VmRSS', 'VmHWM'):
            out[key] = int(value.split()[0])
    return out if len(out) == 2 else None


class RssSampler(threading.Thread):
    """Samples VmRSS/VmHWM of the given PIDs every ``period_s`` until stopped."""

    def __init__(self, pids: dict[str, int], period_s: float = 0.25) -> None:
        super().__init__(daemon=True)
        self.pids = pids
        self.period_s = period_s
        self.samples: dict[str, list[tuple[float, int, int]]] = {n: [] for n in pids}
        self._halt = threading.Event()

    def run(self) -> None:
        while not self._halt.is_set():
            now = time.monotonic()
            for name, pid in self.pids.items():
                st = _proc_status(pid)
                if st is not None:
                    self.samples[name].append((now, st['VmRSS'], st['VmHWM']))
            self._halt.wait(self.period_s)

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=5.0)

    def at(self, name: str, t: float) -> tuple[int, int] | None:
        """(VmRSS, VmHWM) kB of the first sample at or after wall time ``t``."""
        for ts, rss, hwm in self.samples[name]:
            if ts >= t:
                return rss, hwm
        return None

    def last_before(self, name: str, t: float) -> tuple[int, int] | None:
        best = None
        for ts, rss, hwm in self.samples[name]:
            if ts <= t:
                best = (rss, hwm)
        return best


def cmd_long(args: argparse.Namespace) -> int:
    out = args.out / 'long'
    nedc = get_cycle('nedc')
    n = args.nedcs
    times = np.concatenate([nedc.time_s[:-1] + i * nedc.duration_s for i in range(n)]
                           + [[n * nedc.duration_s]])
    speeds = np.concatenate([nedc.speed_m_s[:-1]] * n + [[nedc.speed_m_s[-1]]])
    route = _write_route(out / f'nedc_x{n}.csv', times, speeds, f'{n} NEDCs back to back')
    env = domain_env(args.domain_id)
    spec = GraphSpec(route=str(route), out=out / 'run', namespace='/long', overwrite=True)
    print(f'reliability long: {route.name} ({times[-1]:g} s), lockstep ...', flush=True)
    t0 = time.monotonic()
    procs = start_graph(spec, env)
    sampler = RssSampler({name: p.pid for name, p in procs.items()})
    sampler.start()
    t_start = t_end = None
    planner_log = spec.out_dir / 'planner.log'
    try:
        deadline = t0 + args.timeout
        while procs['plant'].poll() is None and time.monotonic() < deadline:
            if t_start is None and planner_log.is_file() and \
                    'joining at step 0' in planner_log.read_text(errors='replace'):
                t_start = time.monotonic()
            if any(procs[k].poll() is not None for k in ('planner', 'recorder')):
                break
            time.sleep(0.1)
        t_end = time.monotonic()
        completed = procs['plant'].poll() == 0
    finally:
        codes = {name: stop_process(p) for name, p in procs.items()}
        sampler.stop()
    wall = time.monotonic() - t0
    summary = _summarise(spec.out_dir, spec.bag, '/long')
    checks = _counts_check(summary, '/long')
    plant = summary.get('plant', {})
    rss: dict[str, dict] = {}
    rows = []
    if t_start is None:
        t_start = t0
    span = t_end - t_start
    for name in ('plant', 'planner', 'recorder'):
        marks = {'start': sampler.at(name, t_start)}
        for frac in (0.25, 0.5, 0.75):
            marks[f'{int(frac * 100)}%'] = sampler.at(name, t_start + frac * span)
        # the end: the last sample before the last 2 % of the run (the plant exits at the
        # route's end, and a process tearing down reports less)
        marks['end'] = sampler.last_before(name, t_start + 0.98 * span)
        mb = {k: (round(v[0] / 1024, 1) if v else None) for k, v in marks.items()}
        hwm = [h for ts, _, h in sampler.samples[name] if ts <= t_end]
        peak = round(max(hwm) / 1024, 1) if hwm else None
        growth = (mb['end'] - mb['start']) if mb['start'] and mb['end'] else None
        rss[name] = {'rss_mb': mb, 'peak_hwm_mb_end': peak,
                     'peak_hwm_mb_start': round(marks['start'][1] / 1024, 1)
                     if marks['start'] else None,
                     'growth_mb': round(growth, 1) if growth is not None else None,
                     'samples': len(sampler.samples[name])}
        rows.append([name, *[mb[k] for k in ('start', '25%', '50%', '75%', 'end')],
                     rss[name]['peak_hwm_mb_start'], peak,
                     f'{growth:+.1f}' if growth is not None else '-'])
    # flat: no node grows by more than 10 % of its start RSS (and 20 MB) over the route
    flat = all(r['growth_mb'] is not None
               and r['growth_mb'] <= max(20.0, 0.1 * r['rss_mb']['start']) for r in rss.values())
    lost = sum(checks['lost'].values())
    ok = completed and flat and lost == 0 and plant.get('missed_commands') == 0
    print(_table(rows, ['node', 'RSS start MB', '25%', '50%', '75%', 'end', 'HWM start',
                        'HWM end', 'growth']))
    print(f'  route {times[-1]:g} s in {span:.1f} s wall ({times[-1] / max(span, 1e-9):.0f}x), '
          f'{wall:.1f} s with start and stop; published {sum(checks["published"].values())}, '
          f'recorded {sum(checks["recorded"].values())}, lost {lost}, missed '
          f'{plant.get("missed_commands")}; exit codes {codes}')
    path = _save(args.out, 'long', {'route': str(route), 'route_s': float(times[-1]),
                                    'wall_s': round(wall, 2), 'run_wall_s': round(span, 2),
                                    'completed': completed, 'rss': rss, **checks,
                                    'missed': plant.get('missed_commands'),
                                    'exit_codes': codes, 'passed': ok})
    print(f'  {"PASS" if ok else "FAIL"}; written {path}')
    return 0 if ok else 1


# -------------------------------------------------------------------------------------------
# soak


def _resources(pid: int) -> dict[str, float] | None:
    """RSS (MB) and open file descriptors of a live process; None when it is gone."""
    st = _proc_status(pid)
    try:
        fds = len(os.listdir(f'/proc/{pid}/fd'))
    except OSError:
        return None
    if st is None:
        return None
    return {'rss_mb': round(st['VmRSS'] / 1024, 2), 'fds': fds}


def _growth(first: dict | None, last: dict | None) -> dict[str, float | None]:
    """Relative growth (%) of RSS and fds from the first run to the last."""
    out: dict[str, float | None] = {}
    for key in ('rss_mb', 'fds'):
        a, b = (first or {}).get(key), (last or {}).get(key)
        out[key] = round(100.0 * (b - a) / a, 2) if a and b is not None else None
    return out


def _wait_file(path: Path, proc, timeout_s: float) -> bool:
    """Until ``path`` exists (True) or ``proc`` exits or the time-out passes (False)."""
    deadline = time.monotonic() + timeout_s
    while not path.is_file():
        if proc.poll() is not None or time.monotonic() > deadline:
            return path.is_file()
        time.sleep(0.02)
    return True


def cmd_soak(args: argparse.Namespace) -> int:
    """``--runs`` lockstep runs of the route with ONE planner process for all of them (it
    joins each new plant as it joins a restarted one), a plant and a recorder (own bag)
    started afresh per run. After each run: RSS and open fds of each node (the plant when
    its summary appears, i.e. at the route's end; the planner and the recorder after the
    plant has left). Growth from run 1 to the last; every run must give the same fuel and
    SoC, publish == record, one command per step, nothing missed or rejected."""
    out = args.out / 'soak'
    env = domain_env(args.domain_id)
    cycle = get_cycle(args.route)
    n_steps = int(round(cycle.duration_s))
    base = GraphSpec(route=args.route, out=out / 'planner', namespace='/soak', overwrite=True)
    base.out_dir.mkdir(parents=True, exist_ok=True)
    print(f'reliability soak: {args.runs} lockstep runs of {cycle.name} ({n_steps} steps), one '
          f'planner process, plant and recorder per run ...', flush=True)
    t0 = time.monotonic()
    planner = start_node(base, 'planner', base.environment(env), append=False)
    per: list[dict] = []
    rows = []
    ok = True
    try:
        for i in range(args.runs):
            spec = GraphSpec(route=args.route, out=out / f'run_{i + 1:02d}', namespace='/soak',
                             overwrite=True)
            if spec.bag.exists():
                shutil.rmtree(spec.bag)
            spec.out_dir.mkdir(parents=True, exist_ok=True)
            (spec.out_dir / 'plant_summary.json').unlink(missing_ok=True)
            run_env = spec.environment(env)
            t_run = time.monotonic()
            procs = {'recorder': start_node(spec, 'recorder', run_env, append=False),
                     'plant': start_node(spec, 'plant', run_env, append=False)}
            res: dict[str, dict | None] = {}
            try:
                if _wait_file(spec.out_dir / 'plant_summary.json', procs['plant'], args.timeout):
                    res['plant'] = _resources(procs['plant'].pid)
                procs['plant'].wait(timeout=args.timeout)
                wait_planner_done(base.out_dir, planner, count=i + 1)
                res['planner'] = _resources(planner.pid)
                res['recorder'] = _resources(procs['recorder'].pid)
            finally:
                codes = {name: stop_process(p) for name, p in procs.items()}
            wall = time.monotonic() - t_run
            summary = _summarise(spec.out_dir, spec.bag, '/soak')
            checks = _counts_check(summary, '/soak')
            plant = summary.get('plant', {})
            cmds = summary.get('bag', {}).get('counts', {}).get('/soak/command')
            good = (codes['plant'] == 0 and codes['recorder'] == 0 and planner.poll() is None
                    and sum(checks['lost'].values()) == 0 and cmds == n_steps
                    and plant.get('missed_commands') == 0
                    and plant.get('rejected_commands') == 0)
            per.append({'run': i + 1, 'wall_s': round(wall, 2), 'exit_codes': codes,
                        'fuel_g': plant.get('fuel_g'), 'soc': plant.get('soc'),
                        'real_time_factor': plant.get('real_time_factor'),
                        'commands_recorded': cmds, 'missed': plant.get('missed_commands'),
                        'rejected': plant.get('rejected_commands'), **checks,
                        'resources': res, 'passed': good})
            cell = lambda r: (f"{r['rss_mb']:.1f}/{r['fds']}" if r else '-')  # noqa: E731
            rows.append([i + 1, f'{wall:.1f}', f"{plant.get('fuel_g', float('nan')):.4f}",
                         f"{plant.get('soc', float('nan')):.6f}", cmds,
                         plant.get('missed_commands'), cell(res.get('plant')),
                         cell(res.get('planner')), cell(res.get('recorder')),
                         'PASS' if good else 'FAIL'])
            print('  ' + '  '.join(str(c) for c in rows[-1]), flush=True)
            ok &= good
    finally:
        planner_rc = stop_process(planner)
    wall = time.monotonic() - t0
    print(_table(rows, ['run', 'wall s', 'fuel g', 'SoC', 'commands', 'missed',
                        'plant MB/fds', 'planner MB/fds', 'recorder MB/fds', 'check']))
    same = len({(r['fuel_g'], r['soc']) for r in per}) == 1
    growth = {name: _growth(per[0]['resources'].get(name), per[-1]['resources'].get(name))
              for name in ('plant', 'planner', 'recorder')}
    worst = {name: {key: max((abs(_growth(per[0]['resources'].get(name),
                                           r['resources'].get(name))[key] or 0.0))
                             for r in per) for key in ('rss_mb', 'fds')}
             for name in ('plant', 'planner', 'recorder')}
    flat = all(v is not None and abs(v) < args.max_growth_pct
               for g in growth.values() for v in g.values())
    for name in ('plant', 'planner', 'recorder'):
        g, w = growth[name], worst[name]
        print(f'  {name}: growth run 1 -> {args.runs}: RSS {g["rss_mb"]:+.2f} %, fds '
              f'{g["fds"]:+.2f} % (largest against run 1: {w["rss_mb"]:.2f} %, '
              f'{w["fds"]:.2f} %)')
    print(f'  {args.runs} runs in {wall:.1f} s; the same fuel and SoC in every run: '
          f'{"yes" if same else "NO"}; planner exit code {planner_rc}; target growth < '
          f'{args.max_growth_pct:g} %: {"met" if flat else "NOT met"}')
    ok = ok and same and flat and planner_rc == 0
    path = _save(args.out, 'soak', {'runs': args.runs, 'route': cycle.name,
                                    'wall_s': round(wall, 2), 'same_fuel_and_soc': same,
                                    'growth_pct': growth, 'largest_growth_pct': worst,
                                    'planner_exit_code': planner_rc, 'passed': ok,
                                    'per_run': per})
    print(f'  {"PASS" if ok else "FAIL"}; written {path}')
    return 0 if ok else 1


# -------------------------------------------------------------------------------------------
# load


def cmd_load(args: argparse.Namespace) -> int:
    """The graph, fault and load tests (or the whole suite with --suite) under
    scripts/with_load.sh with --hogs busy processes, --rounds times in a row."""
    root = Path(__file__).resolve().parents[1]
    hogs = args.hogs if args.hogs is not None else (os.cpu_count() or 1)
    if args.suite:
        what = ['bash', str(root / 'scripts' / 'run_tests.sh')]
    else:
        what = [sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider',
                *(str(root / 'tests' / f) for f in ('test_node_graph.py', 'test_faults.py',
                                                     'test_load.py'))]
    cmd = ['bash', str(root / 'scripts' / 'with_load.sh'), str(hogs), *what]
    print(f'reliability load: {" ".join(what[-3:] if not args.suite else what)} under '
          f'{hogs} busy process(es), {args.rounds} round(s) ...', flush=True)
    per = []
    for i in range(args.rounds):
        t0 = time.monotonic()
        proc = subprocess.run(cmd, cwd=root, capture_output=True, text=True,
                              timeout=args.timeout)
        wall = time.monotonic() - t0
        tail = [x for x in proc.stdout.splitlines() if x.strip()][-12:]
        verdict = next((x for x in reversed(tail) if ' passed' in x or ' failed' in x), '')
        failed = [x for x in proc.stdout.splitlines() if x.startswith('FAILED')]
        per.append({'round': i + 1, 'exit_code': proc.returncode, 'wall_s': round(wall, 1),
                    'result': verdict.strip('= '), 'failed': failed})
        print(f'  round {i + 1}: exit {proc.returncode} in {wall:.0f} s: '
              f'{verdict.strip("= ")}', flush=True)
        for line in failed:
            print(f'    {line}')
        log = args.out / 'load' / f'round_{i + 1}.log'
        log.parent.mkdir(parents=True, exist_ok=True)
        log.write_text(proc.stdout + '\n--- stderr ---\n' + proc.stderr)
    ok = all(r['exit_code'] == 0 for r in per)
    path = _save(args.out, 'load', {'hogs': hogs, 'suite': args.suite, 'rounds': per,
                                    'passed': ok})
    print(f'  {sum(r["exit_code"] == 0 for r in per)} of {args.rounds} round(s) passed; '
          f'written {path}')
    return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    sub = p.add_subparsers(dest='command', required=True)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument('--out', type=Path, default=Path('out/reliability'))
    common.add_argument('--domain-id', type=int, default=90)
    common.add_argument('--timeout', type=float, default=1800.0, help='wall s per run')
    m = sub.add_parser('multi', parents=[common], help='vehicles at once, own namespaces')
    m.add_argument('--vehicles', type=int, default=8)
    m.add_argument('--route', default='japan_10_15')
    m.add_argument('--shared-clock', action='store_true',
                   help='leave /clock global (shows the cross-talk the remapping avoids)')
    r = sub.add_parser('repeat', parents=[common], help='lockstep runs in a row')
    r.add_argument('--runs', type=int, default=20)
    r.add_argument('--route-s', type=int, default=300)
    lg = sub.add_parser('long', parents=[common], help='NEDCs back to back, RSS per node')
    lg.add_argument('--nedcs', type=int, default=3)
    sk = sub.add_parser('soak', parents=[common],
                        help='lockstep runs with one planner process; RSS and fds per run')
    sk.add_argument('--runs', type=int, default=20)
    sk.add_argument('--route', default='nedc')
    sk.add_argument('--max-growth-pct', type=float, default=5.0)
    ld = sub.add_parser('load', parents=[common],
                        help='graph, fault and load tests under scripts/with_load.sh')
    ld.add_argument('--hogs', type=int, default=None, help='busy processes (default: cores)')
    ld.add_argument('--rounds', type=int, default=1)
    ld.add_argument('--suite', action='store_true', help='the whole suite (run_tests.sh)')
    args = p.parse_args(argv)
    if getattr(args, 'vehicles', 1) < 1 or getattr(args, 'runs', 1) < 1 \
            or getattr(args, 'nedcs', 1) < 1 or getattr(args, 'rounds', 1) < 1 \
            or (getattr(args, 'hogs', None) or 0) < 0 or not 0 <= args.domain_id <= 101:
        p.error('--vehicles, --runs, --nedcs and --rounds must be >= 1, --hogs >= 0, '
                '--domain-id in 0..101')
    return {'multi': cmd_multi, 'repeat': cmd_repeat, 'long': cmd_long, 'soak': cmd_soak,
            'load': cmd_load}[args.command](args)


if __name__ == '__main__':
    sys.exit(main())
