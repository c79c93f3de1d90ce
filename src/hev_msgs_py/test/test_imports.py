"""The ROS-free modules stay ROS-free (checked in a fresh interpreter)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import hev_msgs_py

ROOT = str(Path(hev_msgs_py.__file__).resolve().parent.parent)

PROBE = '''
import sys, importlib
importlib.import_module({module!r})
roots = {{m.split('.')[0] for m in sys.modules}}
loaded = sorted(roots & {{'rclpy', 'std_msgs', 'rosidl_parser'}})
print(','.join(loaded))
'''


def _loaded(module: str) -> set[str]:
    env = dict(os.environ)
    env['PYTHONPATH'] = ROOT + os.pathsep + env.get('PYTHONPATH', '')
    out = subprocess.run(
        [sys.executable, '-c', PROBE.format(module=module)],
        env=env, capture_output=True, text=True, timeout=60, check=True,
    ).stdout.strip()
    return set(filter(None, out.split(',')))


@pytest.mark.parametrize(
    'module', ['hev_msgs_py', 'hev_msgs_py.errors', 'hev_msgs_py.schemas', 'hev_msgs_py.topics']
)
def test_ros_free(module: str) -> None:
    assert _loaded(module) == set()


def test_package_init_is_light() -> None:
    env = dict(os.environ)
    env['PYTHONPATH'] = ROOT + os.pathsep + env.get('PYTHONPATH', '')
    out = subprocess.run(
        [sys.executable, '-c', 'import sys, hev_msgs_py; print("numpy" in sys.modules)'],
        env=env, capture_output=True, text=True, timeout=60, check=True,
    ).stdout.strip()
    assert out == 'False'


def test_convert_imports_std_msgs_but_not_rclpy() -> None:
    assert 'rclpy' not in _loaded('hev_msgs_py.convert')
    assert 'std_msgs' in _loaded('hev_msgs_py.convert')
