#!/usr/bin/env python3
"""Benchmark: NEDC through the node graph in lockstep (plant, planner, recorder processes).

    python benchmarks/bench_graph.py [--route nedc] [--case 2] [--out out/bench_graph]
                                     [--realtime 50,10] [--realtime-route-s 60] [--late]
                                     [--loaded-realtime 5] [--loaded-route-s 120] [--hogs N]
                                     [--in-process-runs 3]

Prints each figure of issue 12 with its goal beside it:

- the lockstep graph on the route: wall time and real-time factor (goal 200x), lost messages
  per plant topic and missed commands (goal 0), where the plant's time went (integration,
  publication, waiting for commands) and how many steps it had to wait for a command;
- the same closed loop in one process without ROS (``run_closed_loop``: PlantCore and
  PlannerCore called directly, the plant's state rows built and checked but not sent;
  fastest of ``--in-process-runs``): real-time factor (goal 1000x), fuel
  and SoC against the graph's (goal: equal), and the graph's time against it;
- the integrator alone on the loop's commands: the plant's dopri5 against solve_ivp at the
  plant's tolerances (time per step), and its error against solve_ivp at tight tolerance
  (bounds: speed 1e-4 m/s, SoC 1e-7 and fuel 1e-4 g summed over the route, energy balance
  1e-6 of the machine work);
- real-time pacing on a trapezoid route of ``--realtime-route-s`` at each factor of
  ``--realtime`` (``''`` to skip): achieved factor (goal within 2 %), misses (goal 0),
  commands taken after their step had begun, the lag the plant gave up;
- real-time pacing at ``--loaded-realtime`` (5x; ``0`` to skip) with a busy process per
  core (``--hogs``; started here, stopped by PID): stale commands of the project's planner
  (goal 0), late ones, misses, the worst lag and command latency.

``--late`` runs the lockstep graph a second time with the planner's ``early_steps`` 0
(the command for k sent only when the state at k arrives), for comparison. The machine's
load average is printed with each figure: on a shared machine the graph's figures depend on
it, the in-process ones much less. Run it after `. scripts/env.sh` on a built workspace.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from hev_bringup.graph import run_graph, write_route


def _load() -> str:
    one, five, _ = os.getloadavg()
    return f'load {one:.2f} (5 min {five:.2f}) on {os.cpu_count()} cores'


def _steps_in_process(plan, params, cycle):
    """The loop once more, recording each step's start state and applied command (for the
    integrator alone), not timed."""
    from hev_dp_planner.control.planner_core import PlannerCore
    from hev_msgs_py.schemas import PlantState, records_from_rows
    from hev_sim_node.plant.plant_core import PlantCore

    planner = PlannerCore(plan)
    core = PlantCore(params, cycle, 0.6, 1.0, 10)
    state = core.state_message()
    starts, applied = [], []
    while not core.done:
        cmd = planner.command(state)
        if cmd is not None:
            core.offer(cmd)
        starts.append(core.state)
        applied.append(core.begin_step())
        states = core.advance_step()
        state = records_from_rows(PlantState, core.state_rows(states[-1:],
                                                              core.substep_flows[-1:]))[0]
    return starts, applied, state, core


def in_process_reference(route: str, case: int, runs: int = 3) -> dict[str, float]:
    """The lockstep loop of the graph in this process, without ROS
    (:func:`hev_dp_planner.control.closed_loop.run_closed_loop`: PlannerCore answers every boundary
    state, PlantCore integrates the step and builds and checks its state rows, not sent),
    ``runs`` times (the fastest counts: on a shared machine the others measure its
    neighbours): wall and CPU time, fuel and SoC; and the plant's integration alone on the
    same steps with both methods, and its error against the reference."""
    from hev_dp_planner.control.closed_loop import run_closed_loop
    from hev_dp_planner.plan.planning import plan_route
    from hev_sim_node.model.cycles import get_cycle
    from hev_sim_node.model.params import load_vehicle_params

    params = load_vehicle_params(None)
    cycle = get_cycle(route, dt_s=1.0)
    plan = plan_route(params, cycle, case)
    results, cpus = [], []
    for _ in range(max(runs, 1)):
        cpu0 = time.process_time()
        results.append(run_closed_loop(plan, soc0=0.6))
        cpus.append(time.process_time() - cpu0)
    best = min(results, key=lambda r: r.drive_seconds)
    if any((r.fuel_g, r.soc_final) != (best.fuel_g, best.soc_final) for r in results):
        raise RuntimeError('the in-process loop gave different results in two runs')
    wall, cpu = best.drive_seconds, min(cpus)
    all_walls = [round(r.drive_seconds, 3) for r in results]
    starts, applied, state, core = _steps_in_process(plan, params, cycle)
    if (state.fuel_g, state.soc) != (best.fuel_g, best.soc_final):
        raise RuntimeError('the recorded steps are not the closed loop\'s')
    # the integrator alone, both methods, the same steps and tolerances
    pt = core.powertrain
    per_method = {}
    for method in ('dopri5', 'solve_ivp'):
        t1 = time.perf_counter()
        n_rhs = 0
        for s, u in zip(starts, applied):
            n_rhs += pt.step(s, u, core.control_dt_s, rtol=core.rtol, atol=core.atol,
                             n_out=core.substeps, method=method).n_rhs
        per_method[method] = {'s': time.perf_counter() - t1, 'rhs_per_step': n_rhs / len(starts)}
    return {'wall_s': wall, 'cpu_s': cpu, 'fuel_g': best.fuel_g,
            'soc': best.soc_final, 'real_time_factor': core.n_steps * core.control_dt_s / wall,
            'integrator': per_method, 'walls_s': all_walls,
            'integrator_error': integrator_error(pt, starts, applied, core)}


#: the reference of the integrator's error bounds: solve_ivp (RK45) at tight tolerance, as in
#: the tests (src/hev_dp_planner/test/test_closed_loop_integrator.py)
REF_RTOL = 1e-11
REF_ATOL = (1e-10, 1e-12, 1e-14, 1e-12, 1e-6, 1e-6, 1e-6, 1e-6)


def integrator_error(pt, starts, applied, core) -> dict[str, float]:
    """The plant's integrator against the reference on the loop's own steps (each from the
    same state with the same command): the largest speed difference at a sub-step, the SoC
    and fuel differences at the step ends summed over the route, and the fast path's energy
    balance (machine work against road, brake, driveline loss and kinetic energy) summed."""
    import numpy as np
    v_max = soc = fuel = residual = work = 0.0
    m = pt.model
    for s, u in zip(starts, applied):
        ref = pt.step(s, u, core.control_dt_s, rtol=REF_RTOL, atol=np.array(REF_ATOL),
                      n_out=core.substeps)
        new = pt.step(s, u, core.control_dt_s, rtol=core.rtol, atol=core.atol,
                      n_out=core.substeps, method='dopri5')
        v_max = max(v_max, max(abs(a.v_m_s - b.v_m_s) for a, b in zip(ref.states, new.states)))
        soc += new.state.soc - ref.state.soc
        fuel += new.state.fuel_g - ref.state.fuel_g
        start = pt.enter_mode(s, u.mode)
        ke0 = float(m.kinetic_energy_j(start.mode, start.omega_e_rad_s, start.v_m_s))
        ke1 = float(m.kinetic_energy_j(new.state.mode, new.state.omega_e_rad_s,
                                       new.state.v_m_s))
        w_mach, w_road, w_brake, w_loss = (float(x) for x in new.energy_j)
        residual += w_mach - w_road - w_brake - w_loss - (ke1 - ke0)
        work += abs(w_mach)
    return {'v_max_m_s': v_max, 'soc_sum': soc, 'fuel_sum_g': fuel,
            'energy_residual_rel': residual / max(work, 1.0)}


def realtime_pacing(factors: list[float], route_s: int, case: int, out: Path,
                    env: dict[str, str]) -> list[dict[str, float]]:
    """Run the graph with real-time pacing at each factor; print and return the figures."""
    out.mkdir(parents=True, exist_ok=True)
    route = write_route(out / 'realtime_route.csv', route_s)
    rows = []
    print(f'  real-time pacing      {route_s} s route; asked -> achieved factor (goal: within '
          '2 %), misses (goal 0), commands taken mid-step, lag given up, integration per '
          'sub-step', flush=True)
    for factor in factors:
        r = run_graph(route=str(route), case=case, pacing='realtime', real_time_factor=factor,
                      out=out / f'realtime_{factor:g}x', namespace='/bench', overwrite=True,
                      env=env, quiet=True)
        plant = r.summary.get('plant', {})
        achieved = plant.get('real_time_factor', 0.0)
        n_sub = plant.get('n_steps', 0) * plant.get('substeps', 0)
        per_sub_ms = 1e3 * plant.get('timing_s', {}).get('integrate_s', 0.0) / max(n_sub, 1)
        misses = plant.get('missed_commands')
        ok = 'PASS' if abs(achieved / factor - 1.0) <= 0.02 and misses == 0 else 'FAIL'
        print(f'    {factor:6g}x -> {achieved:6.2f}x ({achieved / factor:.3f} of it), '
              f'misses {misses}: {ok}; mid-step {plant.get("commands_mid_step")}, given up '
              f'{plant.get("realtime_given_up_s", 0.0):.2f} s, {per_sub_ms:.2f} ms; {_load()}',
              flush=True)
        rows.append({'asked': factor, 'achieved': achieved, 'missed_commands': misses,
                     'commands_mid_step': plant.get('commands_mid_step'),
                     'given_up_s': plant.get('realtime_given_up_s'),
                     'integrate_ms_per_substep': per_sub_ms, 'load': os.getloadavg()[0]})
    return rows


def loaded_realtime(factor: float, hogs: int, route_s: int, case: int, out: Path,
                    env: dict[str, str]) -> dict:
    """Real-time pacing at ``factor`` with ``hogs`` busy processes competing for the cores
    (plain shell loops at normal priority, as scripts/with_load.sh starts them)."""
    out.mkdir(parents=True, exist_ok=True)
    route = write_route(out / 'loaded_route.csv', route_s)
    busy = [subprocess.Popen(['bash', '-c', 'while :; do :; done'],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            for _ in range(hogs)]
    try:
        r = run_graph(route=str(route), case=case, pacing='realtime', real_time_factor=factor,
                      out=out / f'loaded_realtime_{factor:g}x', namespace='/bench',
                      overwrite=True, env=env, quiet=True)
    finally:
        for proc in busy:
            proc.kill()
        for proc in busy:
            proc.wait()
    plant = r.summary.get('plant', {})
    stale = plant.get('rejected', {}).get('rejected_stale_step')
    achieved = plant.get('real_time_factor', 0.0)
    lat = plant.get('command_latency_s', {})
    ok = 'PASS' if stale == 0 and r.completed else 'FAIL'
    print(f'  loaded real time      {factor:g}x, {route_s} s route, {hogs} busy process(es): '
          f'{achieved:.3f}x; stale {stale} (goal 0): {ok}; late {plant.get("late_commands")}, '
          f'misses {plant.get("missed_commands")}, worst lag '
          f'{plant.get("realtime_max_lag_s", float("nan")):.3f} s, given up '
          f'{plant.get("realtime_given_up_s", float("nan")):.2f} s, command latency mean '
          f'{1e3 * lat.get("mean", float("nan")):.1f} ms, max '
          f'{1e3 * lat.get("max", float("nan")):.0f} ms; {_load()}', flush=True)
    return {'asked': factor, 'hogs': hogs, 'achieved': achieved, 'stale': stale,
            'late': plant.get('late_commands'), 'missed_commands': plant.get('missed_commands'),
            'max_lag_s': plant.get('realtime_max_lag_s'), 'command_latency_s': lat,
            'completed': r.completed, 'load': os.getloadavg()[0]}


def lockstep(route: str, case: int, out: Path, env: dict[str, str], early: bool
             ) -> dict:
    """The lockstep graph once; prints its figures and returns them."""
    r = run_graph(route=route, case=case, pacing='lockstep', out=out, namespace='/bench',
                  overwrite=True, env=env, quiet=True,
                  node_args={'planner': ['-p', f'early_steps:={3 if early else 0}']})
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
    misses = plant.get('missed_commands')
    ok = rtf >= 200 and not any(lost.values()) and misses == 0
    label = 'early command' if early else 'command on the state (no early command)'
    print(f'  lockstep graph        {label}; {_load()} at the end')
    print(f'    route               {route_s:.0f} s simulated ({route_s:.0f} control steps); '
          f'DP solve {plan.get("solve_seconds", float("nan")):.2f} s before the run')
    print(f'    run wall time       {wall:.2f} s  ->  {rtf:.1f}x real time '
          f'(goal 200x, 0 lost, 0 misses: {"PASS" if ok else "FAIL"})')
    print(f'    plant time          integrate {timing.get("integrate_s", 0):.2f} s, '
          f'publish {timing.get("publish_s", 0):.2f} s, wait for commands {waiting:.2f} s '
          f'({plant.get("steps_waited")} of {plant.get("n_steps")} steps waited)')
    print(f'    messages            {published} published by the plant, {n_msgs} recorded in '
          f'all ({n_msgs / max(wall, 1e-9):.0f} msg/s); lost per plant topic {lost} (goal 0)')
    print(f'    misses / rejections {misses} / {plant.get("rejected_commands")} (goal 0 / 0)')
    print(f'    fuel / SoC          plant {plant.get("fuel_g", 0):.6f} g, '
          f'{plant.get("soc", 0):.8f}; DP {plan.get("fuel_g", 0):.2f} g, '
          f'{plan.get("soc_final", 0):.4f}')
    return {'summary': s, 'real_time_factor': rtf, 'wall_s': wall, 'lost': lost,
            'messages_per_s': n_msgs / max(wall, 1e-9), 'completed': r.completed,
            'load': os.getloadavg()[0]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--route', default='nedc')
    p.add_argument('--case', type=int, default=2)
    p.add_argument('--out', type=Path, default=Path('out/bench_graph'))
    p.add_argument('--domain-id', type=int, default=57)
    p.add_argument('--realtime', default='50,10',
                   help="real-time factors to check, comma separated ('' to skip)")
    p.add_argument('--realtime-route-s', type=int, default=60)
    p.add_argument('--loaded-realtime', type=float, default=5.0,
                   help='real-time factor to check with a busy process per core (0: skip)')
    p.add_argument('--loaded-route-s', type=int, default=120)
    p.add_argument('--hogs', type=int, default=os.cpu_count() or 1,
                   help='busy processes for --loaded-realtime (default: one per core)')
    p.add_argument('--in-process-runs', type=int, default=3,
                   help='runs of the in-process loop; the fastest counts (default 3)')
    p.add_argument('--late', action='store_true',
                   help='also run the lockstep graph without the early command')
    args = p.parse_args(argv)
    try:
        factors = [float(x) for x in args.realtime.split(',') if x.strip()]
    except ValueError:
        p.error(f'--realtime {args.realtime!r}: give factors like 50,10')
    if not 1 <= args.in_process_runs <= 20:
        p.error(f'--in-process-runs {args.in_process_runs}: must be 1-20')
    if args.hogs < 0 or args.hogs > 64:
        p.error(f'--hogs {args.hogs}: must be 0-64')
    if args.loaded_realtime < 0 or args.loaded_route_s < 31:
        p.error(f'--loaded-realtime {args.loaded_realtime:g} / --loaded-route-s '
                f'{args.loaded_route_s}: the factor must be >= 0, the route >= 31 s')
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    print(f'bench_graph: {args.route}, case {args.case}, lockstep, 10 Hz state; {_load()}',
          flush=True)
    graph = lockstep(args.route, args.case, args.out, env, early=True)
    late = lockstep(args.route, args.case, args.out.parent / (args.out.name + '_late'), env,
                    early=False) if args.late else None
    ref = in_process_reference(args.route, args.case, args.in_process_runs)
    plant = graph['summary'].get('plant', {})
    same = plant.get('fuel_g') == ref['fuel_g'] and plant.get('soc') == ref['soc']
    cpu_rtf = plant.get('route_s', 0.0) / max(ref['cpu_s'], 1e-9)
    print(f'  in one process        the same loop without ROS, fastest of '
          f'{len(ref["walls_s"])} runs {ref["walls_s"]}: {ref["wall_s"]:.2f} s wall '
          f'({ref["cpu_s"]:.2f} s CPU; integrating alone below) -> '
          f'{ref["real_time_factor"]:.0f}x real time (goal 1000x: '
          f'{"PASS" if ref["real_time_factor"] >= 1000 else "FAIL"}; {cpu_rtf:.0f}x of its '
          f'CPU time, what an idle core would give); {_load()}')
    print(f'    fuel / SoC          {ref["fuel_g"]:.6f} g, {ref["soc"]:.8f}: '
          f'{"equal to" if same else "NOT equal to"} the graph\'s (goal: equal)')
    print(f'    graph / in-process  the graph takes {graph["wall_s"] / ref["wall_s"]:.2f}x the '
          f'time of the loop in one process ({graph["real_time_factor"]:.0f}x against '
          f'{ref["real_time_factor"]:.0f}x real time)')
    d, i = ref['integrator']['dopri5'], ref['integrator']['solve_ivp']
    print(f'    integrator alone    dopri5 {d["s"]:.2f} s ({d["rhs_per_step"]:.1f} rhs/step), '
          f'solve_ivp {i["s"]:.2f} s ({i["rhs_per_step"]:.1f} rhs/step) at the plant\'s '
          f'tolerances: {i["s"] / max(d["s"], 1e-9):.2f}x')
    e = ref['integrator_error']
    ok = (e['v_max_m_s'] < 1e-4 and abs(e['soc_sum']) < 1e-7 and abs(e['fuel_sum_g']) < 1e-4
          and abs(e['energy_residual_rel']) < 1e-6)
    print(f'    integrator error    against solve_ivp at rtol {REF_RTOL:g} on the loop\'s own '
          f'steps: speed {e["v_max_m_s"]:.2e} m/s (bound 1e-4), SoC summed '
          f'{e["soc_sum"]:+.2e} (bound 1e-7), fuel summed {e["fuel_sum_g"]:+.2e} g (bound '
          f'1e-4), energy balance {e["energy_residual_rel"]:+.1e} of the machine work (bound '
          f'1e-6): {"PASS" if ok else "FAIL"}')
    pacing = realtime_pacing(factors, args.realtime_route_s, args.case, args.out, env)
    loaded = loaded_realtime(args.loaded_realtime, args.hogs, args.loaded_route_s, args.case,
                             args.out, env) if args.loaded_realtime > 0 else None
    out = args.out / 'bench_graph.json'
    out.write_text(json.dumps({'graph': graph, 'graph_late': late, 'in_process': ref,
                               'realtime_pacing': pacing, 'loaded_realtime': loaded},
                              indent=2, default=str) + '\n')
    print(f'  written {out}')
    return 0 if graph['completed'] else 1


if __name__ == '__main__':
    sys.exit(main())
