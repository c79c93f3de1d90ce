"""ROS conventions a ROS user expects: ``-r __ns:=/car1`` moves every node and its topics
(domain 40, localhost). ``--help`` on every executable: tests/test_workspace.py."""

from __future__ import annotations

import subprocess

from faultkit import env_for, executable, write_route

from hev_bringup.graph import run_graph

NS = '/car1'


def test_namespace_remap_moves_nodes_and_topics(tmp_path):
    """The launcher starts its three nodes with the standard remap ``-r __ns:=/car1``: the
    node names (their loggers) and every topic of the bag are in /car1; replay with
    ``-r __ns:=/car2`` publishes the recorded /car1 topics under /car2."""
    env = env_for(40)
    route = write_route(tmp_path / 'route.csv', 40)
    r = run_graph(route=str(route), case=1, out=tmp_path / 'run', namespace=NS,
                  timeout_s=240.0, env=env, quiet=True, formulation='paper')
    assert r.completed, (r.out / 'plant.log').read_text()[-2000:]
    for log, node in (('plant', 'plant'), ('planner', 'planner'), ('recorder', 'hev_recorder')):
        text = (r.out / f'{log}.log').read_text()
        assert f'[car1.{node}]:' in text, text[:500]    # the node is /car1/<name>
    counts = r.summary['bag']['counts']
    assert set(counts) == {f'{NS}/{k}' for k in ('state', 'command', 'plan', 'soc', 'speed',
                                                 'route_done')} | {'/clock'}, counts
    assert counts[f'{NS}/state'] == r.summary['plant']['published']['state']
    proc = subprocess.run(
        [str(executable('hev_sim_node', 'replay')), '--ros-args', '-r', '__ns:=/car2',
         '-p', f'bag:={r.bag}', '-p', 'rate:=0.0', '-p', 'wait_for_subscribers_s:=0.0'],
        env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert f'/car2/state: {counts[f"{NS}/state"]}' in proc.stderr, proc.stderr[-2000:]
    assert '[car2.hev_replay]' in proc.stderr
