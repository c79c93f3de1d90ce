"""``report.md`` and its PNG figures for :mod:`hev_sim_node.analysis.compare` (matplotlib, Agg).

:func:`write_report` writes into one folder: ``report.md``, ``speed.png``,
``engine_speed.png``, ``torques.png``, ``modes.png``, ``soc.png``, ``fuel.png`` and, per run
and per planned mode, ``demand_<run>_<mode>.png``. Only these files are (re)written; nothing
else in the folder is touched.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .compare import (  # noqa: E402
    MODE_NAMES,
    Comparison,
    DemandAnalysis,
    DemandRow,
    RunData,
    RunMetrics,
)
from ..model.dynamics import Mode  # noqa: E402
from ..model.params import RPM_TO_RAD_S  # noqa: E402

__all__ = ['write_report']

_PALETTE = ('tab:blue', 'tab:red', 'tab:green', 'tab:purple', 'tab:orange', 'tab:brown',
            'tab:pink', 'tab:olive', 'tab:cyan', 'tab:gray')


class _Colors:
    """Run i's colour (the palette repeats beyond ten runs)."""

    def __getitem__(self, i: int) -> str:
        return _PALETTE[i % len(_PALETTE)]


_COLORS = _Colors()
_MODE_FILE = {Mode.EV: 'ev', Mode.PARALLEL: 'parallel', Mode.SPLIT: 'split'}


def _slug(text: str) -> str:
    return re.sub(r'[^A-Za-z0-9]+', '_', text).strip('_').lower() or 'run'


def _num(x: object, digits: int = 3) -> str:
    if x is None:
        return '-'
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, int):
        return str(x)
    v = float(x)  # type: ignore[arg-type]
    if math.isnan(v):
        return 'n/a'
    if math.isinf(v):
        return 'inf'
    return f'{v:.{digits}f}'


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------------------------
# figures of the runs


def _step_plan(run: RunData, name: str) -> tuple[np.ndarray, np.ndarray]:
    """A plan column as a step curve over [0, N dt]."""
    t = run.plan_column('time_s')
    y = run.plan_column(name)
    return np.append(t, t[-1] + run.dt_s), np.append(y, y[-1])


def _fig_speed(c: Comparison, out: Path) -> Path:
    fig, ax = plt.subplots(2, 1, figsize=(10, 6), sharex=True,
                           gridspec_kw={'height_ratios': [2, 1]})
    r0 = c.runs[0]
    ax[0].plot(r0.route_time_s, r0.route_v_m_s * 3.6, color='k', lw=1.0,
               label=f'route ({r0.route_source})')
    for i, (r, m) in enumerate(zip(c.runs, c.metrics)):
        t, v = r.state['time_s'], r.state['v_m_s']
        ax[0].plot(t, v * 3.6, color=_COLORS[i], lw=0.8, alpha=0.8, label=f'plant, {r.label}')
        inside = (t >= r.route_time_s[0]) & (t <= r.route_time_s[-1])
        err = (v[inside] - np.interp(t[inside], r.route_time_s, r.route_v_m_s)) * 3.6
        ax[1].plot(t[inside], err, color=_COLORS[i], lw=0.7,
                   label=f'{r.label}: RMS {m.speed_rms_error_m_s * 3.6:.3f} km/h')
    ax[0].set_ylabel('vehicle speed (km/h)')
    ax[0].legend(loc='upper left', fontsize=8)
    ax[1].axhline(0.0, color='k', lw=0.5)
    ax[1].set_ylabel('plant - route (km/h)')
    ax[1].set_xlabel('time (s)')
    ax[1].legend(loc='upper left', fontsize=8)
    ax[0].set_title('Vehicle speed against the route')
    return _save(fig, out / 'speed.png')


def _per_run_axes(n_runs: int, rows: int = 1, height: float = 3.0):
    fig, ax = plt.subplots(n_runs * rows, 1, figsize=(10, height * n_runs * rows),
                           sharex=True, squeeze=False)
    return fig, ax[:, 0]


