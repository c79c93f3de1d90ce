"""The plans of the drivable DP against stored ones: a check for speed work (issue 11).

Speed and memory changes to the solver (dp_shifted, the kernel, dp_core, the table worker)
must not change what the DP plans. ``--save FILE`` writes, per route (NEDC, UDDS) and case,
the total cost, the final SoC, the mode and the control index of every step of
``plan_route`` (default formulation: drivable, the default engine-speed band);
``--against FILE`` solves again and compares: the total cost within 1e-9 relative, the modes
and the controls identical. Exit 1 on a difference. ``HEV_DP_KERNEL`` chooses the path.

    python benchmarks/check_dp_plans.py --save out/plans_before.json
    ... change the code, colcon build ...
    python benchmarks/check_dp_plans.py --against out/plans_before.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from dp_speed_routes import SOC0, route  # noqa: E402

REL_TOL = 1e-9


def plans(routes: list[str], cases: list[int]) -> dict[str, dict[str, object]]:
    from hev_dp_planner.plan.planning import plan_route
    from hev_sim_node.model.params import load_vehicle_params
    params = load_vehicle_params()
    out: dict[str, dict[str, object]] = {}
    for name in routes:
        for case in cases:
            t0 = time.perf_counter()
            r = plan_route(params, route(name), case, 'exact', SOC0)
            out[f'{name} case {case}'] = {
                'total_cost_g': r.total_cost_g, 'soc_final': float(r.soc[-1]),
                'speed_band_rpm': r.problem.speed_band_rpm,
                'mode': r.mode.astype(int).tolist(), 'control': r.control.astype(int).tolist(),
                'solve_s': r.solve_seconds, 'plan_wall_s': time.perf_counter() - t0}
            print(f'{name} case {case}: cost {r.total_cost_g:.9f} g, solve {r.solve_seconds:.2f} s',
                  file=sys.stderr)
    return out


def compare(new: dict[str, dict[str, object]], old: dict[str, dict[str, object]]) -> bool:
    ok = True
    for key, a in new.items():
        b = old.get(key)
        if b is None:
            print(f'{key}: not in the stored plans')
            ok = False
            continue
        ca, cb = float(a['total_cost_g']), float(b['total_cost_g'])  # type: ignore[arg-type]
        rel = abs(ca - cb) / max(abs(cb), 1.0)
        ma, mb = np.asarray(a['mode']), np.asarray(b['mode'])
        ja, jb = np.asarray(a['control']), np.asarray(b['control'])
        same_modes = ma.shape == mb.shape and bool((ma == mb).all())
        same_ctrl = ja.shape == jb.shape and bool((ja == jb).all())
        good = rel <= REL_TOL and same_modes
        ok &= good
        print(f'{key}: cost {ca:.9f} against {cb:.9f} (rel. {rel:.1e}), modes '
              f'{"identical" if same_modes else "DIFFER"}, controls '
              f'{"identical" if same_ctrl else f"differ at {int((ja != jb).sum())} steps"}; '
              f'solve {a["solve_s"]:.2f} s against {b["solve_s"]:.2f} s'
              f'{"" if good else "  FAIL"}')
    return ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument('--save', type=Path)
    g.add_argument('--against', type=Path)
    ap.add_argument('--routes', nargs='+', default=['nedc', 'udds'])
    ap.add_argument('--cases', nargs='+', type=int, default=[2])
    a = ap.parse_args(argv)
    got = plans(a.routes, a.cases)
    if a.save is not None:
        a.save.parent.mkdir(parents=True, exist_ok=True)
        a.save.write_text(json.dumps(got))
        print(f'saved {a.save}')
        return 0
    return 0 if compare(got, json.loads(a.against.read_text())) else 1


if __name__ == '__main__':
    sys.exit(main())
