"""Where the backward pass spends its time (issue 11): ``dp_core.solve`` and
``dp_modal.solve_modal`` on tables built beforehand (not timed), timed plainly and then
under ``cProfile``, with the time of the solver's own functions (``_prepare``,
``_apply_groups``, ``_apply_flat``, ``_apply_2d``, ``_bellman_at``, the boundaries, the
hulls and the compiled kernel's entry points).

Usage::

    . scripts/env.sh
    python benchmarks/profile_dp_backward.py [--routes udds synthetic-1800]
        [--formulations paper drivable] [--cases 2 4] [--no-profile]
        [--speed-band-rpm RPM] [--repeats N]

``HEV_DP_KERNEL=numpy`` forces the pure-numpy path of :mod:`hev_dp_planner.solver.dp_kernel`
(also settable per run with ``--kernel numpy``); the kernel in use is printed.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'benchmarks'))

#: functions whose own / cumulative time is listed (name as pstats gives it)
WATCH = ('solve', 'solve_modal', '_prepare', '_pairs_of', '_apply_groups', '_apply_flat',
         '_apply_2d', '_select_in_group', 'hull', '_lower_hull', '_hull_sorted', '_interp',
         '_update', '_merge', '_map_local', '_bellman_at', '_boundary_value',
         '_modal_boundary_value', '_boundaries_2d', 'groups_apply', 'hulls_build',
         'apply_groups_kernel', 'prepare_groups_kernel', '__init__')


def _tables(name: str, formulation: str, case: int, speed_band_rpm: float | None = None
            ) -> tuple[Any, Any, Any, list[Any], float]:
    """The route's stages built beforehand, for the problem ``plan_route`` solves: with the
    drivable formulation the engine-speed state of ``speed_band_rpm`` wide bands (None:
    plan_route's default, ``DEFAULT_SPEED_BAND_RPM``; 0: the mode-only state)."""
    import dp_speed_routes as sr
    from hev_dp_planner.plan.problem import CASES, DEFAULT_SPEED_BAND_RPM, HevDpProblem
    from hev_dp_planner.solver.dp_core import DPGrid, TerminalWindow
    from hev_sim_node.model.params import load_vehicle_params
    c = sr.route(name)
    if speed_band_rpm is None:
        speed_band_rpm = DEFAULT_SPEED_BAND_RPM if formulation == 'drivable' else 0.0
    spec = CASES[case]
    problem = HevDpProblem(load_vehicle_params(), c, spec, 'exact', formulation=formulation,
                           speed_band_rpm=speed_band_rpm)
    grid = DPGrid(spec.soc_min, spec.soc_max, spec.dx_soc)
    window = TerminalWindow(sr.SOC0 - 0.005, sr.SOC0 + 0.005)
    t0 = time.perf_counter()
    tables = [problem.stage(k) for k in range(problem.n_steps)]
    return problem, grid, window, tables, time.perf_counter() - t0


def profile_one(name: str, formulation: str, case: int, profile: bool,
                speed_band_rpm: float | None = None, repeats: int = 3) -> dict[str, Any]:
    from hev_dp_planner.solver.dp_core import solve
    from hev_dp_planner.solver.dp_modal import solve_modal
    problem, grid, window, tables, t_tab = _tables(name, formulation, case, speed_band_rpm)
    fn = solve_modal if formulation == 'drivable' else solve
    best_wall, best_cpu = float('inf'), float('inf')
    sol = None
    for _ in range(repeats):
        c0 = time.process_time()
        t0 = time.perf_counter()
        sol = fn(tables, grid, window)
        best_wall = min(best_wall, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    assert sol is not None
    out: dict[str, Any] = {'route': name, 'formulation': formulation, 'case': case,
                           'speed_band_rpm': problem.speed_band_rpm,
                           'n_steps': problem.n_steps, 'tables_s': t_tab,
                           'solve_wall_s': best_wall, 'solve_cpu_s': best_cpu,
                           'stats': sol.stats, 'value0': float(sol.value[0].min())}
    if profile:
        pr = cProfile.Profile()
        pr.enable()
        fn(tables, grid, window)
        pr.disable()
        ps = pstats.Stats(pr)
        rows = []
        for (file, _line, func), (_cc, ncalls, tt, ct, _callers) in ps.stats.items():  # type: ignore[attr-defined]
            if func in WATCH and ('dp_core' in file or 'dp_modal' in file or 'dp_kernel' in file):
                if func == '__init__' and ct < 0.01:
                    continue
                rows.append((ct, tt, ncalls, f'{Path(file).stem}.{func}'))
        rows.sort(reverse=True)
        out['profile'] = [{'function': f, 'calls': n, 'tottime_s': tt, 'cumtime_s': ct}
                          for ct, tt, n, f in rows]
        top = sorted(((tt, ct, n, f'{Path(file).stem}:{func}')
                      for (file, _l, func), (_cc, n, tt, ct, _c) in ps.stats.items()),  # type: ignore[attr-defined]
                     reverse=True)[:12]
        out['top_tottime'] = [{'function': f, 'calls': n, 'tottime_s': tt, 'cumtime_s': ct}
                              for tt, ct, n, f in top]
    return out


def phases(route_csv: str, formulation: str, case: int) -> dict[str, float]:
    """Where the wall time of one ``hev-dp`` process goes, measured inside it: the imports,
    numba's import and cache load (inside the solve), the feasibility pre-scan and the set-up
    before the solve, the solve (tables and DP), the forward pass with the decoding, the
    output; run in a fresh process by ``--phases``."""
    t0 = time.perf_counter()
    from hev_dp_planner import cli
    from hev_dp_planner.solver import dp_kernel
    from hev_dp_planner.plan import planning
    t_import = time.perf_counter() - t0
    marks: dict[str, float] = {}

    def timed(name: str, fn: Any) -> Any:
        def wrapper(*a: Any, **k: Any) -> Any:
            marks[name + '_start'] = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                marks[name + '_end'] = time.perf_counter()
        return wrapper
    planning.plan_route = timed('plan', planning.plan_route)  # type: ignore[assignment]
    cli.plan_route = planning.plan_route  # type: ignore[attr-defined]
    for name in ('solve', 'solve_modal'):
        setattr(planning, name, timed('solve', getattr(planning, name)))
    for name in ('forward', 'forward_modal'):
        setattr(planning, name, timed('forward', getattr(planning, name)))
    t1 = time.perf_counter()
    rc = cli.main(['--cycle', route_csv, '--case', str(case), '--formulation', formulation,
                   '--quiet', '--json', os.devnull])
    t_end = time.perf_counter()
    assert rc == 0
    m = marks
    return {'wall_s': t_end - t0, 'imports_s': t_import,
            'before_plan_s': m['plan_start'] - t1,
            'plan_to_solve_s': m['solve_start'] - m['plan_start'],
            'solve_s': m['solve_end'] - m['solve_start'],
            'numba_load_s': dp_kernel.jit_seconds(),
            'forward_and_decode_s': m['plan_end'] - m['solve_end'],
            'forward_s': m['forward_end'] - m['forward_start'],
            'output_s': t_end - m['plan_end'], 'kernel': float(dp_kernel.enabled())}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or '').split('\n')[0])
    ap.add_argument('--routes', nargs='+', default=['udds', 'synthetic-1800'])
    ap.add_argument('--formulations', nargs='+', default=['paper', 'drivable'],
                    choices=['paper', 'drivable'])
    ap.add_argument('--cases', type=int, nargs='+', default=[2, 4])
    ap.add_argument('--kernel', choices=['auto', 'numpy', 'numba'], default=None)
    ap.add_argument('--no-profile', action='store_true')
    ap.add_argument('--speed-band-rpm', type=float, default=None,
                    help='drivable: the engine-speed bands (default plan_route\'s, 0: the '
                         'mode-only state)')
    ap.add_argument('--repeats', type=int, default=3,
                    help='timed solves per problem (the best is printed)')
    ap.add_argument('--phases', action='store_true',
                    help='the phases of whole hev-dp processes instead (fresh processes)')
    ap.add_argument('--phases-one', nargs=3, metavar=('CSV', 'FORMULATION', 'CASE'),
                    help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.kernel is not None:
        os.environ['HEV_DP_KERNEL'] = args.kernel
    if args.phases_one:
        csv, form, case = args.phases_one
        print(json.dumps(phases(csv, form, int(case))))
        return 0
    if args.phases:
        import subprocess
        import dp_speed_routes as sr
        print(f'hev-dp phases (s); kernel {args.kernel or os.environ.get("HEV_DP_KERNEL", "auto")};'
              f' load average {os.getloadavg()[0]:.1f}')
        for name in args.routes:
            csv = sr.route_csv(name, ROOT / 'out' / 'profile_dp_backward')
            for case in args.cases:
                for form in args.formulations:
                    res = subprocess.run([sys.executable, __file__, '--phases-one', csv, form,
                                          str(case)], capture_output=True, text=True,
                                         check=True)
                    r = json.loads(res.stdout.strip().splitlines()[-1])
                    print(f'  {name:15s} {form:8s} case {case}: ' + ', '.join(
                        f'{k[:-2] if k.endswith("_s") else k} {v:.2f}' for k, v in r.items()))
        return 0
    try:
        from hev_dp_planner.solver import dp_kernel
        kern = dp_kernel.backend()
    except ImportError:
        kern = 'numpy (no dp_kernel module)'
    print(f'kernel: {kern}; load average {os.getloadavg()[0]:.1f}')
    for name in args.routes:
        for case in args.cases:
            for form in args.formulations:
                r = profile_one(name, form, case, not args.no_profile, args.speed_band_rpm,
                                args.repeats)
                st = r['stats']
                print(f'\n{name} {form} case {case} (bands {r["speed_band_rpm"]:g} rpm): '
                      f'{r["n_steps"]} steps; tables built in '
                      f'{r["tables_s"]:.2f} s (not counted); solve {r["solve_wall_s"]:.3f} s '
                      f'wall, {r["solve_cpu_s"]:.3f} s CPU (best of {args.repeats}); '
                      f'{st.get("groups_per_step", 0):.2f} groups, '
                      f'{st.get("hulls_per_step", 0):.2f} hulls per step, '
                      f'{st.get("hull_points_per_hull", 0):.0f} points per hull; '
                      f'min V0 {r["value0"]:.9f}')
                for row in r.get('profile', []):
                    print(f'    {row["function"]:34s} {row["calls"]:7d} calls  '
                          f'own {row["tottime_s"]:6.3f} s  cum {row["cumtime_s"]:6.3f} s')
                if 'top_tottime' in r:
                    print('    top own time: ' + '; '.join(
                        f'{t["function"]} {t["tottime_s"]:.3f}' for t in r['top_tottime'][:8]))
    return 0


if __name__ == '__main__':
    sys.exit(main())