def _fig_engine_speed(c: Comparison, out: Path) -> Path:
    fig, axes = _per_run_axes(len(c.runs))
    for ax, r, m in zip(axes, c.runs, c.metrics):
        tp, wp = _step_plan(r, 'omega_e_rad_s')
        ax.step(tp, wp / RPM_TO_RAD_S, where='post', color='k', lw=0.8, label='plan')
        ax.plot(r.state['time_s'], r.state['omega_e_rad_s'] / RPM_TO_RAD_S,
                color=_COLORS[c.runs.index(r)], lw=0.8, alpha=0.85, label='plant')
        ax.set_ylabel('engine speed (rpm)')
        ax.legend(loc='upper left', fontsize=8)
        ax.set_title(f'{r.label}: engine speed against the plan; end-of-step error RMS '
                     f'{_num(m.engine_rms_error_rpm, 1)} rpm, max '
                     f'{_num(m.engine_max_error_rpm, 1)} rpm', fontsize=10)
    axes[-1].set_xlabel('time (s)')
    return _save(fig, out / 'engine_speed.png')


def _fig_torques(c: Comparison, out: Path) -> Path:
    fig, axes = _per_run_axes(len(c.runs))
    for ax, r in zip(axes, c.runs):
        t = r.state['time_s']
        ax.plot(t, r.state['tau_e_nm'], lw=0.8, label='engine tau_e')
        ax.plot(t, r.state['tau_g_nm'], lw=0.8, label='generator MG1 tau_g')
        ax.plot(t, r.state['tau_m_nm'], lw=0.8, label='motor MG2 tau_m')
        ax.axhline(0.0, color='k', lw=0.4)
        ax.set_ylabel('torque (N m)')
        ax.legend(loc='upper right', fontsize=8)
        ax.set_title(f'{r.label}: machine torques applied by the plant', fontsize=10)
    axes[-1].set_xlabel('time (s)')
    return _save(fig, out / 'torques.png')


def _fig_modes(c: Comparison, out: Path) -> Path:
    fig, axes = _per_run_axes(len(c.runs), rows=2, height=2.2)
    for i, r in enumerate(c.runs):
        ax_m, ax_c = axes[2 * i], axes[2 * i + 1]
        t = r.state['time_s']
        tp, mp = _step_plan(r, 'mode')
        ax_m.step(t, r.state['mode'], where='pre', color=_COLORS[i], lw=1.0, label='plant')
        ax_m.step(tp, mp, where='post', color='k', lw=0.7, ls='--', label='plan')
        ax_m.set_yticks([0, 1, 2], ['EV', 'parallel', 'split'])
        ax_m.set_ylim(-0.3, 2.3)
        ax_m.legend(loc='upper right', fontsize=8)
        ax_m.set_title(f'{r.label}: mode sequence and clutches '
                       '(EV (0,0), parallel (1,1), split (0,1))', fontsize=10)
        ax_c.step(t, r.state['u_c1'] + 1.5, where='pre', color='tab:blue', label='u_c1 (+1.5)')
        ax_c.step(t, r.state['u_c2'], where='pre', color='tab:orange', label='u_c2')
        ax_c.set_yticks([0, 1, 1.5, 2.5], ['0', '1', '0', '1'])
        ax_c.set_ylim(-0.3, 2.8)
        ax_c.legend(loc='upper right', fontsize=8)
    axes[-1].set_xlabel('time (s)')
    return _save(fig, out / 'modes.png')


def _fig_soc(c: Comparison, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(10, 4))
    for i, (r, m) in enumerate(zip(c.runs, c.metrics)):
        ax.plot(r.state['time_s'], r.state['soc'], color=_COLORS[i], lw=1.0,
                label=f'{r.label}: {m.soc_initial:.4f} -> {m.soc_final:.4f}')
        tp, sp = _step_plan(r, 'soc')
        ax.plot(tp[1:], sp[:-1], color=_COLORS[i], lw=0.7, ls='--',
                label=f'{r.label}: plan (DP forward simulation)')
    m0 = c.metrics[0]
    ax.axhspan(m0.soc_initial - m0.terminal_half_width, m0.soc_initial + m0.terminal_half_width,
               color='tab:green', alpha=0.15, label='terminal window of problem (38)')
    ax.set_ylabel('SoC')
    ax.set_xlabel('time (s)')
    ax.legend(loc='lower left', fontsize=8)
    ax.set_title('Battery state of charge')
    return _save(fig, out / 'soc.png')


