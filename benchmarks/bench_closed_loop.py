#!/usr/bin/env python3
"""Benchmark: does the plant do what the DP plans? Both formulations, both planner models.

    python benchmarks/bench_closed_loop.py [--routes nedc,japan_10_15,udds,hwfet] [--case 2]
                                           [--graph] [--breakdown] [--out out/bench_closed_loop]

For every route, formulation ('paper': problem 38-39 as printed; 'drivable': SoC and the
previous mode as state with switch costs, engine drag, brake blending) and planner model
(exact, baseline), and the drivable formulation without its engine-speed state
('drivable-mode', the mode alone): the DP's plan, then the plant following the planner in
lockstep. By
default the closed loop runs in one process (hev_dp_planner.control.closed_loop, the graph's
lockstep loop without ROS, which gives the graph's fuel and SoC to the last digit); ``--graph`` runs
the drivable closed loops through the three ROS processes as well and prints both.

Per route it prints: the plan's total cost (33) and the plant's fuel-equivalent cost (fuel
plus Gamma_e times the electrochemical energy drawn) with the gap (target: within 2 %); the
plant's final SoC against the terminal window; engine starts and mode switches per km, plan
and plant; exact against baseline in closed loop (expected: exact at most baseline); and the
drivable formulation's solve time against the paper's (target: at most 3x on NEDC case 2).
``udds`` and ``hwfet`` are read from the shared data folder (HEV_SHARED_DATA, else
../shared/data beside the repository). Writes ``OUT/bench_closed_loop.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'benchmarks'))
from shared_data import route_arg  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--routes', default='nedc,japan_10_15,udds,hwfet')
    p.add_argument('--case', type=int, default=2)
    p.add_argument('--graph', action='store_true', help='also run the drivable loops in ROS')
    p.add_argument('--breakdown', action='store_true',
                   help="per route, where the drivable exact plan's closed loop leaves it: "
                        "each kind of step's plant cost and SoC against the DP's tables")
    p.add_argument('--speed-band-rpm', type=float, default=None,
                   help='the drivable DP\'s engine-speed bands, rpm (default: the planner\'s, '
                   '200); the mode-only state (0) is run beside it as "drivable-mode/exact"')
    p.add_argument('--domain-id', type=int, default=58,
                   help='the first of the ROS domains the graph runs use (one each)')
    p.add_argument('--out', type=Path, default=Path('out/bench_closed_loop'))
    args = p.parse_args(argv)

    from hev_dp_planner.control.closed_loop import run_closed_loop
    from hev_dp_planner.control.gap_breakdown import gap_breakdown
    from hev_dp_planner.plan.planning import plan_route
    from hev_sim_node.model.battery import Battery
    from hev_sim_node.model.cycles import get_cycle
    from hev_sim_node.model.params import load_vehicle_params

    params = load_vehicle_params(None)
    battery = Battery(params.battery, params.resolve('.'))
    gamma = params.cost.gamma_e_g_per_kj * 1e-3
    args.out.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict[str, dict[str, float]]] = {}
    ok_all = True
    graph_runs = 0
    for name in [r.strip() for r in args.routes.split(',') if r.strip()]:
        cycle = get_cycle(route_arg(name), dt_s=1.0)
        km = cycle.distance_m / 1000.0
        rows: dict[str, dict[str, float]] = {}
        for formulation, model in (('paper', 'exact'), ('paper', 'baseline'),
                                   ('drivable', 'exact'), ('drivable', 'baseline'),
                                   ('drivable-mode', 'exact')):
            t0 = time.perf_counter()
            band = 0.0 if formulation == 'drivable-mode' else args.speed_band_rpm
            plan = plan_route(params, cycle, args.case, model,
                              formulation='paper' if formulation == 'paper' else 'drivable',
                              speed_band_rpm=None if formulation == 'paper' else band)
            t_plan = time.perf_counter() - t0
            cl = run_closed_loop(plan)
            row = {
                'plan_cost_g': plan.total_cost_g, 'plan_fuel_g': plan.total_fuel_g,
                'plan_soc_final': float(plan.soc[-1]), 'solve_s': plan.solve_seconds,
                'plan_wall_s': t_plan, 'plan_starts_per_km': plan.engine_starts / km,
                'plan_switches_per_km': plan.mode_switches / km,
                'plant_fuel_g': cl.fuel_g, 'plant_equivalent_g': cl.equivalent_cost_g,
                'plant_soc_final': cl.soc_final,
                'plant_starts_per_km': cl.engine_starts / km,
                'plant_switches_per_km': cl.mode_switches / km,
                'missed_commands': cl.missed_commands, 'drive_wall_s': cl.drive_seconds}
            row['gap_pct'] = 100.0 * (cl.equivalent_cost_g / plan.total_cost_g - 1.0)
            row['in_window'] = abs(cl.soc_final - float(plan.soc[0])) <= 0.005 + 1e-9
            if args.graph and formulation == 'drivable':
                # a ROS domain of each run's own: nothing left of an earlier run answers
                graph_runs += 1
                row.update(_graph_row(name, route_arg(name), args, model, plan, battery,
                                      gamma, args.domain_id + graph_runs))
            rows[f'{formulation}/{model}'] = row
            if args.breakdown and formulation == 'drivable' and model == 'exact':
                print(f'\n{name}, drivable exact: where the closed loop leaves the plan')
                print(gap_breakdown(plan).table() + '\n', flush=True)
            print(f'  {name:12s} {formulation:8s} {model:8s} plan {plan.total_cost_g:7.2f} g'
                  f' -> plant {cl.equivalent_cost_g:7.2f} g ({row["gap_pct"]:+5.1f} %), '
                  f'SoC {cl.soc_final:.4f}, solve {plan.solve_seconds:.2f} s', flush=True)
        results[name] = rows
        ok_all &= _print_table(name, rows)
    out = args.out / 'bench_closed_loop.json'
    out.write_text(json.dumps(results, indent=2, default=float) + '\n')
    print(f'written {out}')
    return 0 if ok_all else 1


def _graph_row(name: str, route: str, args: argparse.Namespace, model: str, plan,
               battery, gamma: float, domain_id: int) -> dict[str, float]:
    from hev_bringup.graph import run_graph
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    r = run_graph(route=route, case=args.case, model=model, out=args.out / f'{name}_{model}',
                  namespace='/bench', overwrite=True, env=env, quiet=True,
                  formulation='drivable')
    plant = r.summary.get('plant', {})
    soc0, soc_n = float(plan.soc[0]), float(plant.get('soc', float('nan')))
    eq = plant.get('fuel_g', float('nan')) + gamma * battery.electric_energy_j([soc0, soc_n])
    return {'graph_fuel_g': plant.get('fuel_g', float('nan')), 'graph_soc_final': soc_n,
            'graph_equivalent_g': eq, 'graph_missed': plant.get('missed_commands', -1),
            'graph_real_time_factor': plant.get('real_time_factor', 0.0)}


def _print_table(name: str, rows: dict[str, dict[str, float]]) -> bool:
    """The route's table; True when every target of the drivable formulation is met."""
    cols = ['paper/exact', 'paper/baseline', 'drivable/exact', 'drivable/baseline',
            'drivable-mode/exact']
    print(f'\n{name}: {" | ".join(f"{c:>18s}" for c in cols)}')

    def line(label: str, fmt: str, key: str) -> None:
        print(f'  {label:34s}' + ' | '.join(f'{fmt.format(rows[c][key]):>18s}' for c in cols))
    line('plan total cost (33), g', '{:.2f}', 'plan_cost_g')
    line('plant fuel-equivalent cost, g', '{:.2f}', 'plant_equivalent_g')
    line('gap, % (target <= 2)', '{:+.1f}', 'gap_pct')
    line('plant final SoC', '{:.4f}', 'plant_soc_final')
    line('in the terminal window', '{}', 'in_window')
    line('engine starts per km: plan', '{:.2f}', 'plan_starts_per_km')
    line('engine starts per km: plant', '{:.2f}', 'plant_starts_per_km')
    line('mode switches per km: plan', '{:.2f}', 'plan_switches_per_km')
    line('mode switches per km: plant', '{:.2f}', 'plant_switches_per_km')
    line('DP solve time, s', '{:.2f}', 'solve_s')
    if 'graph_equivalent_g' in rows['drivable/exact']:
        for c in cols[2:4]:
            r = rows[c]
            print(f'  {c}: through ROS fuel {r["graph_fuel_g"]:.2f} g, SoC '
                  f'{r["graph_soc_final"]:.4f} (in process {r["plant_fuel_g"]:.2f} g, '
                  f'{r["plant_soc_final"]:.4f}), {r["graph_real_time_factor"]:.0f}x, missed '
                  f'{r["graph_missed"]}')
    ok = True
    for f in ('paper', 'drivable'):
        e, b = rows[f'{f}/exact']['plant_equivalent_g'], rows[f'{f}/baseline']['plant_equivalent_g']
        verdict = 'exact <= baseline' if e <= b else f'exact loses by {e - b:.2f} g'
        print(f'  closed loop, {f}: exact {e:.2f} g, baseline {b:.2f} g: {verdict}')
        if f == 'drivable':
            ok &= e <= b
    ratio = rows['drivable/exact']['solve_s'] / rows['paper/exact']['solve_s']
    print(f'  solve time drivable / paper (exact): {ratio:.2f}x (target <= 3x on NEDC case 2)')
    d = rows['drivable/exact']
    m = rows['drivable-mode/exact']
    print(f"  engine-speed state against the mode alone (exact, closed loop): "
          f"{d['plant_equivalent_g']:.2f} g against {m['plant_equivalent_g']:.2f} g, gap "
          f"{d['gap_pct']:+.1f} % against {m['gap_pct']:+.1f} %, solve {d['solve_s']:.2f} s "
          f"against {m['solve_s']:.2f} s")
    ok &= d['gap_pct'] <= 2.0 and bool(d['in_window'])
    print(f'  drivable exact: gap {d["gap_pct"]:+.1f} % '
          f'({"PASS" if d["gap_pct"] <= 2.0 else "FAIL"} <= 2 %), final SoC '
          f'{"PASS" if d["in_window"] else "FAIL"} in the window\n', flush=True)
    return ok


if __name__ == '__main__':
    sys.exit(main())
