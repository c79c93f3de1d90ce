"""End to end: plant, planner and recorder as real processes over Fast DDS (localhost only).

Also a third-party controller written with rclpy and std_msgs alone drives the plant.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from faultkit import env_for

from hev_bringup.graph import executable, run_graph, stop_process
from hev_sim_node.bag.bagio import read_bag
from hev_sim_node.model.cycles import get_cycle


@pytest.fixture(scope='module')
def graph_run(tmp_path_factory):
    """Japan 10-15 mode (660 s) in lockstep through the whole graph, recorded."""
    out = tmp_path_factory.mktemp('graph') / 'run'
    run = run_graph(route='japan_10_15', case=2, model='exact', pacing='lockstep', out=out,
                    namespace='/e2e', timeout_s=600.0, env=env_for(31), quiet=True)
    return run


def test_route_completes_and_every_message_is_recorded(graph_run):
    r = graph_run
    assert r.completed, (r.out / 'plant.log').read_text()[-2000:]
    assert r.plant_rc == 0 and r.recorder_rc == 0
    counts = r.summary['bag']['counts']
    published = r.summary['plant']['published']
    assert counts['/e2e/state'] == published['state'] == 6601
    assert counts['/e2e/soc'] == published['soc']
    assert counts['/e2e/speed'] == published['speed']
    assert counts['/clock'] == published['clock']
    # one command per step; the planner sends the same command again only when the plant
    # re-offers a state it got no answer to within 0.5 s (possible on a loaded machine)
    cmds = read_bag(r.bag, topics=['command'])['command']
    steps = [c.step_index for c in cmds.records]
    assert sorted(set(steps)) == list(range(660))
    first = {}
    for c in cmds.records:
        assert first.setdefault(c.step_index, c) == c, c     # a re-send is the same command
    assert counts['/e2e/command'] == len(steps) >= 660
    assert counts['/e2e/plan'] == 1 and counts['/e2e/route_done'] == 1
    assert r.summary['plant']['missed_commands'] == 0
    assert r.summary['plant']['rejected_commands'] == 0


def test_plant_follows_route_and_plan(graph_run):
    bag = read_bag(graph_run.bag)
    state = bag['state']
    time_s = state.column('time_s')
    v = state.column('v_m_s')
    cycle = get_cycle('japan_10_15')
    err = v - np.interp(time_s, cycle.time_s, cycle.speed_m_s)
    # stated tolerance: speed within 1.0 m/s everywhere, 0.15 m/s RMS
    assert np.max(np.abs(err)) < 1.0, np.max(np.abs(err))
    assert np.sqrt(np.mean(err ** 2)) < 0.15
    plan = graph_run.summary['plan']
    final = graph_run.summary['bag']['final_state']
    # stated tolerance against the DP's forward simulation: final SoC within 0.02, fuel within
    # 20 % (the plant pays the engine starts and speed transients the DP ignores)
    assert abs(final['soc'] - plan['soc_final']) < 0.02, (final, plan)
    assert abs(final['fuel_g'] - plan['fuel_g']) < 0.20 * plan['fuel_g'], (final, plan)
    modes = set(int(m) for m in state.column('mode'))
    assert {0, 2} <= modes                                           # EV and power-split


THIRD_PARTY_CONTROLLER = r'''
"""A controller that knows only rclpy, std_msgs and the documented field orders."""
import sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

NS = sys.argv[1]
N_STEPS = int(sys.argv[2])
qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                 history=HistoryPolicy.KEEP_LAST)
rclpy.init()
node = rclpy.create_node('third_party_controller')
pub = node.create_publisher(Float64MultiArray, NS + '/command', qos)
seen = {'modes': set(), 'v': 0.0, 'steps': 0}
sent = set()

def command(k):
    # PowertrainCommand@1: step_index, u_c1, u_c2, tau_e, omega_e_ref, tau_g, tau_m, tau_b
    if k < 8:
        return [k, 0, 0, 0.0, 0.0, 0.0, 90.0, 0.0]          # EV, accelerate
    if k < 16:
        return [k, 0, 1, 0.0, 150.0, 25.0, 40.0, 0.0]       # power-split, MG1 spins the engine
    return [k, 0, 0, 0.0, 0.0, 0.0, 0.0, 400.0]             # EV, brake

def on_state(msg):
    d = msg.data
    # PlantState@1: time_s is field 0, v_m_s 1, mode 13, step_index 17
    seen['modes'].add(int(d[13]))
    seen['v'] = max(seen['v'], d[1])
    k = int(d[17])
    seen['steps'] = k
    if abs(d[0] - k) < 1e-6 and k < N_STEPS:
        m = Float64MultiArray()
        dim = MultiArrayDimension(label='hev_msgs_py/PowertrainCommand@1', size=8, stride=8)
        m.layout.dim = [dim]
        m.data = [float(x) for x in command(k)]
        pub.publish(m)

node.create_subscription(Float64MultiArray, NS + '/state', on_state, qos)
deadline = time.monotonic() + 60.0
while rclpy.ok() and seen['steps'] < N_STEPS and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.1)
print('modes', sorted(seen['modes']), 'vmax', seen['v'], 'steps', seen['steps'], flush=True)
node.destroy_node()
rclpy.try_shutdown()
'''


def test_third_party_controller_drives_plant_through_mode_switches(tmp_path):
    env = env_for(32)
    script = tmp_path / 'controller.py'
    script.write_text(THIRD_PARTY_CONTROLLER)
    plant = subprocess.Popen(
        [str(executable('hev_sim_node', 'plant')), '--ros-args', '-p', 'namespace:=/tp',
         '-p', 'route:=japan_10_15', '-p', 'min_subscribers:=1',
         '-p', f'summary_file:={tmp_path / "plant.json"}'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        ctl = subprocess.run([sys.executable, str(script), '/tp', '24'], env=env,
                             capture_output=True, text=True, timeout=90)
    finally:
        stop_process(plant)
    assert ctl.returncode == 0, ctl.stderr
    line = [x for x in ctl.stdout.splitlines() if x.startswith('modes')][-1]
    modes = eval(line.split('modes', 1)[1].split('vmax')[0])
    vmax = float(line.split('vmax')[1].split()[0])
    steps = int(line.split('steps')[1])
    assert steps >= 24
    assert 0 in modes and 2 in modes, line          # EV -> power-split -> EV
    assert vmax > 2.0, line


def test_bad_commands_do_not_stop_the_plant(tmp_path):
    """A wrong label, NaN and a (1, 0) clutch pair are rejected and counted, never fatal."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    env = env_for(33)
    os.environ['ROS_DOMAIN_ID'] = env['ROS_DOMAIN_ID']
    plant = subprocess.Popen(
        [str(executable('hev_sim_node', 'plant')), '--ros-args', '-p', 'namespace:=/bad',
         '-p', 'route:=japan_10_15', '-p', 'min_subscribers:=1', '-p', 'lockstep_timeout_s:=0.2',
         '-p', 'lockstep_start_timeout_s:=0.2'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    rclpy.init()
    node = rclpy.create_node('bad_commander')
    try:
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        pub = node.create_publisher(Float64MultiArray, '/bad/command', qos)
        last = {}
        node.create_subscription(Float64MultiArray, '/bad/state',
                                 lambda m: last.update(d=list(m.data)), qos)

        def msg(label, data):
            m = Float64MultiArray()
            m.layout.dim = [MultiArrayDimension(label=label, size=len(data), stride=len(data))]
            m.data = [float(x) for x in data]
            return m
        label = 'hev_msgs_py/PowertrainCommand@1'
        deadline = time.monotonic() + 30.0
        while 'd' not in last and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
        for m in (msg('other/Thing@1', [0] * 8), msg(label, [0, 0, 0, 0, 0, 0, float('nan'), 0]),
                  msg(label, [0, 1, 0, 0, 0, 0, 0, 0]), msg(label, [0, 0, 0])):
            pub.publish(m)
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
            d = last.get('d')
            if d and d[18] >= 4 and d[17] >= 3:
                break
        d = last['d']
        # PlantState@1: rejected_commands 18, missed 19, bad_schema 20, nonfinite 21, clutch 22
        assert d[18] >= 4 and d[20] >= 2 and d[21] >= 1 and d[22] >= 1, d
        assert d[17] >= 3, 'the plant stopped stepping'
        assert plant.poll() is None, 'the plant exited'
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        plant.send_signal(signal.SIGINT)
        try:
            plant.wait(timeout=10)
        except subprocess.TimeoutExpired:
            plant.kill()
            plant.wait(timeout=5)


def test_realtime_pacing_keeps_the_factor_and_records_everything(tmp_path):
    """Real-time pacing at 10x on a 40 s route: the plant keeps the schedule (a late tick is
    made up by the next ones, so the factor is not eroded by timer jitter), is never faster
    than asked, and holds the latest command, which the planner sends once per step."""
    from faultkit import write_route
    route = write_route(tmp_path / 'route.csv', 40)
    run = run_graph(route=str(route), case=2, pacing='realtime', real_time_factor=10.0,
                    out=tmp_path / 'run', namespace='/rt', timeout_s=120.0, env=env_for(36),
                    quiet=True)
    assert run.completed, (run.out / 'plant.log').read_text()[-2000:]
    plant, counts = run.summary['plant'], run.summary['bag']['counts']
    # the schedule by the plant's own account (4 s of wall time for 40 s): never faster than
    # asked; slower only by what it reports, the lag it gave up (realtime_given_up_s, a busy
    # machine; logged) plus at most MAX_LAG_S (0.5 s) and a tick it was still making up.
    # (The factor on an idle machine is measured by benchmarks/bench_graph.py.)
    schedule_s = plant['route_s'] / 10.0
    given_up = plant['realtime_given_up_s']
    assert plant['wall_s'] >= schedule_s - 0.03, plant
    assert plant['wall_s'] <= schedule_s + given_up + 0.5 + 0.05, plant
    assert (given_up > 0) == ('is not made up' in (run.out / 'plant.log').read_text()), plant
    assert plant['realtime_max_lag_s'] >= 0.0
    assert counts['/rt/state'] == plant['published']['state'] == 401
    assert counts['/clock'] == plant['published']['clock'] == 401
    cmds = read_bag(run.bag, topics=['command'])['command']
    assert sorted({c.step_index for c in cmds.records}) == list(range(40))
    # 100 ms of wall time per step for the planner's answer; one that comes after its step
    # ended (a busy machine) is accepted late within late_grace_s (1 s), not rejected as
    # stale, and its step counts a miss: every miss is a late command
    assert plant['rejected_commands'] == 0, plant
    assert plant['missed_commands'] == plant['late_commands'], plant
