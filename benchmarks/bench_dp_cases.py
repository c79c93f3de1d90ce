"""Benchmark of the HEV DP (problem 38-39) on the four cases of Table 2, laid out like
Tables 3-4 of the paper.

Routes: NEDC (built in, 1180 steps) stands in for the paper's route I and UDDS (shared
data, 1369 steps) for route II; exact model, SoC(0) = 0.6, |SoC(N) - SoC(0)| <= 0.005.
For every (route, case) it prints our calculation time (``PlanResult.solve_seconds``: the
backward pass including building the stage tables; the forward pass is listed apart) beside
the paper's (minutes), the total cost and km/L beside the paper's, the final SoC and the
steps per mode. The paper's vehicle data are not all public (see the vehicle YAML), so
absolute costs differ; the comparison is in the trend between cases (costs relative to
case 4 are printed for both).

In the same run:

- the speed-up of :func:`dp_core.solve` over :func:`dp_reference.reference_solve` on the
  same HEV stage tables reduced to the first ``--ref-steps`` steps of NEDC with case 1
  (tables built once, not timed), with both costs V_0(SoC0) and the agreement;
- the baseline model (eq. 1) for case 2: its own DP cost and km/L, and its control sequence
  replayed open loop in the exact model's tables (cost and final SoC it really gets);
- the table worker: NEDC case 1 built in one process, against the default (a forked worker
  builds tables during the backward pass), with the ratio;
- the peak memory: max RSS of the process (``ru_maxrss``), of its table worker, and the peak
  traced allocation of the biggest case re-run under ``tracemalloc``;
- PASS/FAIL against the targets: case 4 NEDC <= 10 s, case 1 NEDC <= 1 s, peak memory < 2 GB.

Results are written as JSON to ``out/bench_dp_cases.json`` (``--out``).

By default (issue 11) it runs instead the speed section of ``dp_speed_routes.py``:
NEDC, UDDS, HWFET and seeded synthetic routes of 1800-7200 steps, both formulations,
cases 2 and 4, each in its own process, the whole ``hev-dp`` process, the reference
speed-up; ``--paper-tables`` gives the Tables 3-4 layout described above.

Usage::

    . scripts/env.sh
    PYTHONPATH=src/hev_sim_node:src/hev_msgs_py:src/hev_dp_planner \\
        python benchmarks/bench_dp_cases.py [--cases 1 2 3 4] [--routes nedc udds] [--quick]
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import resource
import sys
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from hev_dp_planner.solver.dp_core import DPGrid, TerminalWindow, solve
from hev_dp_planner.solver.dp_reference import reference_solve
from hev_dp_planner.plan.planning import TERMINAL_HALF_WIDTH, PlanResult, plan_route
from hev_dp_planner.plan.problem import CASES, HevDpProblem
from hev_sim_node.model.cycles import DriveCycle, get_cycle
from hev_sim_node.model.dynamics import Mode
from hev_sim_node.model.params import VehicleParams, load_vehicle_params
from hev_sim_node.model.reference_data import find_shared_data

ROOT = Path(__file__).resolve().parents[1]
SOC0 = 0.6

#: Tables 3 (route I) and 4 (route II): calculation time (min), total cost (g), km/L
PAPER: dict[str, dict[int, tuple[float, float, float]]] = {
    'nedc': {1: (8.2, 124.9, 64.50), 2: (17.7, 122.7, 65.69), 3: (42.0, 122.8, 65.64),
             4: (95.3, 122.7, 65.69)},
    'udds': {1: (10.1, 147.0, 59.53), 2: (22.4, 145.4, 60.19), 3: (47.4, 145.3, 60.25),
             4: (70.0, 145.2, 60.25)},
}
PAPER_ROUTE = {'nedc': 'route I (Table 3)', 'udds': 'route II (Table 4)'}

TARGET_CASE4_NEDC_S = 10.0
TARGET_CASE1_NEDC_S = 1.0
TARGET_MEMORY_MIB = 2048.0


# ---------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------


def load_route(name: str) -> DriveCycle:
    if name == 'nedc':
        return get_cycle('nedc')
    if name == 'udds':
        return get_cycle(find_shared_data() / 'cycles' / 'cycle_udds.csv')
    raise SystemExit(f'--routes: unknown route {name!r} (use nedc, udds)')


def head(cycle: DriveCycle, n_steps: int, name: str | None = None) -> DriveCycle:
    """The first ``n_steps`` steps of a route."""
    n = min(n_steps, cycle.n_samples - 1)
    return DriveCycle(name or f'{cycle.name}[:{n}]', cycle.time_s[:n + 1].copy(),
                      cycle.speed_m_s[:n + 1].copy())


def max_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def max_child_rss_mib() -> float:
    """Largest peak RSS of a finished child: the forked table workers (they share the
    parent's pages copy-on-write, so parent + child over-counts)."""
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0


def progress(label: str) -> Callable[[int, int], None]:
    state = {'t0': time.perf_counter(), 'last': 0.0}

    def cb(done: int, total: int) -> None:
        now = time.perf_counter()
        if done == total or now - state['last'] > 1.0:
            state['last'] = now
            print(f'\r  {label}: backward pass {done}/{total} steps, '
                  f'{now - state["t0"]:.1f} s', end='' if done < total else '\n',
                  file=sys.stderr, flush=True)
    return cb


def control_indices(r: PlanResult) -> np.ndarray:
    """Index of the planned control of every step in the step's table (EV, parallel,
    power-split layout of :class:`HevDpProblem`), checked against the control sets."""
    p = r.problem
    g = r.grid
    n_par = p.tau_e_grid_nm.size
    n_w = p.omega_e_grid_rad_s.size
    i_tau = np.rint(r.tau_e_nm / g.dtau_e_nm).astype(int)
    i_w = np.rint(r.omega_e_rad_s / p.omega_e_grid_rad_s[1]).astype(int) if n_w > 1 else 0
    j = np.where(r.mode == Mode.EV, 0,
                 np.where(r.mode == Mode.PARALLEL, 1 + i_tau, 1 + n_par + i_tau * n_w + i_w))
    for k in (0, r.n_steps // 2, r.n_steps - 1):
        c = p.controls(k)
        if not (c.mode[j[k]] == r.mode[k] and c.tau_e_nm[j[k]] == r.tau_e_nm[k]):
            raise RuntimeError(f'control index of step {k} not recovered')
    return j


def replay_in(problem: HevDpProblem, j: np.ndarray, soc0: float) -> dict[str, Any]:
    """Apply a control sequence open loop in another problem's (state-independent) tables."""
    cost = 0.0
    fuel = 0.0
    soc = soc0
    infeasible = 0
    for k in range(problem.n_steps):
        t = problem.stage(k)
        if t.state_dependent:
            return {'skipped': 'state-dependent battery tables'}
        c = float(t.cost[j[k]])
        if not np.isfinite(c):
            infeasible += 1
            continue
        cost += c
        fuel += float(problem.controls(k).fuel_rate_g_s[j[k]]) * problem.dt_s
        soc += float(t.dx[j[k]])
    litres = fuel / problem.params.cost.fuel_density_g_per_l
    return {'total_cost_g': cost, 'fuel_g': fuel, 'soc_final': soc,
            'km_per_l': problem.cycle.distance_m / 1000.0 / litres if litres > 0 else None,
            'infeasible_steps_in_exact_model': infeasible}


def run_case(params: VehicleParams, route: str, cycle: DriveCycle, case: int,
             model: str = 'exact', workers: int | None = None
             ) -> tuple[dict[str, Any], PlanResult]:
    gc.collect()
    t0 = time.perf_counter()
    r = plan_route(params, cycle, case, model, SOC0,  # type: ignore[arg-type]
                   progress=progress(f'{route} case {case} {model}'), workers=workers,
                   formulation='paper')      # Tables 3-4 are the paper's problem (38)
    wall = time.perf_counter() - t0
    s = r.summary()
    s.update({
        'route': route, 'cycle': r.cycle_name, 'solve_seconds': r.solve_seconds,
        'tables_seconds': r._stages.build_seconds,
        'solver_seconds': r.solve_seconds - r._stages.build_seconds,
        'forward_seconds': r.forward_seconds, 'wall_seconds': wall,
        'distinct_tables': len({r.problem._key(k) for k in range(r.n_steps)}),
        'table_worker': None if r._stages.worker is None else {
            'built_in_main': r._stages.worker.built_here,
            'built_by_worker': r._stages.worker.built_by_worker},
        'max_rss_mib_after': max_rss_mib(), 'dp_stats': r.solution.stats,
    })
    if route in PAPER and case in PAPER[route]:
        t_min, cost, kmpl = PAPER[route][case]
        s['paper'] = {'calculation_time_min': t_min, 'total_cost_g': cost, 'km_per_l': kmpl}
    return s, r


def fmt_modes(mc: dict[str, int]) -> str:
    return f'{mc["ev"]:4d}/{mc["parallel"]:3d}/{mc["split"]:4d}'


def print_table(route: str, rows: list[dict[str, Any]], quick: bool) -> None:
    cyc = rows[0]
    title = PAPER_ROUTE.get(route, route)
    print(f'\n== {route.upper()} ({cyc["n_steps"]} steps, {cyc["distance_km"]:.2f} km), stand-in '
          f'for the paper\'s {title}; exact model, SoC0 {SOC0}'
          + (' [QUICK: truncated route, paper figures not comparable]' if quick else ''))
    ref4 = next((r for r in rows if r['case'] == 4), None)
    print('case | calc. time: ours (s)  paper (min) | total cost g: ours   paper | '
          'vs case 4 %: ours paper | km/L: ours  paper | SoC(N)  | EV/par/split | '
          'tables+solver, fwd (s)')
    for r in rows:
        p = r.get('paper', {})
        pc = p.get('total_cost_g', float('nan'))
        rel_ours = rel_paper = float('nan')
        if ref4 is not None:
            rel_ours = 100.0 * (r['total_cost_g'] / ref4['total_cost_g'] - 1.0)
            rel_paper = 100.0 * (pc / ref4.get('paper', {}).get('total_cost_g', float('nan'))
                                 - 1.0)
        nan = float('nan')
        print(f'  {r["case"]}  | {r["solve_seconds"]:14.2f}  '
              f'{p.get("calculation_time_min", nan):10.1f}  | '
              f'{r["total_cost_g"]:12.1f}  {pc:6.1f} | {rel_ours:+9.2f} {rel_paper:+5.2f} | '
              f'{r["km_per_l"]:9.2f}  {p.get("km_per_l", nan):5.2f} | '
              f'{r["soc_final"]:.4f}  | {fmt_modes(r["mode_counts"])} | '
              f'{r["tables_seconds"]:.2f}+{r["solver_seconds"]:.2f}, '
              f'{r["forward_seconds"]:.2f}')
    for r in rows:
        if r['infeasible_steps']:
            print(f'  case {r["case"]}: {len(r["infeasible_steps"])} infeasible steps')


# ---------------------------------------------------------------------------------------
# parts of the benchmark
# ---------------------------------------------------------------------------------------


def bench_reference(params: VehicleParams, n_steps: int, case: int) -> dict[str, Any]:
    """Fast vs reference solver on the same HEV stage tables (first steps of NEDC)."""
    cycle = head(get_cycle('nedc'), n_steps, f'nedc[:{n_steps}]')
    spec = CASES[case]
    problem = HevDpProblem(params, cycle, spec, 'exact')
    t0 = time.perf_counter()
    tables = [problem.stage(k) for k in range(problem.n_steps)]
    t_tables = time.perf_counter() - t0
    grid = DPGrid(spec.soc_min, spec.soc_max, spec.dx_soc)
    window = TerminalWindow(SOC0 - TERMINAL_HALF_WIDTH, SOC0 + TERMINAL_HALF_WIDTH)
    fast_times = []
    fast = None
    for _ in range(5):
        t0 = time.perf_counter()
        fast = solve(tables, grid, window)
        fast_times.append(time.perf_counter() - t0)
    assert fast is not None
    t0 = time.perf_counter()
    ref = reference_solve(tables, grid, window, progress=progress(f'reference nedc[:{n_steps}]'))
    t_ref = time.perf_counter() - t0
    t_fast = min(fast_times)
    fin = np.isfinite(ref.value)
    same_fin = bool(np.array_equal(np.isfinite(fast.value), fin))
    rel = 0.0
    if fin.any():
        rel = float(np.max(np.abs(fast.value[fin] - ref.value[fin])
                           / np.maximum(1.0, np.abs(ref.value[fin]))))
    v_fast, v_ref = fast.value_at(0, SOC0), ref.value_at(0, SOC0)
    n_u = int(problem.n_controls_max)
    return {
        'route': cycle.name, 'case': case, 'n_steps': problem.n_steps, 'n_soc': grid.n,
        'n_controls_max': n_u, 'tables_seconds': t_tables,
        'fast_seconds': t_fast, 'reference_seconds': t_ref, 'speedup': t_ref / t_fast,
        'V0_fast_g': v_fast, 'V0_reference_g': v_ref,
        'V0_rel_diff': abs(v_fast - v_ref) / max(abs(v_ref), 1e-12),
        'max_rel_value_diff': rel, 'same_feasible_states': same_fin,
        'same_infeasible_from': fast.infeasible_from == ref.infeasible_from,
        'policy_identical_share': float(np.mean(fast.policy == ref.policy)),
        'feasible': bool(fast.feasible and ref.feasible),
    }


def bench_memory(params: VehicleParams, route: str, cycle: DriveCycle, case: int) -> dict:
    """Re-run one case under tracemalloc (slower; timings of this run are not reported)."""
    gc.collect()
    tracemalloc.start()
    try:
        r = plan_route(params, cycle, case, 'exact', SOC0, formulation='paper',
                       progress=progress(f'{route} case {case} under tracemalloc'))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    out = {'route': route, 'case': case, 'n_steps': r.n_steps,
           'n_soc': int(r.problem.soc_grid.size),
           'n_controls_max': int(r.problem.n_controls_max),
           'distinct_tables': len({r.problem._key(k) for k in range(r.n_steps)}),
        'table_worker': None if r._stages.worker is None else {
            'built_in_main': r._stages.worker.built_here,
            'built_by_worker': r._stages.worker.built_by_worker},
           'peak_traced_mib': peak / 2**20}
    del r
    return out


def verdict(ok: bool | None) -> str:
    return 'SKIP' if ok is None else ('PASS' if ok else 'FAIL')


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ['--one']:          # one configuration of the speed section, as JSON
        import dp_speed_routes as sr
        name, form, case = argv[1], argv[2], int(argv[3])
        print(json.dumps(sr.run_one(name, form, case), default=float))
        return 0
    if '--paper-tables' not in argv:
        return speed_main(argv)
    argv = [a for a in argv if a != '--paper-tables']
    ap = argparse.ArgumentParser(description=(__doc__ or '').split('\n')[0])
    ap.add_argument('--cases', type=int, nargs='+', default=[1, 2, 3, 4],
                    choices=sorted(CASES), help='cases of Table 2 (default 1 2 3 4)')
    ap.add_argument('--routes', nargs='+', default=['nedc', 'udds'], choices=['nedc', 'udds'],
                    help='routes (default nedc udds)')
    ap.add_argument('--quick', action='store_true',
                    help='first 200 steps of each route, reference on 15 steps, no tracemalloc')
    ap.add_argument('--ref-steps', type=int, default=None,
                    help='steps of NEDC for the reference comparison (default 60; quick 15)')
    ap.add_argument('--ref-case', type=int, default=1, choices=sorted(CASES),
                    help='grid of the reference comparison (default case 1)')
    ap.add_argument('--no-tracemalloc', action='store_true',
                    help='skip the tracemalloc re-run of the biggest case')
    ap.add_argument('--out', type=Path, default=ROOT / 'out' / 'bench_dp_cases.json',
                    help='JSON results file (default out/bench_dp_cases.json)')
    args = ap.parse_args(argv)
    if hasattr(sys.stdout, 'reconfigure'):
        sys.stdout.reconfigure(line_buffering=True)  # keep the table and progress in order
    ref_steps = args.ref_steps if args.ref_steps is not None else (15 if args.quick else 60)
    cases = sorted(set(args.cases))
    routes = list(dict.fromkeys(args.routes))

    print(f'machine: {os.cpu_count()} cores, {platform.processor() or platform.machine()}, '
          f'Python {platform.python_version()}, numpy {np.__version__}')
    params = load_vehicle_params()
    cycles = {name: load_route(name) for name in routes}
    if args.quick:
        cycles = {name: head(c, 200, f'{c.name}[:200]') for name, c in cycles.items()}
    # warm-up (imports, lazily loaded component fits): a 40-step route, not reported
    t0 = time.perf_counter()
    plan_route(params, head(get_cycle('nedc'), 40), 1, 'exact', SOC0)
    print(f'warm-up solve (40 steps, case 1): {time.perf_counter() - t0:.2f} s; max RSS '
          f'{max_rss_mib():.0f} MiB')

    results: dict[str, Any] = {
        'machine': {'cpu_count': os.cpu_count(), 'python': platform.python_version(),
                    'numpy': np.__version__, 'platform': platform.platform()},
        'quick': bool(args.quick), 'soc0': SOC0, 'terminal_half_width': TERMINAL_HALF_WIDTH,
        'vehicle': params.name, 'routes': {}, 'baseline_case2': {}, 'reference': None,
        'memory': {}, 'targets': {},
    }
    failures: list[str] = []

    # ---- Tables 3-4
    exact_case2: dict[str, PlanResult] = {}
    for route in routes:
        cycle = cycles[route]
        rows = []
        for case in cases:
            try:
                s, r = run_case(params, route, cycle, case)
            except Exception as exc:  # keep the other cases going, report it
                failures.append(f'{route} case {case}: {type(exc).__name__}: {exc}')
                print(f'  {route} case {case}: FAILED: {exc}', file=sys.stderr)
                continue
            rows.append(s)
            if case == 2:
                exact_case2[route] = r
            del r
        results['routes'][route] = {
            'cycle': cycle.name, 'n_steps': cycle.n_samples - 1,
            'distance_km': cycle.distance_m / 1000.0,
            'cases': {str(s['case']): s for s in rows}}
        if rows:
            print_table(route, rows, args.quick)

    # ---- the background table worker against one process, same run
    if 'nedc' in routes and 1 in cases and 'nedc' in results['routes'] \
            and '1' in results['routes']['nedc']['cases']:
        print('\n== stage tables built by a forked worker during the backward pass (NEDC, case 1)')
        try:
            one, _ = run_case(params, 'nedc', cycles['nedc'], 1, workers=0)
            two = results['routes']['nedc']['cases']['1']
            ratio = one['solve_seconds'] / max(two['solve_seconds'], 1e-9)
            tw = two.get('table_worker') or {}
            print(f"  one process {one['solve_seconds']:.2f} s, with the worker "
                  f"{two['solve_seconds']:.2f} s ({tw.get('built_in_main', 0)} tables built in "
                  f"the main process, {tw.get('built_by_worker', 0)} by the worker): "
                  f'{ratio:.2f}x; same total cost: {one["total_cost_g"] == two["total_cost_g"]}')
            results['table_worker'] = {'one_process_s': one['solve_seconds'],
                                       'with_worker_s': two['solve_seconds'], 'ratio': ratio}
        except Exception as exc:
            failures.append(f'table worker comparison: {type(exc).__name__}: {exc}')
            print(f'  FAILED: {exc}', file=sys.stderr)

    # ---- baseline model, case 2
    print('\n== baseline model (eq. 1) vs exact model, case 2')
    for route in routes:
        cycle = cycles[route]
        try:
            ex = exact_case2.get(route)
            if ex is None:
                _, ex = run_case(params, route, cycle, 2)
            sb, rb = run_case(params, route, cycle, 2, 'baseline')
            replay = replay_in(ex.problem, control_indices(rb), SOC0)
        except Exception as exc:
            failures.append(f'{route} baseline case 2: {type(exc).__name__}: {exc}')
            print(f'  {route}: FAILED: {exc}', file=sys.stderr)
            continue
        entry = {'exact': {'total_cost_g': ex.total_cost_g, 'km_per_l': ex.km_per_l,
                           'soc_final': float(ex.soc[-1]), 'mode_counts': ex.mode_counts},
                 'baseline': {'total_cost_g': rb.total_cost_g, 'km_per_l': rb.km_per_l,
                              'soc_final': float(rb.soc[-1]), 'mode_counts': rb.mode_counts,
                              'solve_seconds': rb.solve_seconds},
                 'baseline_replayed_in_exact_model': replay}
        results['baseline_case2'][route] = entry
        print(f'  {route}: exact    cost {ex.total_cost_g:8.2f} g, {ex.km_per_l:6.2f} km/L, '
              f'SoC(N) {ex.soc[-1]:.4f}, EV/par/split {fmt_modes(ex.mode_counts)}')
        print(f'  {route}: baseline cost {rb.total_cost_g:8.2f} g, {rb.km_per_l:6.2f} km/L, '
              f'SoC(N) {rb.soc[-1]:.4f}, EV/par/split {fmt_modes(rb.mode_counts)}  '
              f'(its own model; {100 * (rb.total_cost_g / ex.total_cost_g - 1):+.2f} % vs exact)')
        if 'skipped' not in replay:
            kmpl = replay['km_per_l']
            bad = replay['infeasible_steps_in_exact_model']
            print(f'  {route}: baseline plan replayed open loop in the exact tables: cost '
                  f'{replay["total_cost_g"]:8.2f} g, {kmpl:6.2f} km/L, SoC(N) '
                  f'{replay["soc_final"]:.4f}'
                  + (f'; NOT executable as planned: {bad} steps infeasible in the exact model '
                     '(left out of the cost, so it is a lower bound)' if bad else
                     '; every step feasible in the exact model'))
        del ex, rb
    exact_case2.clear()

    # ---- reference speed-up
    print(f'\n== fast solver vs dp_reference.reference_solve: first {ref_steps} steps of NEDC, '
          f'case {args.ref_case} (same stage tables, built once)')
    try:
        ref = bench_reference(params, ref_steps, args.ref_case)
        results['reference'] = ref
        print(f'  N {ref["n_steps"]}, {ref["n_soc"]} SoC points, up to {ref["n_controls_max"]} '
              f'controls per step (tables {ref["tables_seconds"]:.2f} s, not timed)')
        print(f'  reference {ref["reference_seconds"]:.2f} s, fast {ref["fast_seconds"]:.4f} s '
              f'(best of 5): speed-up {ref["speedup"]:.0f}x')
        print(f'  V0(SoC0) fast {ref["V0_fast_g"]:.9f} g, reference {ref["V0_reference_g"]:.9f} g '
              f'(rel. diff {ref["V0_rel_diff"]:.1e}); max rel. value diff '
              f'{ref["max_rel_value_diff"]:.1e}; same feasible states: '
              f'{ref["same_feasible_states"]}; identical policy '
              f'{100 * ref["policy_identical_share"]:.1f} %')
        if not (ref['same_feasible_states'] and ref['V0_rel_diff'] <= 1e-3):
            failures.append('fast and reference solvers disagree')
    except Exception as exc:
        failures.append(f'reference comparison: {type(exc).__name__}: {exc}')
        print(f'  FAILED: {exc}', file=sys.stderr)

    # ---- memory
    rss = max_rss_mib()
    results['memory']['max_rss_mib'] = rss
    child = max_child_rss_mib()
    results['memory']['max_table_worker_rss_mib'] = child
    print(f'\n== peak memory\n  max RSS of the process over the whole run: {rss:.0f} MiB; '
          f'of a table worker: {child:.0f} MiB (sum, an over-count: {rss + child:.0f} MiB)')
    done = [(route, int(c)) for route, v in results['routes'].items() for c in v['cases']]
    if done and not args.no_tracemalloc and not args.quick:
        def size(rc: tuple[str, int]) -> float:
            s = results['routes'][rc[0]]['cases'][str(rc[1])]
            return s['n_soc'] * s['n_controls_max'] * s['distinct_tables']
        route, case = max(done, key=size)
        try:
            mem = bench_memory(params, route, cycles[route], case)
            results['memory']['biggest_case'] = mem
            print(f'  biggest case ({route} case {case}, {mem["n_soc"]} SoC points x '
                  f'{mem["n_controls_max"]} controls, {mem["distinct_tables"]} distinct tables) '
                  f'under tracemalloc: peak traced allocation {mem["peak_traced_mib"]:.0f} MiB')
        except Exception as exc:
            failures.append(f'tracemalloc run: {type(exc).__name__}: {exc}')
    rss = max_rss_mib()
    results['memory']['max_rss_mib'] = rss
    # the target counts the process and its table worker together (an upper bound)
    peak_mib = max(rss + max_child_rss_mib(),
                   results['memory'].get('biggest_case', {}).get('peak_traced_mib', 0.0))

    # ---- targets
    def case_seconds(route: str, case: int) -> float | None:
        s = results['routes'].get(route, {}).get('cases', {}).get(str(case))
        return None if s is None else float(s['solve_seconds'])

    t4 = None if args.quick else case_seconds('nedc', 4)
    t1 = None if args.quick else case_seconds('nedc', 1)
    targets = {
        'case4_nedc_solve_s': {'limit': TARGET_CASE4_NEDC_S, 'value': t4,
                               'ok': None if t4 is None else t4 <= TARGET_CASE4_NEDC_S},
        'case1_nedc_solve_s': {'limit': TARGET_CASE1_NEDC_S, 'value': t1,
                               'ok': None if t1 is None else t1 <= TARGET_CASE1_NEDC_S},
        'peak_memory_mib': {'limit': TARGET_MEMORY_MIB, 'value': peak_mib,
                            'ok': peak_mib < TARGET_MEMORY_MIB},
    }
    results['targets'] = targets
    results['failures'] = failures
    print('\n== targets')
    print(f'  case 4 NEDC solve_seconds <= {TARGET_CASE4_NEDC_S:g} s: '
          f'{verdict(targets["case4_nedc_solve_s"]["ok"])}'
          + (f' ({t4:.2f} s)' if t4 is not None else ''))
    print(f'  case 1 NEDC solve_seconds <= {TARGET_CASE1_NEDC_S:g} s: '
          f'{verdict(targets["case1_nedc_solve_s"]["ok"])}'
          + (f' ({t1:.2f} s)' if t1 is not None else ''))
    print(f'  peak memory < {TARGET_MEMORY_MIB / 1024:g} GB: '
          f'{verdict(targets["peak_memory_mib"]["ok"])} ({peak_mib:.0f} MiB)')
    for f in failures:
        print(f'  ERROR: {f}')

    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2, default=float) + '\n')
    print(f'\nresults written to {args.out}')
    return 1 if failures else 0


