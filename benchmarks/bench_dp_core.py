"""Benchmark of the DP core on synthetic stage tables of realistic size.

Synthetic HEV-like tables (no vehicle model): per step 1 "EV" control, 150 "parallel" and
16 849 "power-split" controls (n_u = 17 000), SoC change in about [-0.003, 0.003] per step,
costs convex in the engine power plus noise, about 8 % of the controls +inf. N = 1181
steps (the paper's route length at 1 s), grids of n_x = 99 (dx = 0.01) and 10 (dx = 0.1)
over SoC 0.01..0.99, terminal window |SoC(N) - 0.6| <= 0.005.

Prints the fast solver's time (sequential: tables + solver; and with the prefetch thread),
the reference solver's time on a reduced problem with the speed-up and the agreement on
that same reduced problem, the closed-loop look-up time and the peak memory.

Usage::

    . scripts/env.sh
    PYTHONPATH=src/hev_dp_planner python benchmarks/bench_dp_core.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
import tracemalloc
from collections.abc import Callable

import numpy as np

from hev_dp_planner.solver.dp_core import DPGrid, StageTable, TerminalWindow, forward, lookup, solve
from hev_dp_planner.solver.dp_reference import reference_solve


class SyntheticHEVStages:
    """Lazy provider of HEV-like stage tables (deterministic per step, any order)."""

    def __init__(self, n_steps: int, n_u: int = 17_000, seed: int = 1,
                 n_parallel: int = 150) -> None:
        self.n_steps = n_steps
        self.n_u = n_u
        self.seed = seed
        self.n_parallel = min(n_parallel, max(n_u - 1, 0))
        t = np.arange(n_steps)
        # A demand profile: accelerations, cruising, braking (battery charge by regeneration).
        self.demand = 0.45 + 0.35 * np.sin(2 * np.pi * t / 173.0) * np.cos(2 * np.pi * t / 61.0)
        self.build_seconds = 0.0
        self.calls = 0

    def stage(self, k: int) -> StageTable:
        t0 = time.perf_counter()
        self.calls += 1
        rng = np.random.default_rng((self.seed, k))
        n_u = self.n_u
        d = self.demand[k]
        pe = rng.uniform(0.0, 1.0, n_u)  # engine power share of each control
        eff = rng.uniform(0.0, 0.25, n_u)  # operating-point inefficiency
        fuel = 0.3 + 2.2 * pe + 0.8 * pe ** 2 + eff * (0.5 + pe)
        dx = 0.003 * np.clip(pe - d - 0.6 * eff * pe, -1.0, 1.0)
        fuel[0] = 0.0  # EV: no fuel, discharge by the demand
        dx[0] = -0.003 * d
        par = slice(1, 1 + self.n_parallel)  # parallel: a 1-D family, exactly convex
        grid_pe = np.linspace(0.0, 1.0, self.n_parallel)
        fuel[par] = 0.25 + 2.0 * grid_pe + 0.9 * grid_pe ** 2
        dx[par] = 0.003 * np.clip(grid_pe - d, -1.0, 1.0)
        cost = fuel + 0.4 * rng.exponential(0.02, n_u)
        cost[rng.random(n_u) < 0.08] = np.inf
        if d > 0.7:
            cost[0] = np.inf  # EV cannot meet a high demand
        self.build_seconds += time.perf_counter() - t0
        return StageTable(cost, dx)


def _progress(label: str) -> Callable[[int, int], None]:
    last = [0.0]

    def cb(done: int, total: int) -> None:
        now = time.perf_counter()
        if done == total or now - last[0] > 1.0:
            last[0] = now
            print(f'\r  {label}: step {done}/{total}', end='' if done < total else '\n',
                  file=sys.stderr, flush=True)
    return cb


def bench_fast(n_x: int, dx: float, n_steps: int, n_u: int, prefetch: bool,
               closed_loop: bool = True) -> dict[str, float]:
    grid = DPGrid(0.01, 0.99, dx)
    if grid.n != n_x:
        raise SystemExit(f'grid has {grid.n} points, expected {n_x}')
    term = TerminalWindow.around(0.6, 0.005)
    stages = SyntheticHEVStages(n_steps, n_u)
    sol = solve(stages, grid, term, progress=_progress(f'fast n_x={n_x} prefetch={prefetch}'),
                prefetch=prefetch)
    if not sol.feasible:
        raise SystemExit(f'benchmark problem infeasible: {sol.message}')
    out = {'solve_s': sol.solve_seconds, 'tables_s': stages.build_seconds,
           'calls': float(stages.calls), **{f'stat_{k}': v for k, v in sol.stats.items()}}
    if closed_loop:
        tables = [stages.stage(k) for k in (0, n_steps // 2)]
        t0 = time.perf_counter()
        reps = 50
        for r in range(reps):
            lookup(sol, tables[r % 2], 0 if r % 2 == 0 else n_steps // 2, 0.6037)
        out['lookup_ms'] = 1e3 * (time.perf_counter() - t0) / reps
        stages2 = SyntheticHEVStages(n_steps, n_u)
        t0 = time.perf_counter()
        traj = forward(sol, stages2, grid, term, 0.6)
        out['forward_s'] = time.perf_counter() - t0 - stages2.build_seconds
        out['V0'] = sol.value_at(0, 0.6)
        out['realised'] = traj.total_cost
        out['in_window'] = float(traj.in_window)
        out['x_N'] = float(traj.x[-1])
    return out


def bench_reduced(n_x: int, dx: float, n_steps: int, n_u: int) -> dict[str, float]:
    """Reference and fast solver on the same reduced problem (the route's last steps)."""
    grid = DPGrid(0.01, 0.99, dx)
    term = TerminalWindow.around(0.6, 0.005)
    full = SyntheticHEVStages(1181, n_u)
    tables = [full.stage(k) for k in range(1181 - n_steps, 1181)]
    t0 = time.perf_counter()
    fast = solve(tables, grid, term)
    t_fast = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = reference_solve(tables, grid, term, progress=_progress(f'reference n_x={n_x}'))
    t_ref = time.perf_counter() - t0
    fin = np.isfinite(ref.value)
    same_fin = bool((np.isfinite(fast.value) == fin).all())
    rel = 0.0
    if fin.any():
        diff = np.abs(fast.value[fin] - ref.value[fin])
        rel = float(np.max(diff / np.maximum(1.0, np.abs(ref.value[fin]))))
    return {'fast_s': t_fast, 'ref_s': t_ref, 'speedup': t_ref / t_fast,
            'same_feasible_set': float(same_fin), 'max_rel_value_diff': rel,
            'policy_identical_share': float(np.mean(fast.policy == ref.policy)),
            'ref_us_per_eval': 1e6 * t_ref / (n_steps * grid.n * n_u),
            'feasible': float(fast.feasible)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or '').split('\n')[0])
    ap.add_argument('--quick', action='store_true', help='N = 200 instead of 1181')
    ap.add_argument('--n-u', type=int, default=17_000, help='controls per step')
    args = ap.parse_args(argv)
    n_steps = 200 if args.quick else 1181
    print(f'machine: {os.cpu_count()} cores, numpy {np.__version__}')
    solver_s: dict[int, float] = {}
    for n_x, dx in ((99, 0.01), (10, 0.1)):
        print(f'== fast solver: N={n_steps}, n_x={n_x} (dx={dx}), n_u={args.n_u}', flush=True)
        seq = bench_fast(n_x, dx, n_steps, args.n_u, prefetch=False, closed_loop=False)
        par = bench_fast(n_x, dx, n_steps, args.n_u, prefetch=True)
        solver_s[n_x] = seq['solve_s'] - seq['tables_s']
        print(f'  sequential: solve {seq["solve_s"]:.2f} s = tables {seq["tables_s"]:.2f} s + '
              f'solver {seq["solve_s"] - seq["tables_s"]:.2f} s; stage(k) calls '
              f'{int(seq["calls"])}')
        print(f'  prefetch thread: solve {par["solve_s"]:.2f} s (tables built in the thread)')
        print(f'  lookup {par["lookup_ms"]:.2f} ms per call (n_u={args.n_u}); forward '
              f'{par["forward_s"]:.2f} s without table building; V0(0.6) = {par["V0"]:.4f}, '
              f'realised {par["realised"]:.4f}, x_N = {par["x_N"]:.5f}, in window: '
              f'{bool(par["in_window"])}')
        print('  fast-path stats: ' + ', '.join(
            f'{k[5:]}={v:.1f}' for k, v in par.items() if k.startswith('stat_')))
    for n_x, dx, red_steps, red_u in ((99, 0.01, 10, 2000), (10, 0.1, 40, 4000)):
        print(f'== reduced problem (last {red_steps} steps of the route), n_x={n_x}, '
              f'n_u={red_u}', flush=True)
        r = bench_reduced(n_x, dx, red_steps, red_u)
        full_min = r['ref_us_per_eval'] * 1e-6 * n_steps * n_x * args.n_u / 60.0
        print(f'  reference {r["ref_s"]:.2f} s, fast {r["fast_s"]:.4f} s on the same problem: '
              f'speed-up {r["speedup"]:.0f}x; feasible: {bool(r["feasible"])}, same feasible '
              f'set: {bool(r["same_feasible_set"])}, max rel. value diff '
              f'{r["max_rel_value_diff"]:.1e}, identical policy '
              f'{100 * r["policy_identical_share"]:.1f} %')
        print(f'  reference {r["ref_us_per_eval"]:.2f} us per (step, state, control): the full '
              f'problem (N={n_steps}, n_u={args.n_u}) would take about {full_min:.0f} min, '
              f'{60.0 * full_min / solver_s[n_x]:.0f}x the fast solver (extrapolated)')
    print('== peak memory (n_x=99, separate run under tracemalloc)', flush=True)
    tracemalloc.start()
    bench_fast(99, 0.01, n_steps, args.n_u, prefetch=True, closed_loop=False)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(f'  peak traced allocation {peak / 2**20:.1f} MiB; max RSS of the process '
          f'{rss:.0f} MiB')
    return 0


if __name__ == '__main__':
    sys.exit(main())
