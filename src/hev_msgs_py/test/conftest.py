"""Shared fixtures and sample records of the hev_msgs_py tests."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from hev_msgs_py.domains import run_domain
from hev_msgs_py.schemas import (
    Mode,
    PlannedTrajectory,
    PlantState,
    PowertrainCommand,
    Record,
    clutches_of,
)

TEST_DOMAIN_ID = run_domain(77)
"""ROS_DOMAIN_ID of the live tests of this package (other packages pick their own)."""


def sample_state(**over: Any) -> PlantState:
    """A valid PlantState in power-split mode with non-trivial values."""
    c1, c2 = clutches_of(Mode.SPLIT)
    kw: dict[str, Any] = dict(
        time_s=12.0, v_m_s=8.25, omega_e_rad_s=157.08, omega_g_rad_s=-210.5,
        omega_m_rad_s=412.0, tau_e_nm=95.5, tau_g_nm=-32.25, tau_m_nm=41.0, tau_b_nm=0.0,
        soc=0.6125, p_batt_w=-1520.0, fuel_rate_g_s=1.375, fuel_g=15.5, mode=Mode.SPLIT,
        u_c1=c1, u_c2=c2, clutch_loss_j=210.0, step_index=12, rejected_commands=3,
        missed_commands=1, rejected_bad_schema=1, rejected_nonfinite=1, rejected_bad_clutch=1,
        rejected_torque_limit=0, rejected_stale_step=0,
    )
    kw.update(over)
    return PlantState(**kw)


def sample_command(**over: Any) -> PowertrainCommand:
    """A valid PowertrainCommand in parallel mode."""
    kw: dict[str, Any] = dict(
        step_index=7, u_c1=1, u_c2=1, tau_e_nm=80.0, omega_e_ref_rad_s=0.0, tau_g_nm=-5.5,
        tau_m_nm=20.0, tau_b_nm=12.5,
    )
    kw.update(over)
    return PowertrainCommand(**kw)


def sample_plan(n: int = 5) -> PlannedTrajectory:
    """A valid n-step PlannedTrajectory with every mode present."""
    k = np.arange(n, dtype=float)
    return PlannedTrajectory.from_columns(
        dt_s=1.0, case_code=3, model_code=1, soc0=0.6, total_cost_g=42.5,
        time_s=k, mode=k % 3, tau_e_nm=10.0 * k, omega_e_rad_s=100.0 + k,
        tau_m_nm=-k, tau_g_nm=0.5 * k, tau_b_nm=np.zeros(n), soc=0.6 - 0.01 * k,
        cost_g=k / 4.0, v_m_s=2.0 * k,
    )


def samples() -> list[Record]:
    """One sample of every schema."""
    plan = sample_plan()
    return [sample_state(), sample_command(), plan.point(2), plan]


@pytest.fixture
def ros_env(monkeypatch: pytest.MonkeyPatch) -> Iterator[int]:
    """Environment for a process that starts rclpy: own domain id, localhost discovery."""
    monkeypatch.setenv('ROS_DOMAIN_ID', str(TEST_DOMAIN_ID))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.delenv('ROS_STATIC_PEERS', raising=False)
    yield TEST_DOMAIN_ID