def _fig_fuel(c: Comparison, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(10, 4))
    for i, (r, m) in enumerate(zip(c.runs, c.metrics)):
        ax.plot(r.state['time_s'], r.state['fuel_g'], color=_COLORS[i], lw=1.0,
                label=f'{r.label}: plant, {m.fuel_g:.1f} g')
        tp = np.append(r.plan_column('time_s'), r.plan_column('time_s')[-1] + r.dt_s)
        ax.plot(tp, np.concatenate([[0.0], np.cumsum(r.plan_column('cost_g'))]),
                color=_COLORS[i], lw=0.7, ls='--',
                label=f'{r.label}: plan cost (fuel-equivalent), {r.plan_total_cost_g:.1f} g')
    ax.set_ylabel('cumulative fuel (g)')
    ax.set_xlabel('time (s)')
    ax.legend(loc='upper left', fontsize=8)
    ax.set_title('Cumulative fuel')
    return _save(fig, out / 'fuel.png')


# --------------------------------------------------------------------------------------------
# figures of the demand-torque analysis


def _fig_demand(d: DemandAnalysis, mode: Mode, out: Path) -> Path | None:
    m = d.mode == mode
    if not m.any():
        return None
    t, a = d.time_s[m], d.a_m_s2[m]
    name = MODE_NAMES[mode]
    rows = 3 if mode == Mode.SPLIT else 2
    fig, ax = plt.subplots(rows, 1, figsize=(10, 3.0 * rows))
    label = {Mode.EV: 'exact T_drive^I R_tire (30)', Mode.PARALLEL: 'exact T_drive^II R_tire (31)',
             Mode.SPLIT: 'exact T_drive2^III R_tire (32)'}[mode]
    ax[0].plot(t, d.exact_nm[m], '.', ms=3, color='tab:blue', label=label)
    ax[0].plot(t, d.baseline_nm[m], '.', ms=3, color='tab:orange',
               label='1-D tau*_drive (1)-(2)')
    ax[0].set_xlabel('time (s)')
    ax[0].set_ylabel('wheel torque (N m)')
    ax[0].legend(loc='best', fontsize=8)
    ax[0].set_title(f'{d.label}: demand torque in {name} steps of the plan ({int(m.sum())} '
                    'steps)', fontsize=10)
    sc = ax[1].scatter(a, d.difference_nm[m], s=6, c=d.v_m_s[m] * 3.6, cmap='viridis')
    fig.colorbar(sc, ax=ax[1], label='v (km/h)')
    ax[1].axhline(0.0, color='k', lw=0.4)
    ax[1].set_xlabel('route acceleration dv_d/dt (m/s^2)')
    ax[1].set_ylabel('exact - 1-D (N m)')
    if mode == Mode.SPLIT:
        e = d.engine_exact_nm[m]
        ax[2].plot(t, e, '.', ms=3, color='tab:blue',
                   label='exact T_drive1^III = a11 dw_e/dt + a12 dv/dt (engine shaft)')
        ax[2].axhline(0.0, lw=0.8, color='tab:orange', label='1-D model: no engine shaft (0)')
        ax[2].set_ylabel('engine-shaft torque (N m)')
        ax[2].set_xlabel('time (s)')
        tw = ax[2].twinx()
        tw.plot(t, d.domega_e_rad_s2[m] / RPM_TO_RAD_S, '.', ms=2, color='tab:gray', alpha=0.6)
        tw.set_ylabel('planned dw_e/dt (rpm/s)', color='tab:gray')
        ax[2].legend(loc='best', fontsize=8)
    return _save(fig, out / f'demand_{_slug(d.label)}_{_MODE_FILE[mode]}.png')


# --------------------------------------------------------------------------------------------
# markdown


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    lines += ['| ' + ' | '.join(row) + ' |' for row in rows]
    return lines


