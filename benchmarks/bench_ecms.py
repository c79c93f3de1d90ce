#!/usr/bin/env python3
"""Benchmark: the adaptive ECMS against the DP, in closed loop with the plant (issue 16).

    python benchmarks/bench_ecms.py [--routes nedc,japan_10_15,udds,hwfet] [--case 2]
                                    [--out out/bench_ecms]

For every route (``udds`` and ``hwfet`` from the shared data folder, HEV_SHARED_DATA or
../shared/data beside the repository, as ``bench_closed_loop.py`` reads them), in one
process without ROS (:func:`hev_dp_planner.control.closed_loop.run_closed_loop`, the graph's
lockstep loop), from SoC 0.6:

- the DP (drivable formulation, exact model) and its closed loop: the reference;
- the adaptive ECMS with the default gains (:data:`hev_dp_planner.control.ecms_core.DEFAULT_ECMS`):
  the plant's fuel-equivalent cost (fuel plus Gamma_e times the battery energy drawn)
  against the DP's closed loop (expected: within 3-8 %), the final SoC, engine starts per
  km, the range of s, and the per-step compute time of the ECMS core (the command for a
  state, table included; target: under 5 ms at the case 2 grid), split into the steps that
  build their stage table (a pair of route speeds not met before) and the others;
- the ECMS with hindsight: the constant s found by bisection so that the closed loop ends in
  the terminal window (:func:`hev_dp_planner.control.ecms_core.hindsight_equivalence`), its cost,
  final SoC and starts.

Writes ``OUT/bench_ecms.json``; prints the machine's load average (2 shared cores here).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'benchmarks'))
from shared_data import route_arg  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--routes', default='nedc,japan_10_15,udds,hwfet')
    p.add_argument('--case', type=int, default=2)
    p.add_argument('--hindsight-iterations', type=int, default=14)
    p.add_argument('--out', type=Path, default=Path('out/bench_ecms'))
    args = p.parse_args(argv)

    from hev_dp_planner.control.closed_loop import run_closed_loop
    from hev_dp_planner.control.ecms_core import (DEFAULT_ECMS, TimedCore, hindsight_equivalence,
                                          make_ecms_core)
    from hev_dp_planner.plan.planning import plan_route
    from hev_sim_node.model.cycles import get_cycle
    from hev_sim_node.model.params import load_vehicle_params

    params = load_vehicle_params(None)
    args.out.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict[str, object]] = {}
    print(f'bench_ecms: case {args.case}, defaults {DEFAULT_ECMS}; load average '
          f'{os.getloadavg()[0]:.1f}', flush=True)
    for name in [r.strip() for r in args.routes.split(',') if r.strip()]:
        cycle = get_cycle(route_arg(name), dt_s=1.0)
        km = cycle.distance_m / 1000.0
        plan = plan_route(params, cycle, args.case, 'exact', formulation='drivable')
        dp = run_closed_loop(plan)
        # the ECMS on tables of its own (a fresh problem: no table of the DP's is reused)
        core = make_ecms_core(params, cycle, args.case, DEFAULT_ECMS, soc0=0.6)
        policy = core.plan
        timed = TimedCore(core)
        built_before: list[int] = []

        class _Count:
            """Which steps built their table (the policy's counter before each command)."""

            def command(self, state):
                built_before.append(policy.tables_built)
                return timed.command(state)

            def __getattr__(self, attr):
                return getattr(core, attr)
        ecms = run_closed_loop(policy, soc0=0.6, planner=_Count())   # type: ignore[arg-type]
        sec = np.asarray(timed.seconds) * 1e3
        built = np.diff(np.append(built_before, policy.tables_built)) > 0
        s_hist = np.array([policy.s_history[k] for k in sorted(policy.s_history)])
        t0 = time.perf_counter()
        hind = hindsight_equivalence(core.plan.problem, 0.6,
                                     max_iterations=args.hindsight_iterations)
        hind_s = time.perf_counter() - t0
        h = hind.result
        row = {
            'distance_km': km,
            'dp_plan_cost_g': plan.total_cost_g,
            'dp_cost_g': dp.equivalent_cost_g, 'dp_fuel_g': dp.fuel_g,
            'dp_soc_final': dp.soc_final, 'dp_starts_per_km': dp.engine_starts / km,
            'ecms_cost_g': ecms.equivalent_cost_g, 'ecms_fuel_g': ecms.fuel_g,
            'ecms_gap_pct': 100.0 * (ecms.equivalent_cost_g / dp.equivalent_cost_g - 1.0),
            'ecms_soc_final': ecms.soc_final, 'ecms_starts_per_km': ecms.engine_starts / km,
            'ecms_switches_per_km': ecms.mode_switches / km,
            'ecms_deficit_steps': ecms.deficit_steps, 'dp_deficit_steps': dp.deficit_steps,
            'ecms_s_min': float(s_hist.min()), 'ecms_s_max': float(s_hist.max()),
            'step_ms_mean': float(sec.mean()), 'step_ms_median': float(np.median(sec)),
            'step_ms_p99': float(np.percentile(sec, 99)), 'step_ms_max': float(sec.max()),
            'steps_building_a_table': int(built.sum()), 'n_steps': int(sec.size),
            'step_ms_mean_with_table': float(sec[built].mean()) if built.any() else 0.0,
            'step_ms_mean_without_table': float(sec[~built].mean()) if (~built).any() else 0.0,
            'hindsight_s_g_per_kj': hind.s_g_per_kj, 'hindsight_cost_g': h.equivalent_cost_g,
            'hindsight_gap_pct': 100.0 * (h.equivalent_cost_g / dp.equivalent_cost_g - 1.0),
            'hindsight_soc_final': h.soc_final, 'hindsight_in_window': hind.in_window,
            'hindsight_starts_per_km': h.engine_starts / km,
            'hindsight_iterations': hind.iterations, 'hindsight_seconds': hind_s,
            'hindsight_trials': [list(t) for t in hind.trials],
        }
        results[name] = row
        print(f'\n{name} ({km:.2f} km, {row["n_steps"]} steps):')
        print(f'  DP closed loop      {dp.equivalent_cost_g:8.2f} g   SoC {dp.soc_final:.4f}   '
              f'starts/km {row["dp_starts_per_km"]:.2f}   '
              f'(plan {plan.total_cost_g:.2f} g)')
        print(f'  ECMS adaptive       {ecms.equivalent_cost_g:8.2f} g   SoC '
              f'{ecms.soc_final:.4f}   starts/km {row["ecms_starts_per_km"]:.2f}   '
              f'gap {row["ecms_gap_pct"]:+.1f} % '
              f'(expected +3..+8 %); s {row["ecms_s_min"]:.4f}..{row["ecms_s_max"]:.4f} g/kJ')
        print(f'  ECMS hindsight s={hind.s_g_per_kj:.5f} {h.equivalent_cost_g:8.2f} g   SoC '
              f'{h.soc_final:.4f}{"" if hind.in_window else " (window NOT met)"}   starts/km '
              f'{row["hindsight_starts_per_km"]:.2f}   gap {row["hindsight_gap_pct"]:+.1f} %  '
              f'({hind.iterations} closed loops, {hind_s:.0f} s)')
        print(f'  per step            mean {row["step_ms_mean"]:.2f} ms, median '
              f'{row["step_ms_median"]:.2f}, p99 {row["step_ms_p99"]:.1f}, max '
              f'{row["step_ms_max"]:.1f} (target < 5 ms); {row["steps_building_a_table"]} steps '
              f'built their table: {row["step_ms_mean_with_table"]:.1f} ms each, the others '
              f'{row["step_ms_mean_without_table"]:.2f} ms', flush=True)
        print(f'  speed deficit steps (> 2 km/h below the route): DP {dp.deficit_steps}, ECMS '
              f'{ecms.deficit_steps}; load average {os.getloadavg()[0]:.1f}', flush=True)
    (args.out / 'bench_ecms.json').write_text(json.dumps(results, indent=2) + '\n')
    print(f'\nbench_ecms: wrote {args.out / "bench_ecms.json"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
