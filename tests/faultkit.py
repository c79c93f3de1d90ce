"""Helpers of the fault and hygiene tests: environments, routes, a state watcher, controllers.

Every process that starts rclpy runs with localhost discovery and the ROS domain its test
chose (80-99 for these tests). Waits are bounded; processes are stopped by PID.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable

from hev_msgs_py.domains import run_domain

from hev_bringup.graph import (  # noqa: F401
    GraphSpec, domain_env, executable, start_graph, start_node, stop_process, wait_planner_done,
    write_route)

__all__ = ['GraphSpec', 'executable', 'start_graph', 'start_node', 'stop_process', 'env_for',
           'write_route', 'wait_for', 'log_lines', 'stop_all', 'read_json', 'Watch', 'pause',
           'resume', 'start_controller', 'controller_report', 'recovered_until_s',
           'wait_planner_done']

STATE_FIELDS = 25
"""PlantState@1 field count; the indices below follow the README's table."""
I_TIME, I_V, I_MODE, I_STEP, I_MISSED = 0, 1, 13, 17, 19


def env_for(domain: int, **extra: str) -> dict[str, str]:
    """The test's environment on its own ROS domain (test number ``domain``, shifted for
    this run: :func:`hev_msgs_py.domains.run_domain`), localhost discovery, ROS logs kept out
    of the home folder."""
    return domain_env(run_domain(domain), PYTHONUNBUFFERED='1', **extra)


def wait_for(cond: Callable[[], bool], what: str, timeout_s: float,
             procs: dict[str, subprocess.Popen] | None = None, poll_s: float = 0.05) -> None:
    """Wait until ``cond()``; fail after ``timeout_s`` or when one of ``procs`` exits."""
    deadline = time.monotonic() + timeout_s
    while not cond():
        for name, proc in (procs or {}).items():
            if proc.poll() is not None:
                raise AssertionError(f'{name} exited (code {proc.returncode}) while waiting '
                                     f'for {what}')
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout_s} s waiting for {what}')
        time.sleep(poll_s)


def recovered_until_s(bag: Path, scratch: Path) -> float:
    """What a SIGKILL of the recorder would leave now: the last state time of the live bag
    ``bag`` as ``bagio recover`` gets it into ``scratch`` (the bag itself is only read);
    -1.0 while nothing is readable yet."""
    from hev_sim_node.bag.bagio import BagReadError, read_bag, recover_bag
    try:
        recover_bag(bag, scratch, overwrite=True)
        t = read_bag(scratch, topics=['state'])['state'].column('time_s')
    except (BagReadError, KeyError, OSError, ValueError):
        return -1.0
    return float(t[-1]) if len(t) else -1.0


def log_lines(path: Path, pattern: str) -> list[re.Match]:
    """Every match of ``pattern`` in a log file."""
    if not path.is_file():
        return []
    return list(re.finditer(pattern, path.read_text(errors='replace')))


def stop_all(procs: dict[str, subprocess.Popen]) -> dict[str, int | None]:
    """Stop each process (SIGINT, SIGTERM, SIGKILL with bounded waits); their codes."""
    return {name: stop_process(p) for name, p in procs.items()}


def read_json(path: Path) -> dict:
    return json.loads(Path(path).read_text())


