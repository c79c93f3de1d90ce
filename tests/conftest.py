"""Shared fixtures of the workspace tests (run after `colcon build`, with scripts/env.sh)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ('hev_msgs_py', 'hev_sim_node', 'hev_dp_planner', 'hev_bringup')


def sourced_env() -> dict[str, str]:
    """The environment scripts/env.sh produces, read from a clean bash."""
    out = subprocess.run(
        ['bash', '-c', f'. "{ROOT}/scripts/env.sh" && env -0'],
        check=True, capture_output=True, env={k: v for k, v in os.environ.items()
                                             if k not in ('LD_LIBRARY_PATH',
                                                          '_ROS_WHEELS_BOOTSTRAP_COMPLETE')})
    pairs = (item.split('=', 1) for item in out.stdout.decode().split('\0') if '=' in item)
    return dict(pairs)


@pytest.fixture(scope='session')
def root() -> Path:
    return ROOT


@pytest.fixture(scope='session')
def env_sh() -> dict[str, str]:
    return sourced_env()