_Getter = Callable[[RunMetrics], object]
_NO_DIFF = ('  at t (s)',)
"""Rows whose B - A means nothing (the times of the maxima)."""
_METRIC_ROWS: tuple[tuple[str, _Getter, int], ...] = (
    ('speed error RMS (m/s)', lambda m: m.speed_rms_error_m_s, 4),
    ('speed error max (m/s)', lambda m: m.speed_max_error_m_s, 4),
    ('  at t (s)', lambda m: m.speed_max_error_time_s, 1),
    ('engine speed error vs plan, RMS (rpm)', lambda m: m.engine_rms_error_rpm, 1),
    ('engine speed error vs plan, max (rpm)', lambda m: m.engine_max_error_rpm, 1),
    ('  at t (s)', lambda m: m.engine_max_error_time_s, 1),
    ('  steps compared (engine on in the plan)', lambda m: m.engine_samples, 0),
    ('engine speed error vs commanded reference, RMS (rpm)',
     lambda m: m.engine_ref_rms_error_rpm, 1),
    ('engine speed error vs commanded reference, max (rpm)',
     lambda m: m.engine_ref_max_error_rpm, 1),
    ('plant mode = planned mode (share of steps)', lambda m: m.mode_agreement, 3),
    ('fuel (g)', lambda m: m.fuel_g, 2),
    ('fuel-equivalent cost with the SoC change (g), eq. (33)', lambda m: m.equivalent_cost_g, 2),
    ('distance (km)', lambda m: m.distance_km, 3),
    ('fuel economy (km/L)', lambda m: m.km_per_l, 2),
    ('SoC initial', lambda m: m.soc_initial, 4),
    ('SoC final', lambda m: m.soc_final, 4),
    ('SoC final - initial', lambda m: m.soc_change, 4),
    ('terminal-window violation (beyond +-0.005)', lambda m: m.terminal_violation, 4),
    ('clutch energy loss (J)', lambda m: m.clutch_loss_j, 1),
    ('mode switches (plant)', lambda m: m.mode_switches, 0),
    ('mode switches (plan)', lambda m: m.plan_mode_switches, 0),
    ('time in EV (s)', lambda m: m.time_in_mode_s['EV'], 1),
    ('time in parallel (s)', lambda m: m.time_in_mode_s['parallel'], 1),
    ('time in power-split (s)', lambda m: m.time_in_mode_s['power-split'], 1),
    ('missed commands', lambda m: m.missed_commands, 0),
    ('rejected commands', lambda m: m.rejected_commands, 0),
)


def _metric_rows(c: Comparison) -> list[list[str]]:
    rows: list[tuple[str, _Getter, int]] = list(_METRIC_ROWS)
    for reason in c.metrics[0].rejected_by_reason:
        rows.append((f'  {reason}', lambda m, k=reason: m.rejected_by_reason.get(k, 0), 0))
    rows += [('commands recorded', lambda m: m.commands_recorded, 0),
             ('plan total cost (g, fuel-equivalent)', lambda m: m.plan_total_cost_g, 2),
             ('duration (s)', lambda m: m.duration_s, 1),
             ('states (after removing re-offered ones)', lambda m: m.n_states, 0)]
    out = []
    for name, get, digits in rows:
        vals = [get(m) for m in c.metrics]
        row = [name] + [_num(v, digits) for v in vals]
        a = vals[0]
        for b in vals[1:]:            # the differences to the first run (B - A, C - A, ...)
            if name in _NO_DIFF:
                row.append('-')
            elif isinstance(a, (int, float)) and isinstance(b, (int, float)) \
                    and math.isfinite(float(a)) and math.isfinite(float(b)):
                row.append(_num(b - a, digits))  # type: ignore[operator]
            else:
                row.append('n/a')
        out.append(row)
    return out


_DEMAND_HEADER = ('t (s)', 'steps alike', 'mode', 'v (km/h)', 'a (m/s^2)', 'w_e (rpm)',
                  'dw_e/dt (rpm/s)', 'exact (N m)', '1-D (N m)', 'difference (N m)',
                  'difference (%)')


def _demand_rows(rows: Sequence[DemandRow]) -> list[list[str]]:
    return [[_num(r.time_s, 0), str(r.steps_alike), r.mode, _num(r.v_km_h, 1),
             _num(r.a_m_s2, 3), _num(r.omega_e_rpm, 0),
             '-' if math.isnan(r.domega_e_rpm_s) else _num(r.domega_e_rpm_s, 0),
             _num(r.exact_nm, 1), _num(r.baseline_nm, 1), _num(r.difference_nm, 1),
             _num(r.difference_pct, 1)] for r in rows]


