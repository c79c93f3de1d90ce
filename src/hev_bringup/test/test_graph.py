"""hev_bringup.graph without starting a node: command lines, routes, environments, bad input.

The graphs themselves run in the workspace tests (tests/test_node_graph.py and others).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix

from hev_bringup.graph import GraphSpec, domain_env, executable, main, write_route


def test_write_route_is_a_trapezoid(tmp_path: Path) -> None:
    path = write_route(tmp_path / 'route.csv', 60, cruise_kmh=40.0)
    lines = path.read_text().splitlines()
    assert lines[:2] == ['# trapezoid route', 'time_s,speed_kmh']
    rows = [tuple(float(x) for x in line.split(',')) for line in lines[2:]]
    assert [t for t, _ in rows] == [float(t) for t in range(61)]
    speeds = [v for _, v in rows]
    assert speeds[0] == 0.0 and speeds[-1] == 0.0 and max(speeds) == 40.0
    assert speeds[15:46] == [40.0] * 31


def test_commands_start_the_installed_executables_under_the_namespace(tmp_path: Path) -> None:
    spec = GraphSpec(route='nedc', namespace='/car1', out=tmp_path / 'run', soc0=0.55)
    for node, package, exe in (('plant', 'hev_sim_node', 'plant'),
                               ('recorder', 'hev_sim_node', 'recorder'),
                               ('planner', 'hev_dp_planner', 'planner')):
        cmd = spec.command(node)
        assert cmd[0] == str(Path(get_package_prefix(package)) / 'lib' / package / exe)
        assert cmd[1:4] == ['--ros-args', '-r', '__ns:=/car1']
    assert f'output:={tmp_path / "run" / "bag"}' in spec.command('recorder')
    assert 'soc0:=0.55' in spec.command('planner') and 'soc0:=0.55' in spec.command('plant')
    ecms = GraphSpec(controller='ecms', out=tmp_path / 'run').command('planner')
    assert Path(ecms[0]).name == 'ecms' and not any('infeasible' in a for a in ecms)
    clock = GraphSpec(namespace='/veh1', namespaced_clock=True, out=tmp_path).command('plant')
    assert clock[4:6] == ['-r', '/clock:=/veh1/clock']
    with pytest.raises(ValueError, match='node .replay.'):
        spec.command('replay')
    with pytest.raises(ValueError, match='controller'):
        GraphSpec(controller='pid', out=tmp_path).command('planner')


def test_executable_of_a_missing_package_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match="package 'no_such_package' not found"):
        executable('no_such_package', 'plant')
    with pytest.raises(SystemExit, match='is missing: rebuild'):
        executable('hev_sim_node', 'no_such_executable')


def test_domain_env_is_local_and_own() -> None:
    env = domain_env(77, {'ROS_STATIC_PEERS': '10.0.0.1', 'PATH': '/bin'}, EXTRA='1')
    assert env == {'ROS_DOMAIN_ID': '77', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
                   'PATH': '/bin', 'EXTRA': '1'}


def test_environment_keeps_ros_logs_under_out(tmp_path: Path) -> None:
    spec = GraphSpec(out=tmp_path / 'run')
    env = spec.environment({'PATH': '/bin'})
    assert env['ROS_LOG_DIR'] == str(tmp_path / 'run' / 'ros_log')
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert spec.environment({'ROS_LOG_DIR': '/x'})['ROS_LOG_DIR'] == '/x'


@pytest.mark.parametrize('argv', [['--compare', '--model', 'exact'],
                                  ['--compare', '--controller', 'ecms'],
                                  ['--with-ecms'],
                                  ['--namespace', 'not a namespace'],
                                  ['--case', '7']])
def test_bad_arguments_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert 'error:' in capsys.readouterr().err


def test_existing_bag_is_refused_before_anything_starts(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / 'out' / 'bag'
    bag.mkdir(parents=True)
    (bag / 'metadata.yaml').write_text('x')
    assert main(['--route', 'nedc', '--out', str(tmp_path / 'out')]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and 'exists already' in err[0] and '--overwrite' in err[0]
    assert sorted(p.name for p in (tmp_path / 'out').iterdir()) == ['bag']
    assert (bag / 'metadata.yaml').read_text() == 'x'
