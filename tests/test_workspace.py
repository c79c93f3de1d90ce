"""The workspace layout: ament index, installed executables, the environment script."""

from __future__ import annotations

import os
import re
import subprocess
from importlib import metadata
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix, get_package_share_directory

from conftest import PACKAGES, ROOT


@pytest.mark.parametrize('package', PACKAGES)
def test_ament_index_finds_package(package):
    prefix = Path(get_package_prefix(package))
    assert prefix == ROOT / 'install' / package
    share = Path(get_package_share_directory(package))
    assert (share / 'package.xml').is_file()
    marker = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / package
    assert marker.is_file()


@pytest.mark.parametrize('package', PACKAGES)
def test_console_scripts_installed_in_lib(package):
    """Every console script has its wrapper where ``ros2 run`` looks, and its entry point
    loads (a dangling ``module:function`` fails here, not in a user's shell)."""
    eps = [ep for ep in metadata.distribution(package).entry_points
           if ep.group == 'console_scripts']
    lib = ROOT / 'install' / package / 'lib' / package
    for ep in eps:
        exe = lib / ep.name
        assert exe.is_file(), f'{exe} missing: `ros2 run {package} {ep.name}` would fail'
        assert os.access(exe, os.X_OK), f'{exe} is not executable'
        assert callable(ep.load()), f'{ep.name} = {ep.value} does not load'


NODE_EXECUTABLES = (('hev_sim_node', 'plant'), ('hev_dp_planner', 'planner'),
                    ('hev_sim_node', 'recorder'), ('hev_sim_node', 'replay'))


@pytest.mark.parametrize('package, name', NODE_EXECUTABLES)
def test_node_help_prints_usage_and_parameters_and_exits_0(package, name, env_sh, tmp_path):
    """``--help`` starts nothing (no recording, no 'bag: required'): usage, every parameter."""
    proc = subprocess.run([name, '--help'], env=env_sh, cwd=tmp_path, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f'usage: {name} '), proc.stdout
    assert '__ns:=' in proc.stdout and 'parameters' in proc.stdout
    assert list(tmp_path.iterdir()) == []                # nothing written (no bag)


def test_env_script_puts_tools_on_path_and_the_venv_on_the_ament_index(env_sh, tmp_path):
    """After sourcing env.sh: hev-dp and hev-compare by name, and the ROS wheels' packages
    (std_msgs) in the ament index that ``ros2 interface show`` reads."""
    for tool in ('hev-dp', 'hev-compare'):
        proc = subprocess.run(['bash', '-c', f'. "{ROOT}/scripts/env.sh" && {tool} --help'],
                              cwd=tmp_path, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.startswith(f'usage: {tool}'), proc.stdout
    prefixes = env_sh['AMENT_PREFIX_PATH'].split(':')
    assert env_sh['HEV_VENV'] in prefixes
    assert prefixes.index(str(ROOT / 'install' / 'hev_sim_node')) < prefixes.index(
        env_sh['HEV_VENV'])                              # the workspace first
    python = str(Path(env_sh['HEV_VENV']) / 'bin' / 'python')
    probe = ('from ament_index_python.packages import get_package_share_directory as s; '
             'print(s("std_msgs"))')
    out = subprocess.run([python, '-c', probe], env=env_sh, check=True, capture_output=True,
                         text=True).stdout.strip()
    assert Path(out, 'msg', 'Float64MultiArray.msg').is_file(), out


def test_vehicle_file_installed_in_share():
    share = Path(get_package_share_directory('hev_sim_node'))
    assert (share / 'config' / 'paper_prototype.yaml').is_file()


def test_env_script_sets_ros_environment(env_sh):
    venv = Path(env_sh['HEV_VENV'])
    ld = env_sh['LD_LIBRARY_PATH'].split(':')
    assert str(venv / 'lib') in ld
    libs = sorted(venv.glob('lib/python3*/site-packages/ros_*.libs'))
    assert libs, 'no ros_*.libs folders in the venv'
    for folder in libs:
        assert str(folder) in ld, f'{folder} missing from LD_LIBRARY_PATH'
    assert env_sh['_ROS_WHEELS_BOOTSTRAP_COMPLETE'] == '1'
    assert env_sh['RMW_IMPLEMENTATION'] == 'rmw_fastrtps_cpp'
    assert env_sh['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'


def test_venv_python_does_not_reexec(env_sh):
    """With env.sh the wheels' bootstrapper leaves the process alone; without it, it re-execs."""
    probe = 'import os, rclpy; print(os.environ.get("LD_LIBRARY_PATH", ""))'
    python = str(Path(env_sh['HEV_VENV']) / 'bin' / 'python')
    out = subprocess.run([python, '-c', probe], env=env_sh, check=True,
                         capture_output=True, text=True).stdout.strip()
    assert out == env_sh['LD_LIBRARY_PATH'], 'the interpreter was re-executed with a new path'
    bare = {k: v for k, v in env_sh.items()
            if k not in ('_ROS_WHEELS_BOOTSTRAP_COMPLETE', 'LD_LIBRARY_PATH')}
    out = subprocess.run([python, '-c', 'import os; print(os.environ.get('
                          '"_ROS_WHEELS_BOOTSTRAP_COMPLETE"))'],
                         env=bare, check=True, capture_output=True, text=True).stdout.strip()
    assert out == '1', 'expected the bootstrapper to re-exec a bare interpreter'


def test_colcon_meta_is_read(root):
    """colcon.meta's per-package pytest arguments reach colcon (colcon-metadata)."""
    import json
    meta = json.loads((root / 'colcon.meta').read_text())
    for package in PACKAGES:
        assert '--durations=5' in meta['names'][package]['pytest-args']
    log = root / 'log' / 'latest_test'
    if not log.exists():
        pytest.skip('colcon test has not run in this workspace')
    text = ''.join(p.read_text(errors='replace') for p in log.rglob('*.log'))
    assert '--durations=5' in text, 'colcon test did not pass the colcon.meta pytest-args'


def test_the_launcher_is_imported_from_its_package_not_by_path(root):
    """The launcher is ``hev_bringup.graph`` (installed); no file puts launch_scripts/ on
    sys.path or imports the script as a module, and the script itself only calls main()."""
    offenders = []
    for folder in ('tests', 'benchmarks', 'launch_scripts', 'src', 'scripts'):
        for path in sorted((root / folder).rglob('*.py')):
            for n, line in enumerate(path.read_text().splitlines(), 1):
                code = line.split('#', 1)[0]
                if re.search(r'sys\.path\.(insert|append)\(.*launch_scripts', code) or \
                        code.lstrip().startswith(('from run_graph ', 'import run_graph')):
                    offenders.append(f'{path.relative_to(root)}:{n}: {line.strip()}')
    assert offenders == []
    script = (root / 'launch_scripts' / 'run_graph.py').read_text()
    assert 'from hev_bringup.graph import main' in script and len(script.splitlines()) < 30
