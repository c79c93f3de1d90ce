"""PNG figures of a DP solution, laid out like the paper's Figures 4-8."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hev_sim_node.model.dynamics import Mode, clutches_of  # noqa: E402
from hev_sim_node.model.limited_demand import machine_speeds_rad_s  # noqa: E402
from hev_sim_node.model.params import RPM_TO_RAD_S  # noqa: E402

from hev_dp_planner.plan.planning import PlanResult  # noqa: E402

__all__ = ['write_plan_figures']


def _title(r: PlanResult) -> str:
    case = f'case {r.case}' if r.case is not None else 'custom grid'
    return f'{r.cycle_name}, {case}, {r.model} model'


def write_plan_figures(r: PlanResult, folder: Path) -> list[Path]:
    """Write clutches.png, torques.png, speeds.png and soc_cost.png; returns the paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    t = r.time_s
    paths: list[Path] = []
    d = r.problem.params.driveline
    v = r.v_m_s[:-1]

    # Figures 4-5: clutch operations
    fig, ax = plt.subplots(3, 1, figsize=(10, 5.5), sharex=True)
    c1 = np.array([clutches_of(Mode(int(m)))[0] for m in r.mode])
    c2 = np.array([clutches_of(Mode(int(m)))[1] for m in r.mode])
    ax[0].step(t, r.v_m_s[:-1] * 3.6, where='post', color='k')
    ax[0].set_ylabel('route (km/h)')
    ax[1].step(t, c1, where='post', color='tab:blue')
    ax[1].set_ylabel('u_c1')
    ax[1].set_yticks([0, 1])
    ax[2].step(t, c2, where='post', color='tab:orange')
    ax[2].set_ylabel('u_c2')
    ax[2].set_yticks([0, 1])
    ax[2].set_xlabel('time (s)')
    ax[0].set_title(f'Clutch operations: {_title(r)}  (EV (0,0), parallel (1,1), split (0,1))')
    paths.append(_save(fig, folder / 'clutches.png'))

    # Figure 6: torques
    fig, ax = plt.subplots(figsize=(10, 4.5))
    ax.plot(t, r.tau_e_nm, label='engine tau_e')
    ax.plot(t, r.tau_m_nm, label='motor tau_m')
    ax.plot(t, r.tau_g_nm, label='generator tau_g')
    ax.plot(t, -r.tau_b_nm / (d.g_f), label='brake -tau_B / g_f', alpha=0.6)
    ax.set_xlabel('time (s)')
    ax.set_ylabel('torque (Nm)')
    ax.legend(loc='upper right', fontsize=8)
    ax.set_title(f'Torques of the optimal solution: {_title(r)}')
    paths.append(_save(fig, folder / 'torques.png'))

    # Figure 7: speeds
    # MG1 and MG2 as the limited demand takes them (eqs. 15-16 on the mode's constraints)
    _, w_g, w_m = machine_speeds_rad_s(r.problem.exact, r.mode, r.omega_e_rad_s, v)
    fig, ax = plt.subplots(figsize=(10, 4.5))
    ax.plot(t, r.omega_e_rad_s / RPM_TO_RAD_S, label='engine')
    ax.plot(t, w_m / RPM_TO_RAD_S, label='motor')
    ax.plot(t, w_g / RPM_TO_RAD_S, label='generator')
    ax.set_xlabel('time (s)')
    ax.set_ylabel('speed (rpm)')
    ax.legend(loc='upper right', fontsize=8)
    ax.set_title(f'Speeds of the optimal solution: {_title(r)}')
    paths.append(_save(fig, folder / 'speeds.png'))

    # Figure 8: SoC and cumulative cost
    fig, ax = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
    ax[0].plot(np.append(t, t[-1] + r.problem.dt_s), r.soc, color='tab:green')
    lo, hi = r.soc[0] - 0.005, r.soc[0] + 0.005
    ax[0].axhspan(lo, hi, color='tab:green', alpha=0.15, label='terminal window')
    ax[0].set_ylabel('SoC')
    ax[0].legend(loc='lower left', fontsize=8)
    ax[1].plot(t, np.cumsum(r.cost_g), label='total cost')
    ax[1].plot(t, np.cumsum(r.fuel_g), label='fuel', linestyle='--')
    ax[1].set_ylabel('cumulative (g)')
    ax[1].set_xlabel('time (s)')
    ax[1].legend(loc='upper left', fontsize=8)
    ax[0].set_title(f'SoC and cost: {_title(r)}; total {r.total_cost_g:.1f} g, '
                    f'{r.km_per_l:.1f} km/L')
    paths.append(_save(fig, folder / 'soc_cost.png'))
    return paths


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