def speed_main(argv: list[str]) -> int:
    """The default section: the DP's speed on routes without repetition (issue 11)."""
    import dp_speed_routes as sr
    ap = argparse.ArgumentParser(description='DP speed on routes without repetition; '
                                 '--paper-tables for the Tables 3-4 layout of the paper')
    ap.add_argument('--routes', nargs='+', default=['nedc', 'udds', 'hwfet'] + [
        f'synthetic-{n}' for n in sr.LONG_STEPS])
    ap.add_argument('--formulations', nargs='+', default=['paper', 'drivable'],
                    choices=['paper', 'drivable'])
    ap.add_argument('--cases', type=int, nargs='+', default=[2, 4], choices=sorted(CASES))
    ap.add_argument('--no-cli', action='store_true', help='skip the hev-dp process timings')
    ap.add_argument('--ref-steps', type=int, default=30,
                    help='steps of each route for the reference comparison (0: none)')
    ap.add_argument('--long-case4-max', type=int, default=1800,
                    help='longest synthetic route run with case 4 (memory: 272 kB of '
                    'tables per step)')
    ap.add_argument('--out', type=Path, default=ROOT / 'out' / 'bench_dp_speed.json')
    args = ap.parse_args(argv)
    if hasattr(sys.stdout, 'reconfigure'):
        sys.stdout.reconfigure(line_buffering=True)
    print(f'machine: {os.cpu_count()} cores, {platform.processor() or platform.machine()}, '
          f'Python {platform.python_version()}, numpy {np.__version__}')
    res = sr.run_section(list(dict.fromkeys(args.routes)), args.formulations,
                         sorted(set(args.cases)), not args.no_cli, args.ref_steps,
                         args.out.parent / 'bench_dp_speed_routes', args.long_case4_max)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2, default=float) + '\n')
    print(f'\nresults written to {args.out}')
    return 1 if res['failures'] else 0


if __name__ == '__main__':
    sys.exit(main())
