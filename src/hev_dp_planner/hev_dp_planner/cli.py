"""``hev-dp``: solve the DP energy management of a route and print the totals.

    hev-dp --cycle nedc|japan_10_15|PATH --case 1..4 [--model exact|baseline] [--soc0 0.6]
           [--formulation drivable|paper] [--switch-penalty-g G]
           [--infeasible error|best-effort] [--vehicle FILE] [--dx-soc X] [--dtau-e NM]
           [--domega-e RPM] [--json FILE] [--plots DIR] [--quiet]

Exit codes: 0 success, 2 bad input (unknown cycle, unreadable or malformed file, a grid that
makes no sense, soc0 outside the bounds, an infeasible terminal window), 1 anything else.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from hev_sim_node.model.cycles import get_cycle
from hev_sim_node.errors import HevModelError
from hev_sim_node.model.params import load_vehicle_params

from hev_dp_planner.errors import DPError
from hev_dp_planner.plan.planning import PlanResult, plan_route
from hev_dp_planner.plan.feasibility import INFEASIBLE_POLICIES
from hev_dp_planner.plan.problem import CASES, DEFAULT_SPEED_BAND_RPM, FORMULATIONS

__all__ = ['main', 'build_parser']


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='hev-dp', description='Dynamic-programming energy '
                                'management of the two-planetary-gear HEV (problem 38-39).')
    p.add_argument('--cycle', default='nedc', help='nedc, japan_10_15 or a route CSV file')
    p.add_argument('--case', type=int, default=2, choices=sorted(CASES),
                   help='grid of Table 2 (default 2)')
    p.add_argument('--model', choices=('exact', 'baseline'), default='exact',
                   help='demand torques from the exact mode dynamics or the 1-D baseline')
    p.add_argument('--soc0', type=float, default=0.6, help='initial SoC (default 0.6)')
    p.add_argument('--formulation', choices=FORMULATIONS, default='drivable',
                   help="'drivable' (default): SoC and the previous mode as state, switch "
                   "costs, engine drag, brake blending; 'paper': problem (38)-(39) as printed")
    p.add_argument('--switch-penalty-g', type=float, default=0.0,
                   help='drivability penalty per mode switch, g of fuel (drivable only)')
    p.add_argument('--speed-band-rpm', type=float, default=DEFAULT_SPEED_BAND_RPM,
                   help='drivable only: width of the engine-speed bands of the discrete state '
                   f'in power-split (default {DEFAULT_SPEED_BAND_RPM:g}; 0: no engine-speed '
                   'state, the mode alone)')
    p.add_argument('--infeasible', choices=INFEASIBLE_POLICIES, default='error',
                   help='a step beyond the vehicle: exit 2 naming the steps (error), or plan '
                   'the closest achievable route and list the deficits (best-effort)')
    p.add_argument('--vehicle', default=None, help='vehicle parameter YAML (default: paper '
                   'prototype)')
    p.add_argument('--dx-soc', type=float, default=None, help='override the SoC grid step')
    p.add_argument('--dtau-e', type=float, default=None, help='override the torque step (Nm)')
    p.add_argument('--domega-e', type=float, default=None,
                   help='override the engine speed step (rpm)')
    p.add_argument('--json', type=Path, default=None, help='write the totals as JSON')
    p.add_argument('--plots', type=Path, default=None, help='write PNG figures to this folder')
    p.add_argument('--quiet', action='store_true', help='no progress output')
    return p


def _progress(quiet: bool):
    if quiet:
        return None
    state = {'t0': time.perf_counter(), 'last': -1}

    def report(done: int, total: int) -> None:
        pct = 100 * done // total
        if pct // 10 != state['last'] // 10 or done == total:
            state['last'] = pct
            elapsed = time.perf_counter() - state['t0']
            print(f'  DP backward pass {pct:3d} % ({done}/{total} steps, {elapsed:.1f} s)',
                  file=sys.stderr, flush=True)
    return report


def _print_totals(r: PlanResult) -> None:
    s = r.summary()
    g = r.grid
    print(f"hev-dp: {s['cycle']}, case {s['case']} (dx {g.dx_soc}, dtau_e {g.dtau_e_nm} Nm, "
          f"domega_e {g.domega_e_rpm} rpm), model {s['model']}, formulation "
          f"{s['formulation']}")
    print(f"  steps {s['n_steps']}, SoC points {s['n_soc']}, controls per step up to "
          f"{s['n_controls_max']}, discrete states {s['n_discrete_states']}"
          + (f" (engine-speed bands of {s['speed_band_rpm']:g} rpm)"
             if s['speed_band_rpm'] else ''))
    print(f"  calculation time   {s['solve_seconds']:10.2f} s")
    print(f"  total cost         {s['total_cost_g']:10.2f} g  (fuel {s['fuel_g']:.2f} g, "
          f"electric {s['electric_cost_g']:+.2f} g)")
    print(f"  distance           {s['distance_km']:10.3f} km")
    print(f"  fuel economy       {s['km_per_l']:10.2f} km/L")
    print(f"  SoC                {s['soc_initial']:10.4f} -> {s['soc_final']:.4f}")
    mc = s['mode_counts']
    print(f"  steps per mode     EV {mc['ev']}, parallel {mc['parallel']}, "
          f"power-split {mc['split']}")
    print(f"  engine starts      {s['engine_starts']:10d}    mode switches {s['mode_switches']}")
    deficits = r.deficits
    if deficits:
        worst = max(deficits, key=lambda d: d.deficit_m_s)
        print(f'  speed deficits     {len(deficits):10d} steps beyond the vehicle (best effort); '
              f'worst at k = {worst.step}: {worst.achievable_speed_m_s:.2f} of '
              f'{worst.route_speed_m_s:.2f} m/s')
        for d in deficits[:20]:
            print(f'    k = {d.step:5d}: route {d.route_speed_m_s:7.2f} m/s, achievable '
                  f'{d.achievable_speed_m_s:7.2f} m/s, short by {d.deficit_m_s:6.2f} m/s')
        if len(deficits) > 20:
            print(f'    ... {len(deficits) - 20} more in --json (deficit_steps)')
    inf = s['infeasible_steps']
    print(f"  steps with no feasible control: {len(inf)}"
          + (f" (k = {', '.join(map(str, inf[:10]))}{' ...' if len(inf) > 10 else ''})"
             if inf else ''))


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        params = load_vehicle_params(args.vehicle)
        cycle = get_cycle(args.cycle, dt_s=1.0)
        grid = CASES[args.case]
        overrides = {k: v for k, v in (('dx_soc', args.dx_soc), ('dtau_e_nm', args.dtau_e),
                                        ('domega_e_rpm', args.domega_e)) if v is not None}
        if overrides:
            grid = replace(grid, **overrides)
        if args.plots is not None and args.plots.exists() and not args.plots.is_dir():
            raise DPError(f'--plots {args.plots}: exists and is not a folder')
        result = plan_route(params, cycle, grid, args.model, args.soc0,
                            progress=_progress(args.quiet), formulation=args.formulation,
                            switch_penalty_g=args.switch_penalty_g,
                            infeasible=args.infeasible,
                            speed_band_rpm=(args.speed_band_rpm
                                            if args.formulation == 'drivable' else 0.0))
        result.case = args.case if not overrides else None
    except (HevModelError, DPError, ValueError, OSError) as exc:
        print(f'hev-dp: error: {exc}'.splitlines()[0], file=sys.stderr)
        return 2
    _print_totals(result)
    if args.json is not None:
        try:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(result.summary(), indent=2) + '\n')
        except OSError as exc:
            print(f'hev-dp: error: cannot write {args.json}: {exc.strerror}', file=sys.stderr)
            return 2
    if args.plots is not None:
        from hev_dp_planner.plots import write_plan_figures
        paths = write_plan_figures(result, args.plots)
        print(f'  figures: {", ".join(str(p) for p in paths)}')
    return 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
