"""The compiled kernel against the numpy path in one run (issue 11): every configuration
in fresh processes, the two paths interleaved (numpy, numba, numpy, numba, ...) so that
both see the same machine load; ``plan_route`` figures (``bench_dp_cases.py --one``) and
the whole ``hev-dp`` process's wall time. The median of ``--repeat`` runs is printed.

Usage::

    . scripts/env.sh
    python benchmarks/dp_kernel_ab.py [--routes udds synthetic-1800] [--cases 2 4]
        [--formulations paper drivable] [--repeat 2] [--no-cli]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'benchmarks'))

import dp_speed_routes as sr  # noqa: E402


def _with(backend: str, fn: Any, *args: Any) -> dict[str, Any]:
    before = os.environ.get('HEV_DP_KERNEL')
    os.environ['HEV_DP_KERNEL'] = backend
    try:
        return dict(fn(*args))
    finally:
        if before is None:
            del os.environ['HEV_DP_KERNEL']
        else:
            os.environ['HEV_DP_KERNEL'] = before


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or '').split('\n')[0])
    ap.add_argument('--routes', nargs='+', default=['udds', 'synthetic-1800'])
    ap.add_argument('--formulations', nargs='+', default=['paper', 'drivable'])
    ap.add_argument('--cases', type=int, nargs='+', default=[2, 4])
    ap.add_argument('--repeat', type=int, default=2)
    ap.add_argument('--no-cli', action='store_true')
    ap.add_argument('--out', type=Path, default=ROOT / 'out' / 'dp_kernel_ab.json')
    args = ap.parse_args(argv)
    if hasattr(sys.stdout, 'reconfigure'):
        sys.stdout.reconfigure(line_buffering=True)
    folder = args.out.parent / 'dp_kernel_ab'
    print(f'load average at the start {os.getloadavg()[0]:.1f}')
    print(f'{"route":15s} {"form.":8s} case | {"numpy: solve":>12s} {"solver":>6s} {"fwd":>5s} '
          f'{"RSS":>5s} {"hev-dp":>6s} | {"numba: solve":>12s} {"solver":>6s} {"fwd":>5s} '
          f'{"RSS":>5s} {"hev-dp":>6s} | same cost')
    rows = []
    for name in args.routes:
        for case in args.cases:
            for form in args.formulations:
                runs: dict[str, list[dict[str, Any]]] = {'numpy': [], 'numba': []}
                clis: dict[str, list[dict[str, Any]]] = {'numpy': [], 'numba': []}
                for _ in range(args.repeat):
                    for b in ('numpy', 'numba'):
                        runs[b].append(_with(b, sr.subprocess_one, name, form, case))
                        if not args.no_cli:
                            clis[b].append(_with(b, sr.cli_wall, name, form, case, folder))

                def med(b: str, key: str, src: dict[str, list[dict[str, Any]]] = runs
                        ) -> float:
                    return float(statistics.median(r[key] for r in src[b])) if src[b] else \
                        float('nan')
                same = len({r['total_cost_g'] for b in runs for r in runs[b]}) == 1
                row = {'route': name, 'formulation': form, 'case': case, 'same_cost': same}
                line = f'{name:15s} {form:8s} {case:4d} |'
                for b in ('numpy', 'numba'):
                    row[b] = {k: med(b, k) for k in ('solve_s', 'solver_s', 'tables_s',
                                                      'forward_s', 'plan_wall_s')}
                    row[b]['rss_mib'] = med(b, 'max_rss_mib') + med(b, 'worker_max_rss_mib')
                    row[b]['hev_dp_wall_s'] = med(b, 'wall_s', clis)
                    row[b]['hev_dp_cpu_s'] = med(b, 'cpu_s', clis)
                    r = row[b]
                    line += (f' {r["solve_s"]:12.2f} {r["solver_s"]:6.2f} {r["forward_s"]:5.2f} '
                             f'{r["rss_mib"]:5.0f} {r["hev_dp_wall_s"]:6.2f} |')
                print(line + f' {same}')
                rows.append(row)
    print(f'load average at the end {os.getloadavg()[0]:.1f}; solve = plan_route\'s '
          'solve_seconds (tables in the main process + the DP, numba\'s import and cache load '
          'included), solver = solve minus tables, fwd = forward pass, RSS = peak MiB of the '
          'process + its table worker, hev-dp = wall time of the whole process (median of '
          f'{args.repeat})')
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({'rows': rows, 'load_end': os.getloadavg()}, indent=2) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