class Watch:
    """An in-test rclpy node that keeps the latest state of ``<ns>/state`` (best effort,
    keep-last 1, so it never holds the plant up), spun in a background thread."""

    def __init__(self, domain: int, namespace: str) -> None:
        self.domain = run_domain(domain)      # the test's number, as env_for shifts it
        self.namespace = namespace
        self.time_s = -1.0
        self.step = -1
        self.missed = 0                                 # the plant's missed_commands
        self.missed_seen_at: list[int] = []             # steps where the count went up
        self.count = 0
        self._stop = threading.Event()

    def __enter__(self) -> 'Watch':
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Float64MultiArray

        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=self.domain)
        self.node = rclpy.create_node('fault_test_watch', context=self.ctx)
        qos = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.BEST_EFFORT)
        self.node.create_subscription(Float64MultiArray, f'{self.namespace}/state',
                                      self._on_state, qos)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()
        return self

    def _on_state(self, msg) -> None:
        d = msg.data
        if len(d) == STATE_FIELDS:
            self.time_s, self.step = float(d[I_TIME]), int(d[I_STEP])
            if int(d[I_MISSED]) > self.missed:
                self.missed_seen_at.append(self.step)
            self.missed = int(d[I_MISSED])
            self.count += 1

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - context shut down under us
                return

    def __exit__(self, *exc) -> None:
        import rclpy
        self._stop.set()
        self.thread.join(timeout=5.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def pause(proc: subprocess.Popen) -> None:
    os.kill(proc.pid, signal.SIGSTOP)


def resume(proc: subprocess.Popen) -> None:
    os.kill(proc.pid, signal.SIGCONT)


CONTROLLER = r'''
"""A controller of its own (rclpy and std_msgs only), in one of three behaviours:

scripted  every boundary state k gets a good command (EV, tau_m 120 Nm); before it, a bad
          message from a fixed schedule (steps 1-8), and at the first boundary above 15 m/s
          a torque the motor cannot give at that speed instead of the good command
flood     a 100 Hz wall timer sends, for the latest step k seen, the commands for k, k again,
          k + 1, k - 1 (stale) and k + 50 (too far ahead): 500 commands a second
silent    a command publisher that never publishes
It prints one JSON line of what it sent, when the plant's route_done arrives (or after
its time limit).
"""
import json, math, sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy, DurabilityPolicy
from std_msgs.msg import Bool, Float64MultiArray, MultiArrayDimension

NS, MODE, LIMIT_S = sys.argv[1], sys.argv[2], float(sys.argv[3])
LABEL = 'hev_msgs_py/PowertrainCommand@1'
qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                 history=HistoryPolicy.KEEP_LAST)
latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
rclpy.init()
node = rclpy.create_node('own_controller')
pub = node.create_publisher(Float64MultiArray, NS + '/command', qos)
sent = {'good': 0, 'bad_schema': 0, 'nonfinite': 0, 'bad_clutch': 0, 'torque_rating': 0,
        'torque_at_speed': 0, 'stale': 0, 'too_far_ahead': 0, 'total': 0, 'steps': []}
latest = {'k': -1, 'v': 0.0, 't': -1.0}
done = {'flag': False}
at_speed_sent = {'flag': False}

def send(data, label=LABEL, n=None):
    m = Float64MultiArray()
    n = len(data) if n is None else n
    m.layout.dim = [MultiArrayDimension(label=label, size=n, stride=n)]
    m.data = [float(x) for x in data]
    pub.publish(m)
    sent['total'] += 1

def good(k, tau_m=120.0):
    # PowertrainCommand@1: step_index, u_c1, u_c2, tau_e, omega_e_ref, tau_g, tau_m, tau_b
    return [k, 0, 0, 0.0, 0.0, 0.0, tau_m, 0.0]

SCHEDULE = {1: ('bad_schema', lambda k: send(good(k), label='other/Thing@1')),
            2: ('bad_schema', lambda k: send(good(k)[:5])),
            3: ('nonfinite', lambda k: send([k, 0, 0, 0.0, 0.0, 0.0, math.nan, 0.0])),
            4: ('bad_clutch', lambda k: send([k, 1, 0, 0.0, 0.0, 0.0, 10.0, 0.0])),
            5: ('torque_rating', lambda k: send(good(k, 1.0e4))),
            6: ('stale', lambda k: send(good(k - 1))),
            7: ('too_far_ahead', lambda k: send(good(k + 50))),
            8: ('nonfinite', lambda k: send([k, 0, 0, math.inf, 0.0, 0.0, 1.0, 0.0]))}

def on_state(msg):
    d = msg.data
    t, v, k = d[0], d[1], int(d[17])
    latest.update(k=k, v=v, t=t)
    if MODE != 'scripted' or abs(t - k) > 1e-6:
        return
    if k in SCHEDULE:
        kind, action = SCHEDULE[k]
        action(k)
        sent[kind] += 1
    if v > 15.0 and not at_speed_sent['flag']:
        at_speed_sent['flag'] = True
        send(good(k, 207.0))            # within the rating, beyond the limit at this speed
        sent['torque_at_speed'] += 1
        sent['steps'].append(k)
        return
    send(good(k))
    sent['good'] += 1

def flood():
    k = latest['k']
    if k < 0:
        return
    for step, kind in ((k, 'good'), (k, 'good'), (k + 1, 'good'), (k - 1, 'stale'),
                       (k + 50, 'too_far_ahead')):
        if step >= 0:
            send(good(step, 20.0))
            sent[kind] += 1

# subscribe to the state (the plant starts once it has) only when this publisher has
# matched the plant's and the recorder's command subscriptions: what it sends is recorded
match_deadline = time.monotonic() + LIMIT_S
while rclpy.ok() and pub.get_subscription_count() < 2 and time.monotonic() < match_deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
node.create_subscription(Float64MultiArray, NS + '/state', on_state, qos)
node.create_subscription(Bool, NS + '/route_done', lambda m: done.update(flag=bool(m.data)),
                         latched)
if MODE == 'flood':
    node.create_timer(0.01, flood)
deadline = time.monotonic() + LIMIT_S
while rclpy.ok() and not done['flag'] and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.01)
pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
print(json.dumps(sent), flush=True)
node.destroy_node()
rclpy.try_shutdown()
'''


def start_controller(tmp: Path, namespace: str, mode: str, limit_s: float,
                     env: dict[str, str]) -> subprocess.Popen:
    """The controller script above as its own process (stdout: one JSON line at the end)."""
    script = tmp / 'controller.py'
    script.write_text(CONTROLLER)
    return subprocess.Popen([sys.executable, str(script), namespace, mode, str(limit_s)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


def controller_report(proc: subprocess.Popen, timeout_s: float) -> dict:
    """Wait for the controller (bounded) and parse its JSON line."""
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        stop_process(proc)
        out, err = proc.communicate(timeout=10)
    lines = [x for x in out.splitlines() if x.startswith('{')]
    if not lines:
        raise AssertionError(f'controller printed no report (code {proc.returncode}): '
                             f'{err[-2000:]}')
    return json.loads(lines[-1])
