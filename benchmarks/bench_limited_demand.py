#!/usr/bin/env python3
"""Benchmark: what the limited demand costs per call with Python floats (the planner's path).

    python benchmarks/bench_limited_demand.py [--calls 2000] [--repeat 15]

Per mode it prints the time per call (the fastest of interleaved repeats) of
``model.demand_torques`` alone (the inversion (30)-(32), which every caller needs anyway) and of
:func:`hev_sim_node.model.limited_demand.limited_demand` (speeds, inversion, machine limits,
brake share), and the difference. Target: the limits add at most a few microseconds to the
inversion (the closed loop runs about 1000x real time, one call per 1 s step).
"""

from __future__ import annotations

import argparse
import sys
import timeit


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--calls', type=int, default=2000, help='calls per repeat')
    p.add_argument('--repeat', type=int, default=15, help='repeats (the fastest one counts: '
                   'the machine is shared)')
    args = p.parse_args(argv)
    for name in ('calls', 'repeat'):
        if getattr(args, name) < 1:
            print(f'bench_limited_demand: error: --{name} {getattr(args, name)}: must be >= 1',
                  file=sys.stderr)
            return 2

    from hev_sim_node.model.dynamics import Mode, PowertrainModel
    from hev_sim_node.model.limited_demand import limited_demand
    from hev_sim_node.model.params import load_vehicle_params

    params = load_vehicle_params(None)
    model = PowertrainModel(params)
    charge = params.battery.max_charge_power_w
    cases = {Mode.EV: (12.0, -0.8, 0.0, 0.0, 0.0), Mode.PARALLEL: (25.0, 0.3, 80.0, 0.0, 0.0),
             Mode.SPLIT: (12.0, 0.5, 60.0, 170.0, 20.0)}
    n = args.calls
    worst = 0.0
    print(f'{"mode":10s} {"demand_torques":>16s} {"limited_demand":>16s} {"added":>10s}')
    for mode, (v, a, tau_e, w_e, dwe) in cases.items():
        def dem() -> None:
            model.demand_torques(mode, v, a, tau_e_nm=tau_e, omega_e_rad_s=w_e,
                                 domega_ed_rad_s2=dwe, moving=True, charge_limit_w=charge)

        def lim() -> None:
            limited_demand(model, mode, v, a, tau_e_nm=tau_e, omega_e_rad_s=w_e,
                           domega_e_rad_s2=dwe, moving=True, charge_limit_w=charge,
                           engine_within_generator=True)
        # interleaved repeats, the fastest of each: the load of the other processes cancels
        t_dem = t_lim = float('inf')
        for _ in range(args.repeat):
            t_dem = min(t_dem, timeit.timeit(dem, number=n) / n * 1e6)
            t_lim = min(t_lim, timeit.timeit(lim, number=n) / n * 1e6)
        worst = max(worst, t_lim - t_dem)
        print(f'{mode.name:10s} {t_dem:13.1f} us {t_lim:13.1f} us {t_lim - t_dem:7.1f} us')
    print(f'largest addition {worst:.1f} us per call '
          f'({"PASS" if worst <= 5.0 else "FAIL"}: target <= 5 us)')
    return 0 if worst <= 5.0 else 1


if __name__ == '__main__':
    sys.exit(main())