def _demand_section(d: DemandAnalysis, figs: dict[Mode, Path | None], top: int) -> list[str]:
    lines = [f'### {d.label}', '']
    if d.steps_left_out:
        lines += [f'The plan carries the route up to the start of its last step; '
                  f'{d.steps_left_out} last step left out (give `--route` to include it).', '']
    summ = [d.summary(mode) for mode in Mode] + [d.engine_summary()]
    lines += _table(
        ('planned mode', 'exact demand', 'steps', 'max abs difference (N m)',
         'RMS difference (N m)', 'max abs exact (N m)', 'mean abs difference (%)'),
        [[s.mode, s.equation, str(s.steps), _num(s.max_abs_difference_nm, 1),
          _num(s.rms_difference_nm, 1), _num(s.max_abs_exact_nm, 1),
          _num(s.mean_abs_difference_pct, 1)] for s in summ])
    lines.append('')
    for mode in Mode:
        fig = figs.get(mode)
        name = MODE_NAMES[mode]
        if fig is None:
            lines += [f'No step of the plan is in {name} mode.', '']
            continue
        lines += [f'![{d.label}: demand torque in {name}]({fig.name})', '',
                  f'Largest differences in {name} ({MODE_EQUATION_TEXT[mode]}):', '']
        lines += _table(_DEMAND_HEADER, _demand_rows(d.largest(mode, top)))
        lines.append('')
        if mode == Mode.SPLIT:
            lines += ['Largest engine-shaft demands in power-split, T_drive1^III = a11 '
                      'dw_ed/dt + a12 dv_d/dt, eq. (32) first row (the 1-D model: 0):', '']
            rows = d.largest_engine(top)
            m = d.mode == Mode.SPLIT
            lines += _table(_DEMAND_HEADER, _demand_rows(rows))
            lines += ['', f'Of this, the engine and MG1 inertia term a11 dw_e/dt reaches '
                      f'{_num(float(np.nanmax(np.abs(d.engine_inertia_nm[m]))), 1)} N m and the '
                      f'coupling to the vehicle a12 dv/dt '
                      f'{_num(float(np.nanmax(np.abs(d.engine_coupling_nm[m]))), 1)} N m.', '']
    return lines


MODE_EQUATION_TEXT = {
    Mode.EV: 'exact R_tire T_drive^I = R_tire (M_Sigma dv_d/dt + F~(v_d)), eq. (30)',
    Mode.PARALLEL: 'exact R_tire T_drive^II = R_tire ((M_Sigma + M_E) dv_d/dt + F~(v_d)), '
                   'eq. (31)',
    Mode.SPLIT: 'exact R_tire T_drive2^III = R_tire (a21 dw_ed/dt + a22 dv_d/dt + F~(v_d)), '
                'eq. (32) second row',
}

_DEFINITIONS = """\
How the metrics are measured:

- **Speed error**: plant speed of every recorded state minus the route, linear between the
  route's points (the route of `--route`, else the plan's `v_m_s` column, the route speed at
  the start of each step; then the last step, which the plan does not cover, is left out).
- **Engine speed error vs plan**: at the end of each step the plan runs in parallel or
  power-split, plant engine speed minus the plan's engine speed of that step (the planner
  aims the engine at it by the end of the step). It includes steps where the closed loop
  chose another mode than the open-loop plan (the policy is re-evaluated at the measured
  SoC); **vs commanded reference**: the same, in power-split steps, against the reference
  the planner sent for that step (`omega_e_ref_rad_s` of the command).
- **Fuel**: `fuel_g` of the last state. **Distance**: the plant speed integrated over time
  (trapezoids). **km/L** = distance / (fuel / density), density {density:g} g/L from the
  vehicle file (`cost.fuel_density_g_per_l`). **Fuel-equivalent cost**: the cost (33) of the
  run, fuel plus Gamma_e times the electric energy drawn from the battery,
  U_o(SoC) Q_b (SoC_0 - SoC_N) summed over the states (eq. (36)); Gamma_e = {gamma:g} g/kJ from
  the vehicle file; it puts runs that end at different SoC on one scale, as the plan's total
  cost does.
- **Terminal-window violation**: |SoC_N - SoC_0| - {half:g} when positive, else 0 (problem
  (38)); SoC_0 and SoC_N are the first and last states.
- **Clutch energy loss**: `clutch_loss_j` of the last state (plastic engagements).
- **Mode switches**: changes of `mode` between consecutive states; the plan's between steps.
- **Missed / rejected commands**: the plant's counters in the last state, by reason.
"""

