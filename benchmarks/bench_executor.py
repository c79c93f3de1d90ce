#!/usr/bin/env python3
"""Benchmark: CPU per received message of rclpy's executors (why the nodes use the events one).

    python benchmarks/bench_executor.py [--messages 5000] [--domain-id 62]

A publisher process sends PlantState-sized ``std_msgs/Float64MultiArray`` messages (25
doubles, reliable, keep-last 1000) in bursts of ten, as the plant does per control step;
a subscriber process receives them with ``SingleThreadedExecutor`` and then with
``rclpy.experimental.EventsExecutor`` (``raw=True``, like the recorder). Prints the
subscriber's CPU time per message, the messages it received, and the ratio. Discovery stays
on localhost. Run it after ``. scripts/env.sh``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

_SUB = r'''
import sys, time, rclpy
from std_msgs.msg import Float64MultiArray
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
sys.path.insert(0, sys.argv[3])
from hev_sim_node.plant.ros_executor import make_executor
kind, n = sys.argv[1], int(sys.argv[2])
rclpy.init()
node = rclpy.create_node('bench_executor_sub')
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                 history=HistoryPolicy.KEEP_LAST)
got = [0]
node.create_subscription(Float64MultiArray, '/bench_executor',
                         lambda m: got.__setitem__(0, got[0] + 1), qos, raw=True)
ex = make_executor(kind=kind)
ex.add_node(node)
t_first = c_first = None
n_first = 0
deadline = time.monotonic() + 120.0
idle_since = time.monotonic()
last = 0
while got[0] < n and time.monotonic() < deadline:
    ex.spin_once(timeout_sec=0.05)
    if got[0] != last:
        last, idle_since = got[0], time.monotonic()
    elif t_first is not None and time.monotonic() - idle_since > 3.0:
        break
    if t_first is None and got[0]:
        t_first, c_first, n_first = time.monotonic(), time.process_time(), got[0]
cpu = time.process_time() - (c_first or 0.0)
print(f'{got[0]} {cpu / max(got[0] - n_first, 1) * 1e6:.1f} '
      f'{time.monotonic() - (t_first or 0):.2f}')
ex.shutdown(timeout_sec=1.0)
rclpy.shutdown()
'''

_PUB = r'''
import array, sys, time, rclpy
from std_msgs.msg import Float64MultiArray
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
n = int(sys.argv[1])
rclpy.init()
node = rclpy.create_node('bench_executor_pub')
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                 history=HistoryPolicy.KEEP_LAST)
pub = node.create_publisher(Float64MultiArray, '/bench_executor', qos)
deadline = time.monotonic() + 30.0
while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
    time.sleep(0.05)
time.sleep(1.0)
msg = Float64MultiArray(data=array.array('d', [1.0] * 25))
for i in range(n):
    pub.publish(msg)
    if i % 10 == 9:
        time.sleep(0.002)
time.sleep(2.0)
rclpy.try_shutdown()
'''


def _run(kind: str, n: int, env: dict[str, str], pkg_path: str) -> tuple[int, float, float]:
    sub = subprocess.Popen([sys.executable, '-c', _SUB, kind, str(n), pkg_path], env=env,
                           stdout=subprocess.PIPE, text=True)
    time.sleep(1.5)
    pub = subprocess.Popen([sys.executable, '-c', _PUB, str(n)], env=env)
    try:
        out, _ = sub.communicate(timeout=180)
        pub.wait(timeout=30)
    finally:
        for p in (sub, pub):
            if p.poll() is None:
                p.terminate()
                p.wait(timeout=10)
    got, us, wall = out.split()
    return int(got), float(us), float(wall)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--messages', type=int, default=5000)
    p.add_argument('--domain-id', type=int, default=62)
    args = p.parse_args(argv)
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    pkg_path = os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'src',
                            'hev_sim_node')
    print(f'bench_executor: {args.messages} messages of 25 float64, bursts of 10, raw=True')
    results = {}
    for kind in ('single', 'events'):
        got, us, wall = _run(kind, args.messages, env, pkg_path)
        results[kind] = us
        print(f'  {kind:7s} executor: {us:7.1f} us CPU per message, {got}/{args.messages} '
              f'received, {wall:.2f} s from the first message')
    print(f'  ratio single/events: {results["single"] / max(results["events"], 1e-9):.1f}x')
    return 0


if __name__ == '__main__':
    sys.exit(main())
