"""Start the node graph (recorder, planner, plant) for one route and wait for its end.

The launcher behind ``launch_scripts/run_graph.py`` (:func:`main`); tests and benchmarks
import it from here (``from hev_bringup.graph import run_graph``)::

    python launch_scripts/run_graph.py --route nedc --case 2 --model exact \\
        --pacing lockstep --out out/run_nedc_exact
    python launch_scripts/run_graph.py --compare --route nedc --case 2 --out out/run_nedc

Each node runs as its own process, started from its installed executable
(``install/<pkg>/lib/<pkg>/<exe>``, the files ``ros2 run`` starts). The launcher waits for the
plant to finish the route (bounded by ``--timeout``), then stops the planner and the recorder
with SIGINT, and prints a summary read back from the bag. Everything is written under
``--out``: the bag (``bag/``), the node logs (``*.log``) and ``summary.json``.

``--compare`` runs the graph twice on the same route and DP case, with the planner's
``model=exact`` into ``--out/exact`` and ``model=baseline`` into ``--out/baseline`` (one after
the other, never two graphs at once), then writes the report of ``hev-compare`` on both bags
into ``--out/report`` and prints where it is; ``--with-ecms`` adds a third run with the ECMS
node (``--out/ecms``) to the report. ``--controller ecms`` runs one graph with the ECMS node
in the planner's place.

Discovery stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless set) and the
graph runs on the ROS_DOMAIN_ID of the environment (``--domain-id`` to choose one).
``--namespaced-clock`` remaps ``/clock`` to ``<namespace>/clock`` in all three nodes, so
several graphs with their own namespaces can share one domain without mixing their
simulation times.

Files are written only under ``--out``: the ROS log files too (``ROS_LOG_DIR`` is set to
``--out/ros_log`` unless the environment sets it). An existing bag is never replaced
without ``--overwrite``.

Exit code 0 when the route completed and the bag was written, 1 otherwise, 2 for bad
arguments (an existing bag without ``--overwrite`` included).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ['GraphRun', 'GraphSpec', 'Comparison', 'main', 'run_graph', 'run_comparison',
           'domain_env', 'write_route', 'executable', 'start_graph', 'start_node', 'stop_process',
           'wait_planner_done']

#: the planner's two models, in the order --compare runs them (A, then B of the report)
COMPARE_MODELS = ('exact', 'baseline')
#: the nodes that can command the plant (``--controller``)
CONTROLLERS = ('planner', 'ecms')


def _namespace_arg(value: str) -> str:
    """``--namespace``: a valid absolute ROS 2 namespace (argparse: exit 2 with the reason)."""
    from hev_msgs_py.errors import TopicNameError
    from hev_msgs_py.topics import validate_namespace
    try:
        return validate_namespace(value)
    except TopicNameError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def executable(package: str, name: str) -> Path:
    """The installed executable of a package, as ``ros2 run`` finds it."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError:
        raise SystemExit(f'run_graph: package {package!r} not found: build the workspace and '
                         'source scripts/env.sh') from None
    exe = prefix / 'lib' / package / name
    if not exe.is_file():
        raise SystemExit(f'run_graph: {exe} is missing: rebuild the workspace (colcon build)')
    return exe


@dataclass
class GraphRun:
    """What a run produced."""

    out: Path
    bag: Path
    plant_rc: int | None
    planner_rc: int | None
    recorder_rc: int | None
    wall_s: float
    completed: bool
    summary: dict[str, Any]


