"""The DP's speed on routes without repetition (issue 11), the part of bench_dp_cases.py
that runs by default.

Routes: NEDC (built in), UDDS and HWFET (shared data, read by the project's cycle loader),
and seeded synthetic routes of 1800, 3600 and 7200 steps
(:func:`hev_dp_planner.studies.synthetic_routes.synthetic_route` over the trips of the three). Every
(route, formulation, case) runs in a fresh Python process (``--one``), so its peak memory is
its own: the DP (plan_route with the default table worker), then the figures. Then the whole
``hev-dp`` process (imports, tables, DP, forward pass, printing) is timed for the routes of
up to 1800 steps. In the same run: the fast solver against ``dp_reference.reference_solve``
on the same tables (paper formulation; a slice of each route, the reference being some 500
times slower), and the discrete-state solver on the compact stages against the same stages
materialised as four full from-state tables (the solver's old input).
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'benchmarks'))
from shared_data import route_arg  # noqa: E402

SOC0 = 0.6
SYNTHETIC_SEED = 11
LONG_STEPS = (1800, 3600, 7200)

GOAL_CASE4_SOLVE_S = 2.0
GOAL_CASE4_WALL_S = 3.0
GOAL_CASE2_SOLVE_S = 1.0
GOAL_MEMORY_MIB = 1024.0
GOAL_MODAL_RATIO = 3.0


def shared_cycle(name: str):
    from hev_sim_node.model.cycles import get_cycle
    return get_cycle(route_arg(name))


def route(name: str):
    """nedc, udds, hwfet or synthetic-N."""
    from hev_sim_node.model.cycles import get_cycle
    from hev_dp_planner.studies.synthetic_routes import synthetic_route
    if name == 'nedc':
        return get_cycle('nedc')
    if name in ('udds', 'hwfet'):
        return shared_cycle(name)
    if name.startswith('synthetic-'):
        n = int(name.split('-', 1)[1])
        return synthetic_route([get_cycle('nedc'), shared_cycle('udds'), shared_cycle('hwfet')],
                               n, SYNTHETIC_SEED, name=name)
    raise SystemExit(f'unknown route {name!r}')


def route_csv(name: str, folder: Path) -> str:
    """A path ``hev-dp --cycle`` reads: the shared file, or the synthetic route written out."""
    if name == 'nedc':
        return 'nedc'
    if name in ('udds', 'hwfet'):
        return route_arg(name)
    c = route(name)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f'{name}.csv'
    rows = '\n'.join(f'{t:.1f},{v:.12g}' for t, v in zip(c.time_s, c.speed_m_s))
    path.write_text('# synthetic route of bench_dp_cases.py (seeded)\ntime_s,speed_m_s\n'
                    + rows + '\n')
    return str(path)


# ---------------------------------------------------------------------------------------
# one configuration, in its own process
# ---------------------------------------------------------------------------------------


def run_one(name: str, formulation: str, case: int) -> dict[str, Any]:
    t_start = time.perf_counter()
    from hev_dp_planner.plan.planning import plan_route
    from hev_sim_node.model.params import load_vehicle_params
    t_import = time.perf_counter() - t_start
    params = load_vehicle_params()
    cycle = route(name)
    c0 = time.process_time()
    t0 = time.perf_counter()
    r = plan_route(params, cycle, case, 'exact', SOC0, formulation=formulation)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    n = r.n_steps
    n_u = int(r.problem.n_controls_max)
    distinct = len({r.problem._key(k) for k in range(n)})
    tw = r._stages.worker
    out = {
        'route': name, 'formulation': formulation, 'case': case, 'n_steps': n,
        'n_soc': int(r.problem.soc_grid.size), 'n_controls': n_u,
        'distinct_tables': distinct, 'solve_s': r.solve_seconds,
        'tables_s': r._stages.build_seconds,
        'solver_s': r.solve_seconds - r._stages.build_seconds,
        'forward_s': r.forward_seconds, 'plan_wall_s': wall,
        'plan_cpu_s_main_process': cpu, 'import_s': t_import,
        'total_cost_g': r.total_cost_g, 'soc_final': float(r.soc[-1]),
        'table_worker': None if tw is None else {'built_in_main': tw.built_here,
                                                 'built_by_worker': tw.built_by_worker,
                                                 'built_for_worker': tw.built_for_worker},
        'max_rss_mib': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        'worker_max_rss_mib': resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0,
    }
    out['solve_ms_per_step'] = 1e3 * r.solve_seconds / n
    out['solve_us_per_10k_controls'] = 1e6 * r.solve_seconds / (n * n_u / 1e4)
    return out


def subprocess_one(name: str, formulation: str, case: int) -> dict[str, Any]:
    cmd = [sys.executable, str(Path(__file__).resolve().parent / 'bench_dp_cases.py'),
           '--one', name, formulation, str(case)]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise RuntimeError(f'{name} {formulation} case {case}: '
                           f'{(res.stderr or res.stdout).strip().splitlines()[-1:]}')
    return json.loads(res.stdout.strip().splitlines()[-1])


def cli_wall(name: str, formulation: str, case: int, folder: Path) -> dict[str, Any]:
    """The whole ``hev-dp`` process: wall time, solve_seconds and peak memory."""
    path = route_csv(name, folder)
    js = folder / f'{name}-{formulation}-{case}.json'
    exe = ROOT / 'install' / 'hev_dp_planner' / 'lib' / 'hev_dp_planner' / 'hev-dp'
    cmd = ([str(exe)] if exe.exists() else [sys.executable, '-m', 'hev_dp_planner.cli'])
    cmd += ['--cycle', path, '--case', str(case), '--formulation', formulation, '--quiet',
            '--json', str(js)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode != 0:
        raise RuntimeError(f'hev-dp {name} {formulation} case {case}: {res.stderr.strip()}')
    s = json.loads(js.read_text())
    return {'route': name, 'formulation': formulation, 'case': case, 'wall_s': wall,
            'solve_s': s['solve_seconds'], 'total_cost_g': s['total_cost_g'],
            'cpu_s': (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime),
            'max_rss_mib_children': after.ru_maxrss / 1024.0}


# ---------------------------------------------------------------------------------------
# the same tables: reference solver, full from-state tables
# ---------------------------------------------------------------------------------------


def _sliced_problem(name: str, n_steps: int, case: int, formulation: str):
    """The first ``n_steps`` of route ``name`` as a DP problem, with its grid and the
    terminal window around :data:`SOC0`."""
    from hev_dp_planner.solver.dp_core import DPGrid, TerminalWindow
    from hev_dp_planner.plan.problem import CASES, HevDpProblem
    from hev_sim_node.model.cycles import DriveCycle
    from hev_sim_node.model.params import load_vehicle_params
    c = route(name)
    cyc = DriveCycle(f'{name}[:{n_steps}]', c.time_s[:n_steps + 1].copy(),
                     c.speed_m_s[:n_steps + 1].copy())
    spec = CASES[case]
    problem = HevDpProblem(load_vehicle_params(), cyc, spec, 'exact', formulation=formulation)
    grid = DPGrid(spec.soc_min, spec.soc_max, spec.dx_soc)
    return problem, grid, TerminalWindow(SOC0 - 0.005, SOC0 + 0.005)


def _value_agreement(fast: np.ndarray, ref: np.ndarray) -> tuple[float, bool]:
    """Largest relative difference of two value arrays where ``ref`` is finite, and whether
    both are finite at the same states."""
    fin = np.isfinite(ref)
    rel = float(np.max(np.abs(fast[fin] - ref[fin])
                       / np.maximum(1.0, np.abs(ref[fin])))) if fin.any() else 0.0
    return rel, bool(np.array_equal(np.isfinite(fast), fin))


def reference_speedup(name: str, n_steps: int, case: int) -> dict[str, Any]:
    from hev_dp_planner.solver.dp_core import solve
    from hev_dp_planner.solver.dp_reference import reference_solve
    problem, grid, window = _sliced_problem(name, n_steps, case, 'paper')
    tables = [problem.stage(k) for k in range(problem.n_steps)]
    fast_t = []
    for _ in range(3):
        t0 = time.perf_counter()
        fast = solve(tables, grid, window)
        fast_t.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    ref = reference_solve(tables, grid, window)
    t_ref = time.perf_counter() - t0
    rel, same = _value_agreement(fast.value, ref.value)
    return {'route': problem.cycle.name, 'case': case, 'n_steps': problem.n_steps,
            'n_controls': int(problem.n_controls_max), 'fast_s': min(fast_t),
            'reference_s': t_ref, 'speedup': t_ref / min(fast_t), 'max_rel_value_diff': rel,
            'same_feasible_states': same,
            'same_infeasible_from': fast.infeasible_from == ref.infeasible_from}


def modal_sharing_speedup(name: str, n_steps: int, case: int) -> dict[str, Any]:
    """solve_modal on the compact stages against the same stages as four full tables."""
    from hev_dp_planner.solver.dp_modal import ModalStage, solve_modal
    problem, grid, window = _sliced_problem(name, n_steps, case, 'drivable')
    compact = [problem.stage(k) for k in range(problem.n_steps)]
    full = [ModalStage(s.tables, s.to_state) for s in compact]
    t0 = time.perf_counter()
    a = solve_modal(compact, grid, window)
    t_a = time.perf_counter() - t0
    t0 = time.perf_counter()
    b = solve_modal(full, grid, window)
    t_b = time.perf_counter() - t0
    rel, same = _value_agreement(a.value, b.value)
    return {'route': problem.cycle.name, 'case': case, 'compact_s': t_a, 'full_tables_s': t_b,
            'speedup': t_b / t_a, 'max_rel_value_diff': rel, 'same_feasible_states': same}


# ---------------------------------------------------------------------------------------
# the section
# ---------------------------------------------------------------------------------------


def mark(ok: bool | None) -> str:
    return '' if ok is None else (' ok' if ok else ' MISSED')


def run_section(routes: list[str], formulations: list[str], cases: list[int],
                cli: bool, ref_steps: int, out_dir: Path, long_case4_max: int
                ) -> dict[str, Any]:
    print(f'\n== the DP on routes without repetition (issue 11); load average '
          f'{os.getloadavg()[0]:.1f}')
    rows: list[dict[str, Any]] = []
    fails: list[str] = []
    hdr = (f'{"route":15s} {"form.":8s} case {"N":>5s} {"dist.":>5s} {"n_u":>6s} | '
           f'{"solve":>6s} {"tables":>6s} {"solver":>6s} {"fwd":>5s} {"wall":>6s} | '
           f'{"ms/step":>7s} {"us/10k":>6s} | {"RSS MiB":>7s} {"worker":>6s} | cost g')
    print(hdr)
    for name in routes:
        n = int(name.split('-')[1]) if name.startswith('synthetic-') else 0
        for case in cases:
            if case == 4 and n > long_case4_max:
                continue
            for form in formulations:
                try:
                    s = subprocess_one(name, form, case)
                except Exception as exc:
                    fails.append(str(exc))
                    print(f'  FAILED: {exc}')
                    continue
                rows.append(s)
                print(f'{name:15s} {form:8s} {case:4d} {s["n_steps"]:5d} '
                      f'{s["distinct_tables"]:5d} {s["n_controls"]:6d} | '
                      f'{s["solve_s"]:6.2f} {s["tables_s"]:6.2f} {s["solver_s"]:6.2f} '
                      f'{s["forward_s"]:5.2f} {s["plan_wall_s"]:6.2f} | '
                      f'{s["solve_ms_per_step"]:7.3f} {s["solve_us_per_10k_controls"]:6.2f} | '
                      f'{s["max_rss_mib"]:7.0f} {s["worker_max_rss_mib"]:6.0f} | '
                      f'{s["total_cost_g"]:.3f}')
    print('  solve = backward pass incl. the main process\'s table building (tables); fwd = '
          'forward pass and decoding; wall = plan_route (feasibility pre-scan + solve + fwd); '
          'distinct = distinct stage tables; us/10k = solve time per 10 000 (step, control) '
          'pairs; RSS = peak of the process and of its forked table worker')
    # modal against paper
    ratios = []
    for name in routes:
        for case in cases:
            by = {r['formulation']: r for r in rows if r['route'] == name and r['case'] == case}
            if 'paper' in by and 'drivable' in by:
                q = by['drivable']['solve_s'] / by['paper']['solve_s']
                ratios.append({'route': name, 'case': case, 'ratio': q})
    if ratios:
        print('  drivable / paper solve time: ' + ', '.join(
            f'{r["route"]} c{r["case"]} {r["ratio"]:.2f}x' for r in ratios)
            + f' (goal <= {GOAL_MODAL_RATIO:g}x)')
    # linear growth
    for form in formulations:
        for case in cases:
            pts = [(r['n_steps'], r['solve_ms_per_step']) for r in rows
                   if r['route'].startswith('synthetic-') and r['formulation'] == form
                   and r['case'] == case]
            if len(pts) >= 2:
                print(f'  growth, {form} case {case}: ' + ', '.join(
                    f'{n} steps {ms:.3f} ms/step' for n, ms in pts))
    cli_rows: list[dict[str, Any]] = []
    if cli:
        print('\n  the whole hev-dp process (imports, tables, DP, forward, output):')
        for name in routes:
            n = int(name.split('-')[1]) if name.startswith('synthetic-') else 0
            if n > 1800:
                continue
            for case in cases:
                for form in formulations:
                    try:
                        c = cli_wall(name, form, case, out_dir)
                    except Exception as exc:
                        fails.append(str(exc))
                        print(f'  FAILED: {exc}')
                        continue
                    cli_rows.append(c)
                    goal = GOAL_CASE4_WALL_S if case == 4 else None
                    print(f'  hev-dp {name:15s} {form:8s} case {case}: wall {c["wall_s"]:5.2f} s'
                          + (f' (goal <= {goal:g} s){mark(c["wall_s"] <= goal)}' if goal else '')
                          + f', solve_seconds {c["solve_s"]:.2f}, CPU {c["cpu_s"]:.2f} s')
    refs, modal = [], []
    if ref_steps > 0:
        print(f'\n  fast solver against dp_reference.reference_solve, the same tables (paper '
              f'formulation, case 1, the first {ref_steps} steps of each route: the reference '
              'takes minutes for a whole route):')
        for name in routes:
            if name.startswith('synthetic-') and name != 'synthetic-1800':
                continue
            try:
                rr = reference_speedup(name, ref_steps, 1)
            except Exception as exc:
                fails.append(f'reference {name}: {exc}')
                continue
            refs.append(rr)
            print(f'    {rr["route"]:22s}: reference {rr["reference_s"]:6.2f} s, fast '
                  f'{rr["fast_s"]:.4f} s: {rr["speedup"]:.0f}x; max rel. value diff '
                  f'{rr["max_rel_value_diff"]:.1e}, same feasible states '
                  f'{rr["same_feasible_states"]}, same infeasible_from '
                  f'{rr["same_infeasible_from"]}')
        if 'drivable' in formulations:
            print('  discrete-state solver: compact stages against the same stages as four '
                  'full from-state tables (case 2, 300 steps):')
            for name in routes[:3]:
                try:
                    mm = modal_sharing_speedup(name, 300, 2)
                except Exception as exc:
                    fails.append(f'modal {name}: {exc}')
                    continue
                modal.append(mm)
                print(f'    {mm["route"]:22s}: full tables {mm["full_tables_s"]:.2f} s, compact '
                      f'{mm["compact_s"]:.2f} s: {mm["speedup"]:.2f}x; max rel. value diff '
                      f'{mm["max_rel_value_diff"]:.1e}, same feasible states '
                      f'{mm["same_feasible_states"]}')
    # goals
    print('\n  goals (routes of up to 1800 steps):')
    worst: dict[str, tuple[float, str]] = {}
    for r in rows:
        if r['n_steps'] > 1800:
            continue
        lab = f'{r["route"]} {r["formulation"]}'
        for key, val in ((f'case {r["case"]} solve ({r["formulation"]})', r['solve_s']),
                         ('peak memory', r['max_rss_mib'] + r['worker_max_rss_mib'])):
            if key not in worst or val > worst[key][0]:
                worst[key] = (val, lab)
    goals = {'case 4 solve (paper)': GOAL_CASE4_SOLVE_S,
             'case 4 solve (drivable)': GOAL_CASE4_SOLVE_S,
             'case 2 solve (paper)': GOAL_CASE2_SOLVE_S,
             'case 2 solve (drivable)': GOAL_CASE2_SOLVE_S, 'peak memory': GOAL_MEMORY_MIB}
    for key, goal in goals.items():
        if key in worst:
            val, lab = worst[key]
            unit = 'MiB' if 'memory' in key else 's'
            print(f'    {key:26s}: worst {val:7.2f} {unit} ({lab}), goal < {goal:g} {unit}'
                  f'{mark(val <= goal)}')
    for c in cli_rows:
        pass
    if cli_rows:
        w4 = [c for c in cli_rows if c['case'] == 4]
        if w4:
            m = max(w4, key=lambda c: c['wall_s'])
            print(f'    {"case 4 hev-dp wall":26s}: worst {m["wall_s"]:7.2f} s ({m["route"]} '
                  f'{m["formulation"]}), goal <= {GOAL_CASE4_WALL_S:g} s'
                  f'{mark(m["wall_s"] <= GOAL_CASE4_WALL_S)}')
    if ratios:
        m = max(ratios, key=lambda r: r['ratio'])
        print(f'    {"drivable / paper":26s}: worst {m["ratio"]:7.2f}x ({m["route"]} case '
              f'{m["case"]}), goal <= {GOAL_MODAL_RATIO:g}x{mark(m["ratio"] <= GOAL_MODAL_RATIO)}')
    for f in fails:
        print(f'  ERROR: {f}')
    return {'runs': rows, 'hev_dp': cli_rows, 'reference': refs, 'modal_sharing': modal,
            'ratios': ratios, 'failures': fails, 'load_average': os.getloadavg()}
