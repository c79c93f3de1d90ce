"""A route beyond the prototype's power, end to end through the graph with
``infeasible:=best-effort``: the planner plans the closest achievable route, lists the steps
that fall short, and the plant follows as closely as it can (maximum tractive effort)."""

from __future__ import annotations

import numpy as np

from faultkit import env_for

from hev_bringup.graph import run_graph
from hev_sim_node.bag.bagio import read_bag


def _write_route(path):
    t = np.arange(0.0, 121.0)
    v = np.zeros_like(t)
    v[5:15] = np.linspace(0.0, 40.0, 10)          # 0 to 144 km/h in 9 s: beyond the vehicle
    v[15:40] = 40.0
    v[40:50] = np.linspace(40.0, 15.0, 10)
    v[50:100] = 15.0
    v[100:110] = np.linspace(15.0, 0.0, 10)
    path.write_text('time_s,speed_mps\n' + ''.join(f'{a:g},{b:.6f}\n' for a, b in zip(t, v)))
    return v


def test_route_beyond_the_vehicle_runs_with_best_effort(tmp_path):
    route = tmp_path / 'too_fast.csv'
    v_route = _write_route(route)
    r = run_graph(route=str(route), case=1, out=tmp_path / 'run', namespace='/beyond',
                  timeout_s=300.0, env=env_for(34), quiet=True, infeasible='best-effort',
                  soc0=0.7)
    assert r.completed, (r.out / 'planner.log').read_text()[-2000:]
    plan = r.summary['plan']
    deficits = plan['deficit_steps']
    assert deficits and deficits[0]['step'] == 5
    assert all(d['achievable_speed_m_s'] < d['route_speed_m_s'] for d in deficits)
    plant = r.summary['plant']
    assert plant['missed_commands'] == 0 and plant['rejected_commands'] == 0
    # the plant falls short of the route where the plan says it must, and no more than
    # the vehicle's start-up adds to the achievable route there
    states = read_bag(r.bag, topics=['state'])['state'].records
    v_end = {int(round(s.time_s)): s.v_m_s for s in states}
    for d in deficits[:5]:
        k1 = d['step'] + 1
        assert v_end[k1] < v_route[k1]
        assert v_end[k1] > d['achievable_speed_m_s'] - 2.0
    # the planner's log names the steps beyond the vehicle
    assert 'is beyond the vehicle' in (r.out / 'planner.log').read_text()