def _stop(proc: subprocess.Popen[bytes], timeout_s: float = 10.0) -> int | None:
    """SIGINT, then SIGTERM, then SIGKILL, each with a bounded wait; the process's code."""
    for sig, wait in ((signal.SIGINT, timeout_s), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        if proc.poll() is not None:
            break
        try:
            proc.send_signal(sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(timeout=wait)
        except subprocess.TimeoutExpired:
            continue
    return proc.poll()


@dataclass(frozen=True)
class GraphSpec:
    """What the three nodes of one graph are started with (see :func:`run_graph`)."""

    route: str = 'nedc'
    case: int = 2
    model: str = 'exact'
    pacing: str = 'lockstep'
    out: Path = Path('out/run')
    namespace: str = '/hev'
    soc0: float = 0.6
    storage: str = 'mcap'
    real_time_factor: float = 1.0
    overwrite: bool = False
    vehicle_file: str = ''
    namespaced_clock: bool = False
    node_args: tuple[tuple[str, tuple[str, ...]], ...] = ()
    formulation: str = 'drivable'
    infeasible: str = 'error'
    """Extra ``--ros-args`` per node: ``(('plant', ('-p', 'x:=1')),)``."""
    controller: str = 'planner'
    """What commands the plant: ``planner`` (the DP) or ``ecms`` (the adaptive ECMS node,
    ``hev_dp_planner``'s ``ecms``; same topics, its log is ``planner.log`` too)."""

    @property
    def out_dir(self) -> Path:
        return Path(self.out).resolve()

    @property
    def bag(self) -> Path:
        return self.out_dir / 'bag'

    def command(self, name: str) -> list[str]:
        """The command line of node ``name`` ('recorder', 'planner' or 'plant')."""
        out = self.out_dir
        common = ['-r', f'__ns:={self.namespace}']       # the standard namespace remap
        if self.namespaced_clock:
            common += ['-r', f'/clock:={self.namespace.rstrip("/")}/clock']
        vehicle = (['-p', f'vehicle_file:={Path(self.vehicle_file).resolve()}']
                   if self.vehicle_file else [])
        extra = [a for node, args in self.node_args if node == name for a in args]
        if name == 'recorder':
            return [str(executable('hev_sim_node', 'recorder')), '--ros-args', *common,
                    '-p', f'output:={self.bag}', '-p', f'storage:={self.storage}',
                    '-p', f'overwrite:={str(self.overwrite).lower()}',
                    '-p', 'use_sim_time:=true', *extra]
        if name == 'planner':
            if self.controller not in CONTROLLERS:
                raise ValueError(f'controller {self.controller!r}: use one of {CONTROLLERS}')
            ecms = self.controller == 'ecms'
            own = [] if ecms else ['-p', f'infeasible:={self.infeasible}']
            return [str(executable('hev_dp_planner', self.controller)), '--ros-args', *common,
                    '-p', f'route:={self.route}', '-p', f'case:={self.case}',
                    '-p', f'model:={self.model}', '-p', f'soc0:={self.soc0}', *vehicle,
                    '-p', f'formulation:={self.formulation}', *own,
                    '-p', f'summary_file:={out / "plan_summary.json"}',
                    '-p', 'min_subscribers:=2',             # the plant and the recorder
                    '-p', 'use_sim_time:=true', *extra]
        if name == 'plant':
            return [str(executable('hev_sim_node', 'plant')), '--ros-args', *common,
                    '-p', f'route:={self.route}', '-p', f'soc0:={self.soc0}',
                    '-p', f'pacing:={self.pacing}',
                    '-p', f'real_time_factor:={self.real_time_factor}',
                    '-p', 'min_subscribers:=2', '-p', 'min_clock_subscribers:=2', *vehicle,
                    '-p', f'summary_file:={out / "plant_summary.json"}', *extra]
        raise ValueError(f'node {name!r}: use recorder, planner or plant')

    def environment(self, env: dict[str, str] | None = None) -> dict[str, str]:
        """``env`` (default os.environ) with localhost discovery and the ROS log files under
        ``out`` unless the caller chose otherwise."""
        env = dict(os.environ if env is None else env)
        env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        env.setdefault('ROS_LOG_DIR', str(self.out_dir / 'ros_log'))
        return env

    def check_output(self) -> None:
        """Refuse an existing bag without ``overwrite`` (before anything starts)."""
        if self.bag.exists() and not self.overwrite:
            raise SystemExit(f'run_graph: {self.bag} exists already; choose another --out or '
                             'pass --overwrite')


def start_graph(spec: GraphSpec, env: dict[str, str] | None = None
                ) -> dict[str, subprocess.Popen[bytes]]:
    """Start recorder, planner and plant of ``spec`` without waiting; the processes by name.

    For tests and scripts that act on the nodes while the route runs: restart one with
    :func:`start_node`, stop each with :func:`stop_process`.
    """
    spec.check_output()
    spec.out_dir.mkdir(parents=True, exist_ok=True)
    env = spec.environment(env)
    procs: dict[str, subprocess.Popen[bytes]] = {}
    try:
        for name in ('recorder', 'planner', 'plant'):
            procs[name] = start_node(spec, name, env, append=False)
    except BaseException:
        for proc in procs.values():
            _stop(proc)
        raise
    return procs


def start_node(spec: GraphSpec, name: str, env: dict[str, str],
               append: bool = True) -> subprocess.Popen[bytes]:
    """Start one node of ``spec`` (own session; output to ``out/<name>.log``, appended to
    what an earlier start of the node wrote unless ``append`` is False)."""
    handle = (spec.out_dir / f'{name}.log').open('a' if append else 'w')
    try:
        return subprocess.Popen[bytes](spec.command(name), stdout=handle, stderr=subprocess.STDOUT,
                                env=env, start_new_session=True)
    finally:
        handle.close()


def stop_process(proc: subprocess.Popen[bytes], timeout_s: float = 10.0) -> int | None:
    """SIGINT, then SIGTERM, then SIGKILL (bounded waits); the exit code."""
    return _stop(proc, timeout_s)


def wait_planner_done(out: Path, planner: subprocess.Popen[bytes], count: int = 1,
                      timeout_s: float = 15.0) -> bool:
    """Wait until the planner's log (``out/planner.log``) says ``route done`` ``count`` times:
    it says so once every command it sent is in every matched reader's history, so a recorder
    stopped afterwards has them all. False after ``timeout_s`` or when the planner exited."""
    log = Path(out) / 'planner.log'
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and planner.poll() is None:
        if log.is_file() and log.read_text(errors='replace').count('route done:') >= count:
            return True
        time.sleep(0.05)
    return False


def domain_env(domain: int, env: dict[str, str] | None = None, **extra: str) -> dict[str, str]:
    """``env`` (default os.environ) on ROS domain ``domain`` with localhost discovery and no
    static peers, plus ``extra``: the environment of a test or benchmark graph of its own."""
    out = dict(os.environ if env is None else env)
    out['ROS_DOMAIN_ID'] = str(domain)
    out['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    out.pop('ROS_STATIC_PEERS', None)
    out.update(extra)
    return out


def write_route(path: Path, duration_s: int, cruise_kmh: float = 50.0,
                start_kmh: float = 0.0) -> Path:
    """A trapezoid route CSV (for tests, benchmarks and a first try of a route file of your
    own): from ``start_kmh`` up to ``cruise_kmh`` in 15 s, cruise, down to standstill over
    the last 15 s (1 s samples)."""
    lines = ['# trapezoid route', 'time_s,speed_kmh']
    for t in range(duration_s + 1):
        if t <= 15:
            v = start_kmh + (cruise_kmh - start_kmh) * t / 15.0
        elif t >= duration_s - 15:
            v = cruise_kmh * max(duration_s - t, 0) / 15.0
        else:
            v = cruise_kmh
        lines.append(f'{t},{v:.4f}')
    path.write_text('\n'.join(lines) + '\n')
    return path


def run_graph(route: str = 'nedc', case: int = 2, model: str = 'exact',
              pacing: str = 'lockstep', out: Path = Path('out/run'), namespace: str = '/hev',
              soc0: float = 0.6, storage: str = 'mcap', real_time_factor: float = 1.0,
              timeout_s: float = 1800.0, overwrite: bool = False,
              vehicle_file: str = '', env: dict[str, str] | None = None,
              quiet: bool = False, namespaced_clock: bool = False,
              node_args: dict[str, list[str]] | None = None, formulation: str = 'drivable',
              infeasible: str = 'error', controller: str = 'planner') -> GraphRun:
    """Run recorder, planner and plant for one route; returns the run's summary.

    ``namespaced_clock`` remaps ``/clock`` to ``<namespace>/clock`` in every node;
    ``node_args`` adds ``--ros-args`` arguments per node (``{'plant': ['-p', 'x:=1']}``);
    ``controller`` 'ecms' starts the ECMS node in the planner's place.
    """
    spec = GraphSpec(route, case, model, pacing, Path(out), namespace, soc0, storage,
                     real_time_factor, overwrite, vehicle_file, namespaced_clock,
                     tuple((k, tuple(v)) for k, v in (node_args or {}).items()),
                     formulation, infeasible, controller)

    def say(*a: object) -> None:
        if not quiet:
            print(*a, flush=True)

    out, bag = spec.out_dir, spec.bag
    t0 = time.monotonic()
    procs: dict[str, subprocess.Popen[bytes]] = {}
    try:
        procs = start_graph(spec, env)
        say(f'run_graph: started recorder, {controller}, plant (route {route}, case {case}, '
            f'model {model}, {pacing}); logs in {out}')
        deadline = t0 + timeout_s
        while procs['plant'].poll() is None and time.monotonic() < deadline:
            for name in ('planner', 'recorder'):
                if procs[name].poll() is not None:
                    say(f'run_graph: {name} exited early (code {procs[name].returncode}); '
                        f'see {out / (name + ".log")}')
                    deadline = 0.0
            time.sleep(0.2)
        completed = procs['plant'].poll() == 0
        if completed:
            wait_planner_done(out, procs['planner'])
    finally:
        codes = {name: _stop(p) for name, p in procs.items()}
    wall = time.monotonic() - t0
    summary = _summarise(out, bag, namespace)
    summary.update({'wall_s': round(wall, 2), 'exit_codes': codes, 'completed': completed})
    (out / 'summary.json').write_text(json.dumps(summary, indent=2) + '\n')
    return GraphRun(out, bag, codes.get('plant'), codes.get('planner'), codes.get('recorder'),
                    wall, completed, summary)


@dataclass
class Comparison:
    """What ``--compare`` produced: a run per model and the report."""

    runs: dict[str, GraphRun]
    report_dir: Path
    report: Path | None
    compare_rc: int

    @property
    def ok(self) -> bool:
        return all(r.completed for r in self.runs.values()) and self.report is not None


def run_comparison(route: str = 'nedc', case: int = 2, pacing: str = 'lockstep',
                   out: Path = Path('out/run_compare'), namespace: str = '/hev',
                   soc0: float = 0.6, storage: str = 'mcap', real_time_factor: float = 1.0,
                   timeout_s: float = 1800.0, overwrite: bool = False,
                   vehicle_file: str = '', env: dict[str, str] | None = None,
                   quiet: bool = False, formulation: str = 'drivable',
                   infeasible: str = 'error', with_ecms: bool = False) -> Comparison:
    """The graph on one route with each planner model in turn, then ``hev-compare``.

    ``with_ecms`` adds a third run with the ECMS node in the planner's place (``OUT/ecms``),
    and the report shows the three side by side.

    Each run's summary is printed when it ends (unless ``quiet``). Every bag is checked
    before the first run starts: without ``overwrite`` an existing bag stops everything
    (nothing is run, nothing is replaced).
    """
    out = Path(out).resolve()
    names = COMPARE_MODELS + (('ecms',) if with_ecms else ())
    for model in names:
        bag = out / model / 'bag'
        if bag.exists() and not overwrite:
            raise SystemExit(f'run_graph: {bag} exists already; choose another --out or pass '
                             '--overwrite')
    runs: dict[str, GraphRun] = {}
    for model in COMPARE_MODELS:
        runs[model] = run_graph(route, case, model, pacing, out / model, namespace, soc0,
                                storage, real_time_factor, timeout_s, overwrite, vehicle_file,
                                env, quiet, formulation=formulation, infeasible=infeasible)
        if not quiet:
            _print_run(runs[model], f'model {model}: ')
    if with_ecms:
        runs['ecms'] = run_graph(route, case, 'exact', pacing, out / 'ecms', namespace, soc0,
                                 storage, real_time_factor, timeout_s, overwrite, vehicle_file,
                                 env, quiet, formulation=formulation, controller='ecms')
        if not quiet:
            _print_run(runs['ecms'], 'ECMS: ')
    report_dir = out / 'report'
    args = [str(runs[m].bag) for m in names] + ['--out', str(report_dir), '--route', route]
    if vehicle_file:
        args += ['--vehicle', str(Path(vehicle_file).resolve())]
    from hev_sim_node.analysis.compare import main as compare_main
    rc = compare_main(args)
    report = report_dir / 'report.md'
    return Comparison(runs, report_dir, report if rc == 0 and report.is_file() else None, rc)


def _summarise(out: Path, bag: Path, namespace: str) -> dict[str, Any]:
    summary: dict[str, Any] = {}
    for name in ('plant_summary', 'plan_summary'):
        path = out / f'{name}.json'
        if path.is_file():
            summary[name.split('_')[0]] = json.loads(path.read_text())
    try:
        from hev_sim_node.bag.bagio import read_bag
        run = read_bag(bag)
        summary['bag'] = {'path': str(bag), 'counts': dict(run.counts),
                          'duration_s': run.duration_s}
        state = run['state']
        last = state.records[-1]
        summary['bag']['final_state'] = {'time_s': last.time_s, 'soc': last.soc,
                                         'fuel_g': last.fuel_g, 'v_m_s': last.v_m_s,
                                         'missed_commands': last.missed_commands,
                                         'rejected_commands': last.rejected_commands}
    except Exception as exc:  # the summary reports what went wrong instead of failing
        summary['bag'] = {'path': str(bag), 'error': str(exc)}
    return summary


def _print_run(r: GraphRun, title: str = '') -> None:
    plan = r.summary.get('plan', {})
    plant = r.summary.get('plant', {})
    bag = r.summary.get('bag', {})
    final = bag.get('final_state', {})
    print(f'run_graph: {title}route {"completed" if r.completed else "NOT completed"} in '
          f'{r.wall_s:.1f} s wall')
    if plan:
        what = 'ECMS forecast' if plan.get('controller') == 'ecms' else 'DP'
        print(f"  plan ({what}):  cost {plan['total_cost_g']:.2f} g, fuel {plan['fuel_g']:.2f} g, "
              f"{plan['km_per_l']:.2f} km/L, SoC {plan['soc_initial']:.4f} -> "
              f"{plan['soc_final']:.4f}, solved in {plan['solve_seconds']:.2f} s "
              f"({plan.get('formulation', 'paper')} formulation)")
        for d in plan.get('deficit_steps', [])[:10]:
            print(f"  beyond the vehicle at step {d['step']}: route "
                  f"{d['route_speed_m_s']:.2f} m/s, achievable {d['achievable_speed_m_s']:.2f} m/s")
    if final:
        print(f"  plant:      fuel {final['fuel_g']:.2f} g, SoC {final['soc']:.4f}, "
              f"missed {final['missed_commands']}, rejected {final['rejected_commands']}, "
              f"engine starts {plant.get('engine_starts', '?')}")
    if plant:
        print(f"  real time:  {plant.get('real_time_factor', 0):.1f}x, published "
              f"{plant.get('published', {})}")
    if 'counts' in bag:
        print(f"  bag {bag['path']}: {sum(bag['counts'].values())} messages "
              f"{bag['counts']}")
    elif 'error' in bag:
        print(f"  bag: {bag['error']}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=(__doc__ or '').split('\n\n')[0])
    p.add_argument('--route', default='nedc')
    p.add_argument('--case', type=int, default=2, choices=(1, 2, 3, 4))
    p.add_argument('--model', default=None, choices=('exact', 'baseline'),
                   help='planner model (default exact); not with --compare')
    p.add_argument('--compare', action='store_true',
                   help='run the route with model exact, then baseline, into OUT/exact and '
                   'OUT/baseline, and write the hev-compare report into OUT/report')
    p.add_argument('--pacing', default='lockstep', choices=('lockstep', 'realtime'))
    p.add_argument('--real-time-factor', type=float, default=1.0)
    p.add_argument('--soc0', type=float, default=0.6)
    p.add_argument('--namespace', default='/hev', type=_namespace_arg,
                   help='the nodes and their topics (the standard remap -r __ns:=NAMESPACE)')
    p.add_argument('--storage', default='mcap', choices=('mcap', 'sqlite3'))
    p.add_argument('--vehicle', default='', help='vehicle parameter YAML')
    p.add_argument('--out', type=Path, default=Path('out/run'))
    p.add_argument('--overwrite', action='store_true', help='replace an existing bag in --out')
    p.add_argument('--domain-id', type=int, default=None)
    p.add_argument('--namespaced-clock', action='store_true',
                   help='remap /clock to NAMESPACE/clock (several graphs on one domain)')
    p.add_argument('--timeout', type=float, default=1800.0, help='wall seconds, at most')
    p.add_argument('--formulation', default='drivable', choices=('drivable', 'paper'),
                   help='the planner DP formulation (default drivable)')
    p.add_argument('--infeasible', default='error', choices=('error', 'best-effort'),
                   help='steps beyond the vehicle: planner exits 2, or drives the closest route')
    p.add_argument('--controller', default='planner', choices=CONTROLLERS,
                   help='what commands the plant: the DP planner (default) or the adaptive '
                   'ECMS node; not with --compare')
    p.add_argument('--with-ecms', action='store_true',
                   help='with --compare: a third run with the ECMS into OUT/ecms, in the report')
    args = p.parse_args(argv)
    if args.compare and args.model is not None:
        p.error('--compare runs both models; leave out --model')
    if args.compare and args.controller != 'planner':
        p.error('--compare runs the planner; add the ECMS with --with-ecms')
    if args.with_ecms and not args.compare:
        p.error('--with-ecms goes with --compare; one ECMS run is --controller ecms')
    try:
        return _main(args)
    except SystemExit as exc:
        if isinstance(exc.code, str):      # a launcher error: one line, exit code 2
            print(exc.code, file=sys.stderr)
            return 2
        raise


def _main(args: argparse.Namespace) -> int:
    env = dict(os.environ)
    if args.domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(args.domain_id)
    if args.compare:
        c = run_comparison(args.route, args.case, args.pacing, args.out, args.namespace,
                           args.soc0, args.storage, args.real_time_factor, args.timeout,
                           args.overwrite, args.vehicle, env, formulation=args.formulation,
                           infeasible=args.infeasible, with_ecms=args.with_ecms)
        if c.report is None:
            print(f'run_graph: no report: hev-compare exited with code {c.compare_rc}')
        else:
            print(f'run_graph: report {c.report}')
        return 0 if c.ok else 1
    r = run_graph(args.route, args.case, args.model or 'exact', args.pacing, args.out,
                  args.namespace, args.soc0, args.storage, args.real_time_factor, args.timeout,
                  args.overwrite, args.vehicle, env, namespaced_clock=args.namespaced_clock,
                  formulation=args.formulation, infeasible=args.infeasible,
                  controller=args.controller)
    _print_run(r)
    return 0 if r.completed and 'counts' in r.summary.get('bag', {}) else 1

