#!/usr/bin/env python3
"""Benchmark: NEDC through the node graph in lockstep (plant, planner, recorder processes).

    python benchmarks/bench_graph.py [--route nedc] [--case 2] [--out out/bench_graph]

Prints the wall time and real-time factor of the route (DP solve time reported separately),
messages per second through the recorder, misses and rejections, and where the plant's time
went (integration, publication, waiting for commands). Target: at least 100x real time.
Run it after `. scripts/env.sh` on a built workspace.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'launch_scripts'))
from run_graph import run_graph  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--route', default='nedc')
    p.add_argument('--case', type=int, default=2)
    p.add_argument('--out', type=Path, default=Path('out/bench_graph'))
    p.add_argument('--domain-id', type=int, default=57)
    args = p.parse_args(argv)
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    print(f'bench_graph: {args.route}, case {args.case}, lockstep, 10 Hz state ...', flush=True)
    r = run_graph(route=args.route, case=args.case, pacing='lockstep', out=args.out,
                  namespace='/bench', overwrite=True, env=env, quiet=True)
    s = r.summary
    plant, plan, bag = s.get('plant', {}), s.get('plan', {}), s.get('bag', {})
    route_s = plant.get('route_s', 0.0)
    wall = plant.get('wall_s', float('nan'))
    rtf = plant.get('real_time_factor', 0.0)
    n_msgs = sum(bag.get('counts', {}).values())
    timing = plant.get('timing_s', {})
    waiting = wall - sum(timing.values()) if timing else float('nan')
    published = sum(plant.get('published', {}).values())
    recorded = {k.rsplit('/', 1)[-1]: v for k, v in bag.get('counts', {}).items()}
    lost = {k: plant['published'][k] - recorded.get(k, 0) for k in plant.get('published', {})}
    print(f'  route                 {route_s:.0f} s simulated ({route_s:.0f} control steps)')
    print(f'  DP solve (planner)    {plan.get("solve_seconds", float("nan")):.2f} s (before the run)')
    print(f'  run wall time         {wall:.2f} s  ->  {rtf:.1f}x real time '
          f'(target 100x: {"PASS" if rtf >= 100 else "FAIL"})')
    print(f'  plant time            integrate {timing.get("integrate_s", 0):.2f} s, '
          f'publish {timing.get("publish_s", 0):.2f} s, wait for commands {waiting:.2f} s')
    print(f'  messages              {published} published by the plant, {n_msgs} recorded in '
          f'all ({n_msgs / max(wall, 1e-9):.0f} msg/s); lost per plant topic {lost}')
    print(f'  misses / rejections   {plant.get("missed_commands")} / '
          f'{plant.get("rejected_commands")}')
    print(f'  fuel / SoC            plant {plant.get("fuel_g", 0):.2f} g, {plant.get("soc", 0):.4f}; '
          f'DP {plan.get("fuel_g", 0):.2f} g, {plan.get("soc_final", 0):.4f}')
    out = args.out / 'bench_graph.json'
    out.write_text(json.dumps({'summary': s, 'real_time_factor': rtf,
                               'messages_per_s': n_msgs / max(wall, 1e-9)}, indent=2) + '\n')
    print(f'  written {out}')
    return 0 if r.completed else 1


if __name__ == '__main__':
    sys.exit(main())