_DEMAND_TEXT = """\
For every step k of each plan, the route is taken at the step's mean speed
v_d = (v(k) + v(k+1))/2 with dv_d/dt = (v(k+1) - v(k))/dt, as the DP evaluates its controls,
together with the planned mode, engine speed w_e and its transient
dw_ed/dt = (w_e(k) - w_e(k-1))/dt (the planner brings the engine from the previous planned
speed to this one within the step; the engine is at rest before the first step). The
coefficients are the energy-consistent ones of model-notes, with the driveline efficiency
chosen by the direction of the power flow (B_eta in traction, 1/B_eta in regeneration).

Columns of the tables: `t` the start of the step (the first one when `steps alike` > 1:
steps of the same mode with the same values, e.g. a cruise, share a row); `v`, `a` the
route's mean speed and acceleration over the step; `w_e` the planned engine speed and
`dw_e/dt` its transient (power-split only: EV and parallel fix the engine speed);
`exact` the demand of the planned mode's exact model as a torque at the wheels, R_tire times
T_drive^I (30) in EV, T_drive^II (31) in parallel and T_drive2^III (32, second row) in
power-split (the paper writes them per unit wheel radius, in N); `1-D` the one-dimensional
model's demand tau*_drive = (M dv_d/dt + F(v_d)) R_tire of eqs. (1)-(2), the same whatever
the mode; `difference` = exact - 1-D, what the one-dimensional model misses (the rotating
inertias M_Sigma - M, the engine's M_E in parallel, the engine's inertia coupling a21 dw_e/dt
in power-split and the driveline's drag A_eta in F~); `difference (%)` = 100 difference /
|exact|, shown where |exact| >= 1 N m. For power-split a second table gives the engine-shaft
component T_drive1^III, the torque tau_e + (1 + eps1) tau_g the engine and MG1 must supply
for the engine-speed transient; the one-dimensional model has no engine shaft and demands
nothing there (the project's `baseline` planner regulates the engine shaft with a11 dw_e/dt
alone, without the coupling a12 dv/dt).
"""


def write_report(c: Comparison, out: Path, top: int = 10) -> Path:
    """Write report.md and the figures into ``out`` (created); returns the report's path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    two = len(c.runs) >= 2
    letters = [chr(ord('A') + i % 26) + (str(i // 26 + 1) if i >= 26 else '')
               for i in range(len(c.runs))]
    figs = [_fig_speed(c, out), _fig_engine_speed(c, out), _fig_torques(c, out),
            _fig_modes(c, out), _fig_soc(c, out), _fig_fuel(c, out)]
    demand_figs = [{mode: _fig_demand(d, mode, out) for mode in Mode} for d in c.demand]

    named = [f'{r.label} ({letters[i]})' for i, r in enumerate(c.runs)]
    title = (f'# Run comparison: {", ".join(named[:-1])} and {named[-1]}' if two
             else f'# Run report: {c.runs[0].label}')
    lines = [title, '']
    lines += _table(['', *[f'{letters[i] + ": " if two else ""}{r.label}'
                           for i, r in enumerate(c.runs)]],
                    [['bag', *[f'`{r.path}`' for r in c.runs]],
                     ['model (model_code)', *[f'{r.model} ({r.model_code})' for r in c.runs]],
                     ['DP case (case_code)', *[str(r.case_code) for r in c.runs]],
                     ['plan steps x dt', *[f'{r.n_steps} x {r.dt_s:g} s' for r in c.runs]],
                     ['route tracked', *[r.route_source for r in c.runs]],
                     ['storage, namespace', *[f'{r.storage}, `{r.namespace or "?"}`'
                                              for r in c.runs]],
                     ['messages read', *[', '.join(f'{k} {v}' for k, v in r.counts.items())
                                         for r in c.runs]]])
    lines += ['', f'Vehicle parameters: {c.params_source}.', '', '## Metrics', '']
    header = ['metric', *[r.label for r in c.runs]] + [f'{x} - A' for x in letters[1:]]
    lines += _table(header, _metric_rows(c))
    m0 = c.metrics[0]
    lines += ['', _DEFINITIONS.format(density=m0.fuel_density_g_per_l,
                                      half=m0.terminal_half_width, gamma=c.gamma_e_g_per_kj),
              '## Figures', '']
    captions = ['Vehicle speed against the route', 'Engine speed against the plan',
                'The three machine torques', 'Clutch and mode sequence', 'State of charge',
                'Cumulative fuel']
    for cap, f in zip(captions, figs):
        lines += [f'![{cap}]({f.name})', '']
    lines += ['## Demand torques of section 4.1: exact mode models against the '
              'one-dimensional model', '', _DEMAND_TEXT]
    for d, df in zip(c.demand, demand_figs):
        lines += _demand_section(d, df, top)
    if c.notes:
        lines += ['## Notes', ''] + [f'- {n}' for n in c.notes] + ['']
    path = out / 'report.md'
    path.write_text('\n'.join(lines).rstrip() + '\n')
    return path
