"""``hev-compare``: runs of the node graph read back from their bags, measured and compared.

    hev-compare BAG_A [BAG_B ...] --out DIR [--route nedc|japan_10_15|PATH] [--vehicle FILE]
                [--top N]

Reads bags of our schema with rosbags (:func:`hev_sim_node.bag.bagio.read_bag`: a bag of the
recorder, of ``ros2 bag record`` or from another machine) and writes ``DIR/report.md``, the
PNG figures it shows and ``DIR/metrics.json``. With one bag the report summarises that run;
with two or more it puts them side by side with the differences to the first (B - A,
C - A, ...).

Per run (:class:`RunMetrics`): speed tracking against the route (RMS and maximum error),
engine-speed tracking against the plan, fuel, km/L, final SoC and any violation of the
terminal window of problem (38), clutch energy loss, mode switches, missed and rejected
commands by reason.

The demand-torque analysis of the paper's section 4.1 (:class:`DemandAnalysis`): for every
step of each run's plan, the exact demand torque of the planned mode, T_drive^I (30),
T_drive^II (31) or both components of T_drive^III (32) with the plan's engine-speed
transient, against the one-dimensional demand torque of eqs. (1)-(2).

Exit codes: 0 report written, 2 bad input (a bag that is missing, empty, truncated or
corrupt, lacks a topic or carries another schema; a bad route or vehicle file; an output path
that is a file), 1 anything else. Errors are one line on stderr, naming the file.

Pure: numpy, rosbags (through :mod:`hev_sim_node.bag.bagio`) and matplotlib; no rclpy.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from hev_msgs_py.schemas import (
    PLAN_COLUMNS,
    PLAN_MODEL_CODES,
    PLAN_TERMINAL_HALF_WIDTH,
    Mode,
    PlannedTrajectory,
    mode_from_clutches,
)
from hev_msgs_py.topics import join_topic

from ..bag.bagio import BagReadError, BagRun, bag_info, read_bag
from ..model.battery import Battery
from ..model.cycles import get_cycle
from ..model.dynamics import PowertrainModel
from ..errors import CompareError, HevModelError
from ..model.params import RPM_TO_RAD_S, VehicleParams, load_vehicle_params

__all__ = [
    'RunData',
    'RunMetrics',
    'DemandAnalysis',
    'DemandRow',
    'ModeDemandSummary',
    'Comparison',
    'load_run',
    'run_metrics',
    'demand_analysis',
    'compare_bags',
    'main',
]

MODE_NAMES = {Mode.EV: 'EV', Mode.PARALLEL: 'parallel', Mode.SPLIT: 'power-split'}
#: the exact demand torque each mode uses, section 4.1
MODE_EQUATION = {Mode.EV: 'T_drive^I, eq. (30)', Mode.PARALLEL: 'T_drive^II, eq. (31)',
                 Mode.SPLIT: 'T_drive2^III, eq. (32) second row'}
_PCT_MIN_NM = 1.0
"""Below this |exact| (N m) a difference in percent is not shown (it would be noise / 0)."""
_STEP_TOL = 1e-6


def _planner_conventions() -> tuple[dict[int, str], float]:
    """Model names by ``model_code`` (the ECMS node's forecast: 'ecms') and the terminal
    half-width |SoC(N) - SoC(0)|: what the plan message means
    (:data:`hev_msgs_py.schemas.PLAN_MODEL_CODES`,
    :data:`hev_msgs_py.schemas.PLAN_TERMINAL_HALF_WIDTH`)."""
    return ({int(code): name for name, code in PLAN_MODEL_CODES.items()},
            float(PLAN_TERMINAL_HALF_WIDTH))


# --------------------------------------------------------------------------------------------
# Reading a run


@dataclass(frozen=True, eq=False)
class RunData:
    """What one bag holds for the comparison, checked and in arrays.

    ``state`` maps every PlantState column to its values, one per state in time order; a
    state the plant published again while it waited for a command (same time) is kept once.
    ``plan`` is the PlannedTrajectory's rows (:data:`PLAN_COLUMNS`). The route used for the
    speed tracking is ``route_time_s``/``route_v_m_s``: the ``--route`` given, else the
    plan's ``v_m_s`` column (route speed at the start of each step).
    """

    path: Path
    label: str
    model: str
    model_code: int
    case_code: int
    soc0_plan: float
    dt_s: float
    plan_total_cost_g: float
    plan: np.ndarray
    state: dict[str, np.ndarray]
    n_state_messages: int
    command_step: np.ndarray | None
    command_mode: np.ndarray | None
    command_omega_ref_rad_s: np.ndarray | None
    route_time_s: np.ndarray
    route_v_m_s: np.ndarray
    route_source: str
    storage: str
    namespace: str
    counts: dict[str, int]
    notes: tuple[str, ...] = ()

    def plan_column(self, name: str) -> np.ndarray:
        """Column ``name`` of the plan rows."""
        return self.plan[:, PLAN_COLUMNS.index(name)]

    @property
    def n_steps(self) -> int:
        return int(self.plan.shape[0])


def load_run(path: str | os.PathLike[str], route: str | os.PathLike[str] | None = None,
             label: str = '') -> RunData:
    """Read the bag at ``path`` (state, plan and, when recorded, command).

    Raises:
        BagReadError: path missing, not a bag, empty, truncated or corrupt, no state or plan
            topic, a message of another schema (one-line messages of :mod:`bagio`).
        CompareError: a plan topic without message, fewer than two states, states of no
            positive duration.
        CycleError: ``route`` is no built-in name and no valid route file.
    """
    info = bag_info(path)
    has_command = join_topic(info.namespace, 'command') in info.topics
    run: BagRun = read_bag(path, topics=['state', 'plan'] + (['command'] if has_command else []))
    where = f'bag {str(run.path)!r}'
    plan_topic = run['plan']
    if plan_topic.count == 0:
        raise CompareError(f'{where}: topic {plan_topic.name!r} has no message: the planner '
                           'published no plan (record the whole run, from before the planner '
                           'starts)')
    plan_rec = plan_topic.records[-1]
    if not isinstance(plan_rec, PlannedTrajectory):  # pragma: no cover - bagio decodes by topic
        raise CompareError(f'{where}: topic {plan_topic.name!r} carries no PlannedTrajectory')
    notes: list[str] = []
    if plan_topic.count > 1 and any(not np.array_equal(r.points, plan_rec.points)
                                    for r in plan_topic.records[:-1]):
        notes.append(f'{plan_topic.count} different plans on {plan_topic.name}; the last is used')

    st = run['state']
    if st.count < 2:
        raise CompareError(f'{where}: topic {st.name!r} has {st.count} message(s); a run needs '
                           'at least two states')
    values = np.asarray(st.values, dtype=float)
    t = values[:, st.columns.index('time_s')]
    # the plant offers a state again while it waits for a command: keep the last of each time
    order = np.argsort(t, kind='stable')
    last_of_time = np.append(t[order][1:] != t[order][:-1], True)
    keep = order[last_of_time]
    state = {name: values[keep, j] for j, name in enumerate(st.columns)}
    if state['time_s'][-1] <= state['time_s'][0]:
        raise CompareError(f'{where}: topic {st.name!r}: time_s = {state["time_s"][0]!r} s in '
                           'every state; a run needs states of a positive duration')

    cmd_step = cmd_mode = cmd_ref = None
    if has_command and run['command'].count:
        cmd = run['command']
        cv = np.asarray(cmd.values, dtype=float)
        col = cmd.columns.index
        cmd_step = cv[:, col('step_index')].astype(int)
        c1, c2 = cv[:, col('u_c1')], cv[:, col('u_c2')]
        cmd_mode = np.array([mode_from_clutches(int(a), int(b)) for a, b in zip(c1, c2)],
                            dtype=int)
        cmd_ref = cv[:, col('omega_e_ref_rad_s')]

    pts = np.asarray(plan_rec.points, dtype=float)
    dt = float(plan_rec.dt_s)
    if route is not None:
        cycle = get_cycle(route, dt_s=dt)
        route_t, route_v = np.asarray(cycle.time_s), np.asarray(cycle.speed_m_s)
        source = f'route {cycle.name}'
        plan_t = pts[:, PLAN_COLUMNS.index('time_s')]
        mismatch = np.abs(np.interp(plan_t, route_t, route_v)
                          - pts[:, PLAN_COLUMNS.index('v_m_s')])
        if mismatch.size and float(mismatch.max()) > 0.01:
            k = int(np.argmax(mismatch))
            notes.append(f'the route {cycle.name} differs from the plan\'s route by up to '
                         f'{mismatch[k]:.3f} m/s (t = {plan_t[k]:g} s): was the bag recorded '
                         'on another route?')
    else:
        route_t = pts[:, PLAN_COLUMNS.index('time_s')].copy()
        route_v = pts[:, PLAN_COLUMNS.index('v_m_s')].copy()
        source = 'plan (v_m_s at the start of each step)'
    names, _ = _planner_conventions()
    code = int(plan_rec.model_code)
    model = names.get(code, f'model code {code}')
    return RunData(
        path=run.path, label=label or model, model=model, model_code=code,
        case_code=int(plan_rec.case_code), soc0_plan=float(plan_rec.soc0), dt_s=dt,
        plan_total_cost_g=float(plan_rec.total_cost_g), plan=pts, state=state,
        n_state_messages=st.count, command_step=cmd_step, command_mode=cmd_mode,
        command_omega_ref_rad_s=cmd_ref, route_time_s=route_t, route_v_m_s=route_v,
        route_source=source, storage=run.storage, namespace=run.namespace,
        counts=dict(run.counts), notes=tuple(notes))


# --------------------------------------------------------------------------------------------
# Metrics of a run


@dataclass(frozen=True)
class RunMetrics:
    """The measured quality of one run (see the report for the definitions)."""

    duration_s: float
    n_states: int
    n_plan_steps: int
    speed_rms_error_m_s: float
    speed_max_error_m_s: float
    speed_max_error_time_s: float
    engine_rms_error_rpm: float
    engine_max_error_rpm: float
    engine_max_error_time_s: float
    engine_samples: int
    engine_ref_rms_error_rpm: float
    engine_ref_max_error_rpm: float
    engine_ref_samples: int
    mode_agreement: float
    fuel_g: float
    equivalent_cost_g: float
    distance_km: float
    km_per_l: float
    fuel_density_g_per_l: float
    soc_initial: float
    soc_final: float
    soc_change: float
    terminal_half_width: float
    terminal_violation: float
    clutch_loss_j: float
    mode_switches: int
    plan_mode_switches: int
    time_in_mode_s: dict[str, float]
    missed_commands: int
    rejected_commands: int
    rejected_by_reason: dict[str, int]
    commands_recorded: int
    plan_total_cost_g: float

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x ** 2))) if x.size else float('nan')


def _max_abs(x: np.ndarray, t: np.ndarray) -> tuple[float, float]:
    if not x.size:
        return float('nan'), float('nan')
    k = int(np.argmax(np.abs(x)))
    return float(abs(x[k])), float(t[k])


def _step_end_states(run: RunData) -> tuple[np.ndarray, np.ndarray]:
    """(indices of states at the end of a plan step, that step k); the state at
    t = (k+1) dt is the plant after step k."""
    t = run.state['time_s']
    q = t / run.dt_s
    idx = np.flatnonzero((np.abs(q - np.round(q)) < _STEP_TOL) & (np.round(q) >= 1)
                         & (np.round(q) <= run.n_steps))
    return idx, np.round(q[idx]).astype(int) - 1


def run_metrics(run: RunData, params: VehicleParams) -> RunMetrics:
    """The metrics of one run (speeds from the bag, fuel density from ``params``)."""
    s = run.state
    t, v = s['time_s'], s['v_m_s']
    # speed tracking: plant speed against the route, linear between route points
    inside = (t >= run.route_time_s[0] - _STEP_TOL) & (t <= run.route_time_s[-1] + _STEP_TOL)
    v_err = v[inside] - np.interp(t[inside], run.route_time_s, run.route_v_m_s)
    v_max, v_max_t = _max_abs(v_err, t[inside])

    # engine-speed tracking at the end of each step planned in parallel or power-split:
    # the planner aims the engine at the planned speed by the end of the step
    idx, k = _step_end_states(run)
    plan_mode = run.plan_column('mode').astype(int)
    engine_on = np.isin(plan_mode[k], (Mode.PARALLEL, Mode.SPLIT))
    e_err = (s['omega_e_rad_s'][idx] - run.plan_column('omega_e_rad_s')[k])[engine_on] \
        / RPM_TO_RAD_S
    e_max, e_max_t = _max_abs(e_err, t[idx][engine_on])
    agree = float(np.mean(s['mode'][idx].astype(int) == plan_mode[k])) if idx.size \
        else float('nan')
    # against the engine-speed reference the planner commanded (policy at the measured SoC)
    ref_err = np.zeros(0)
    if run.command_step is not None and run.command_mode is not None \
            and run.command_omega_ref_rad_s is not None:
        ref = dict(zip(run.command_step.tolist(),
                       zip(run.command_mode.tolist(), run.command_omega_ref_rad_s.tolist())))
        pairs = [(s['omega_e_rad_s'][i] - ref[kk][1]) for i, kk in zip(idx, k)
                 if kk in ref and ref[kk][0] == Mode.SPLIT]
        ref_err = np.asarray(pairs, dtype=float) / RPM_TO_RAD_S
    mode = s['mode'].astype(int)
    dt_state = np.diff(t)
    time_in_mode = {MODE_NAMES[m]: float(dt_state[mode[1:] == m].sum()) for m in Mode}
    distance_m = float(np.trapezoid(v, t))
    fuel_g = float(s['fuel_g'][-1])
    density = params.cost.fuel_density_g_per_l
    litres = fuel_g / density
    _, half = _planner_conventions()
    soc0, soc_n = float(s['soc'][0]), float(s['soc'][-1])
    # fuel-equivalent cost of eq. (33): m_e = -U_o Q_b dSoC/dt (36) summed over the states
    electric_j = Battery(params.battery, params.resolve('.')).electric_energy_j(s['soc'])
    equivalent_g = fuel_g + params.cost.gamma_e_g_per_kj * 1e-3 * electric_j
    reasons = {name: int(s[name][-1]) for name in s
               if name.startswith('rejected_') and name != 'rejected_commands'}
    return RunMetrics(
        duration_s=float(t[-1] - t[0]), n_states=int(t.size), n_plan_steps=run.n_steps,
        speed_rms_error_m_s=_rms(v_err), speed_max_error_m_s=v_max,
        speed_max_error_time_s=v_max_t,
        engine_rms_error_rpm=_rms(e_err), engine_max_error_rpm=e_max,
        engine_max_error_time_s=e_max_t, engine_samples=int(e_err.size),
        engine_ref_rms_error_rpm=_rms(ref_err),
        engine_ref_max_error_rpm=float(np.max(np.abs(ref_err))) if ref_err.size
        else float('nan'),
        engine_ref_samples=int(ref_err.size), mode_agreement=agree,
        fuel_g=fuel_g, equivalent_cost_g=equivalent_g, distance_km=distance_m / 1000.0,
        km_per_l=(distance_m / 1000.0) / litres if litres > 0 else float('inf'),
        fuel_density_g_per_l=float(density),
        soc_initial=soc0, soc_final=soc_n, soc_change=soc_n - soc0, terminal_half_width=half,
        terminal_violation=max(0.0, abs(soc_n - soc0) - half),
        clutch_loss_j=float(s['clutch_loss_j'][-1]),
        mode_switches=int(np.count_nonzero(np.diff(mode))),
        plan_mode_switches=int(np.count_nonzero(np.diff(plan_mode))),
        time_in_mode_s=time_in_mode,
        missed_commands=int(s['missed_commands'][-1]),
        rejected_commands=int(s['rejected_commands'][-1]), rejected_by_reason=reasons,
        commands_recorded=int(run.counts.get(join_topic(run.namespace, 'command'), 0)),
        plan_total_cost_g=run.plan_total_cost_g)


# --------------------------------------------------------------------------------------------
# Demand torques of section 4.1


@dataclass(frozen=True)
class DemandRow:
    """One step of the demand-torque comparison (a row of the report's tables)."""

    time_s: float
    mode: str
    v_km_h: float
    a_m_s2: float
    omega_e_rpm: float
    domega_e_rpm_s: float
    exact_nm: float
    baseline_nm: float
    difference_nm: float
    difference_pct: float | None
    steps_alike: int = 1
    """Steps of the same mode with the same values as shown (this row stands for them all;
    ``time_s`` is the first)."""


@dataclass(frozen=True)
class ModeDemandSummary:
    """The demand-torque differences over the steps of one planned mode."""

    mode: str
    equation: str
    steps: int
    max_abs_difference_nm: float
    rms_difference_nm: float
    max_abs_exact_nm: float
    mean_abs_difference_pct: float


@dataclass(frozen=True, eq=False)
class DemandAnalysis:
    """Exact demand torques (30)-(32) of a plan against the one-dimensional one of (1)-(2).

    Per analysed step k (arrays of equal length): the route at the step's mean speed
    ``v_m_s`` = (v(k) + v(k+1))/2 with ``a_m_s2`` = (v(k+1) - v(k))/dt (as the DP evaluates
    its controls), the planned mode, engine speed and its transient
    ``domega_e_rad_s2`` = (omega_e(k) - omega_e(k-1))/dt in power-split steps (the planner
    drives the engine from the previous planned speed to this one within the step; the
    engine is at rest before the first step); NaN in EV and parallel, where the mode fixes
    the engine speed and T_drive^I, T_drive^II do not depend on it.

    - ``exact_nm``: R_tire times T_drive^I (EV), T_drive^II (parallel) or T_drive2^III
      (power-split), the torque at the wheels the machines must deliver in that mode.
    - ``baseline_nm``: tau*_drive = (M dv_d/dt + F(v_d)) R_tire, whatever the mode.
    - ``engine_exact_nm``: T_drive1^III = a11 domega_ed/dt + a12 dv_d/dt, the torque the
      engine and MG1 must put into the engine shaft (tau_e + (1 + eps1) tau_g) in power-split
      (NaN in other modes); the one-dimensional model has no engine shaft: 0.
    - ``engine_inertia_nm`` and ``engine_coupling_nm``: its two terms.
    """

    label: str
    time_s: np.ndarray
    mode: np.ndarray
    v_m_s: np.ndarray
    a_m_s2: np.ndarray
    omega_e_rad_s: np.ndarray
    domega_e_rad_s2: np.ndarray
    regenerating: np.ndarray
    exact_nm: np.ndarray
    baseline_nm: np.ndarray
    engine_exact_nm: np.ndarray
    engine_inertia_nm: np.ndarray
    engine_coupling_nm: np.ndarray
    steps_left_out: int = 0

    @property
    def difference_nm(self) -> np.ndarray:
        """exact - baseline (N m at the wheels): what the one-dimensional model misses."""
        return self.exact_nm - self.baseline_nm

    def _pct(self, diff: np.ndarray, exact: np.ndarray) -> np.ndarray:
        with np.errstate(divide='ignore', invalid='ignore'):
            return np.where(np.abs(exact) >= _PCT_MIN_NM, 100.0 * diff / np.abs(exact), np.nan)

    @property
    def difference_pct(self) -> np.ndarray:
        """100 (exact - baseline) / |exact|; NaN where |exact| < 1 N m."""
        return self._pct(self.difference_nm, self.exact_nm)

    def summary(self, mode: Mode) -> ModeDemandSummary:
        m = self.mode == mode
        d = self.difference_nm[m]
        pct = self.difference_pct[m]
        pct = pct[np.isfinite(pct)]
        return ModeDemandSummary(
            MODE_NAMES[mode], MODE_EQUATION[mode], int(m.sum()),
            float(np.max(np.abs(d))) if d.size else float('nan'), _rms(d),
            float(np.max(np.abs(self.exact_nm[m]))) if d.size else float('nan'),
            float(np.mean(np.abs(pct))) if pct.size else float('nan'))

    def engine_summary(self) -> ModeDemandSummary:
        """The engine-shaft component T_drive1^III against the 1-D model's 0."""
        m = self.mode == Mode.SPLIT
        e = self.engine_exact_nm[m]
        return ModeDemandSummary(
            MODE_NAMES[Mode.SPLIT], 'T_drive1^III, eq. (32) first row', int(m.sum()),
            float(np.max(np.abs(e))) if e.size else float('nan'), _rms(e),
            float(np.max(np.abs(e))) if e.size else float('nan'),
            100.0 if e.size and np.any(np.abs(e) >= _PCT_MIN_NM) else float('nan'))

    def _row(self, k: int, exact: float, base: float) -> DemandRow:
        diff = exact - base
        return DemandRow(
            float(self.time_s[k]), MODE_NAMES[Mode(int(self.mode[k]))],
            float(self.v_m_s[k] * 3.6), float(self.a_m_s2[k]),
            float(self.omega_e_rad_s[k] / RPM_TO_RAD_S),
            float(self.domega_e_rad_s2[k] / RPM_TO_RAD_S), float(exact), float(base),
            float(diff), float(100.0 * diff / abs(exact)) if abs(exact) >= _PCT_MIN_NM
            else None)

    def _largest(self, steps: np.ndarray, exact: np.ndarray, base: np.ndarray,
                 n: int) -> list[DemandRow]:
        """Rows of the ``n`` largest |exact - base| among ``steps``; steps with the same
        values (a cruise, a constant ramp) make one row with ``steps_alike``."""
        order = steps[np.argsort(-np.abs(exact[steps] - base[steps]), kind='stable')]
        rows: dict[tuple[object, ...], DemandRow] = {}
        for k in order:
            row = self._row(int(k), float(exact[k]), float(base[k]))
            key = (row.mode, round(row.v_km_h, 1), round(row.a_m_s2, 3),
                   round(row.omega_e_rpm), None if math.isnan(row.domega_e_rpm_s)
                   else round(row.domega_e_rpm_s), round(row.exact_nm, 1),
                   round(row.baseline_nm, 1))
            old = rows.get(key)
            if old is not None:
                rows[key] = replace(old, steps_alike=old.steps_alike + 1,
                                    time_s=min(old.time_s, row.time_s))
            elif len(rows) < n:
                rows[key] = row
        return list(rows.values())

    def largest(self, mode: Mode, n: int = 10) -> list[DemandRow]:
        """The ``n`` largest |exact - baseline| among the steps of ``mode``, largest first
        (steps with the same values in one row)."""
        return self._largest(np.flatnonzero(self.mode == mode), self.exact_nm,
                             self.baseline_nm, n)

    def largest_engine(self, n: int = 10) -> list[DemandRow]:
        """The ``n`` largest |T_drive1^III| among the power-split steps (1-D model: 0)."""
        return self._largest(np.flatnonzero(self.mode == Mode.SPLIT), self.engine_exact_nm,
                             np.zeros_like(self.engine_exact_nm), n)


def demand_analysis(run: RunData, params: VehicleParams) -> DemandAnalysis:
    """The section 4.1 comparison for every step of ``run``'s plan.

    The route speed at the end of the last step is not in the plan: it comes from the route
    of ``--route`` when that covers it, else the last step is left out.
    """
    pts = run.plan
    col = PLAN_COLUMNS.index
    dt = run.dt_s
    v0 = pts[:, col('v_m_s')]
    t_end = run.n_steps * dt
    v_next = v0[1:]
    if run.route_time_s[-1] >= t_end - _STEP_TOL:
        v_next = np.append(v_next, np.interp(t_end, run.route_time_s, run.route_v_m_s))
    n = v_next.size
    v_start = v0[:n]
    v = 0.5 * (v_start + v_next)
    a = (v_next - v_start) / dt
    mode = pts[:n, col('mode')].astype(int)
    w_e = pts[:n, col('omega_e_rad_s')]
    dwe = np.diff(np.concatenate([[0.0], w_e])) / dt        # engine at rest before step 0
    model = PowertrainModel(params)
    b, d = params.body, params.driveline
    moving = (v > 0) | (a > 0)
    f = np.asarray(model.road_load_n(v, moving), dtype=float)               # eq. (2)
    f_t = np.asarray(model.f_tilde_n(v, moving), dtype=float)               # after eq. (21)
    # power direction at the propeller shaft picks B_eta or 1/B_eta (sign-aware eq. (20))
    x = b.tire_radius_m * (b.mass_kg * a + f) / d.g_f - np.asarray(model.a_eta_nm(v))
    regen = x < 0.0
    m_sigma = np.where(regen, model.mass_sigma_kg(True), model.mass_sigma_kg(False))
    m_par = np.where(regen, model.parallel_mass_kg(True), model.parallel_mass_kg(False))
    a_t, a_r = model.split_matrix(False), model.split_matrix(True)
    a21 = np.where(regen, a_r[1, 0], a_t[1, 0])
    a22 = np.where(regen, a_r[1, 1], a_t[1, 1])
    t_ev = m_sigma * a + f_t                                                 # eq. (30)
    t_par = m_par * a + f_t                                                  # eq. (31)
    t_split_2 = a21 * dwe + a22 * a + f_t                                    # eq. (32), row 2
    inertia = a_t[0, 0] * dwe                                                # eq. (32), row 1
    coupling = a_t[0, 1] * a
    exact_n = np.where(mode == Mode.EV, t_ev, np.where(mode == Mode.PARALLEL, t_par, t_split_2))
    split = mode == Mode.SPLIT
    nan = np.full(n, np.nan)
    return DemandAnalysis(
        label=run.label, time_s=pts[:n, col('time_s')], mode=mode, v_m_s=v, a_m_s2=a,
        omega_e_rad_s=w_e, domega_e_rad_s2=np.where(split, dwe, nan), regenerating=regen,
        exact_nm=exact_n * b.tire_radius_m,
        baseline_nm=(b.mass_kg * a + f) * b.tire_radius_m,                   # eqs. (1)-(2)
        engine_exact_nm=np.where(split, inertia + coupling, nan),
        engine_inertia_nm=np.where(split, inertia, nan),
        engine_coupling_nm=np.where(split, coupling, nan),
        steps_left_out=run.n_steps - n)


# --------------------------------------------------------------------------------------------
# Comparing bags


@dataclass(frozen=True, eq=False)
class Comparison:
    """Everything the report shows: per run the data, metrics and demand analysis."""

    runs: tuple[RunData, ...]
    metrics: tuple[RunMetrics, ...]
    demand: tuple[DemandAnalysis, ...]
    params_source: str
    gamma_e_g_per_kj: float
    notes: tuple[str, ...] = field(default=())

    def as_dict(self) -> dict[str, object]:
        """metrics.json: metrics and demand-torque summaries per run, and B - A."""
        out: dict[str, object] = {'runs': []}
        for r, m, dem in zip(self.runs, self.metrics, self.demand):
            out['runs'].append({  # type: ignore[union-attr]
                'label': r.label, 'bag': str(r.path), 'model': r.model,
                'model_code': r.model_code, 'case_code': r.case_code, 'route': r.route_source,
                'metrics': m.as_dict(),
                'demand_torque': {
                    **{MODE_NAMES[mode]: asdict(dem.summary(mode)) for mode in Mode},
                    'power-split engine shaft': asdict(dem.engine_summary()),
                    'steps_left_out': dem.steps_left_out},
            })
        def diff(a: dict, b: dict) -> dict:
            return {k: b[k] - a[k] for k in a if not k.endswith('_time_s')
                    and isinstance(a[k], (int, float)) and isinstance(b[k], (int, float))}
        if len(self.metrics) >= 2:
            first = self.metrics[0].as_dict()
            out['difference_b_minus_a'] = diff(first, self.metrics[1].as_dict())
            out['difference_to_first'] = {
                r.label: diff(first, m.as_dict())
                for r, m in zip(self.runs[1:], self.metrics[1:])}
        out['notes'] = list(self.notes)
        return out


def _labels(runs: list[RunData]) -> list[str]:
    """The runs' models, or A, B, C, ... when two runs have the same one."""
    models = [r.model for r in runs]
    if len(set(models)) < len(models):
        return [_letter(i) for i in range(len(runs))]
    return models


def _letter(i: int) -> str:
    """A, B, ..., Z, then A2, B2, ..."""
    return chr(ord('A') + i % 26) + (str(i // 26 + 1) if i >= 26 else '')


def compare_bags(bags: Sequence[str | os.PathLike[str]], route: str | None = None,
                 vehicle: str | os.PathLike[str] | None = None) -> Comparison:
    """Read one or more bags and compute the metrics and the demand-torque analysis."""
    if len(bags) < 1:
        raise CompareError('no bag given: give one or more')
    params = load_vehicle_params(vehicle)
    runs = [load_run(b, route) for b in bags]
    runs = [replace(r, label=lab) for r, lab in zip(runs, _labels(runs))]
    metrics = tuple(run_metrics(r, params) for r in runs)
    demand = tuple(demand_analysis(r, params) for r in runs)
    notes = [f'{r.label}: {n}' for r in runs for n in r.notes]
    a = runs[0]
    for b in runs[1:]:
        pair = 'the two plans' if len(runs) == 2 else f'the plans of {a.label} and {b.label}'
        diff = 'B - A' if len(runs) == 2 else f'{b.label} - {a.label}'
        if a.n_steps != b.n_steps or not np.allclose(a.plan_column('v_m_s'),
                                                      b.plan_column('v_m_s'), atol=1e-9):
            notes.append(f'{pair} are not for the same route (step count or speeds '
                         f'differ): the differences {diff} compare different drives')
        if a.case_code != b.case_code:
            notes.append(f'{pair} use different DP cases ({a.case_code} and '
                         f'{b.case_code})')
    return Comparison(tuple(runs), metrics, demand,
                      str(vehicle) if vehicle else 'built-in paper_prototype.yaml',
                      params.cost.gamma_e_g_per_kj, tuple(notes))


# --------------------------------------------------------------------------------------------
# Command line


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='hev-compare',
        description='Report on one run of the node graph, or compare two or more (e.g. the '
                    'exact and the baseline planner and the ECMS), from their bags; with the '
                    'demand-torque analysis of the paper\'s section 4.1.')
    p.add_argument('bags', nargs='+', metavar='BAG', help='one or more bags (folder or file)')
    p.add_argument('--out', type=Path, required=True,
                   help='folder for report.md, metrics.json and the figures')
    p.add_argument('--route', default=None, help='route to track (nedc, japan_10_15 or a CSV); '
                   'default: the route the plan carries')
    p.add_argument('--vehicle', default=None, help='vehicle parameter YAML (default: paper '
                   'prototype)')
    p.add_argument('--top', type=int, default=10, help='rows of the largest demand-torque '
                   'differences per mode (default 10)')
    return p


def _jsonable(x: object) -> object:
    """``x`` with NaN and inf as None (standard JSON)."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _fmt(x: float, digits: int = 3) -> str:
    return 'n/a' if x is None or (isinstance(x, float) and not math.isfinite(x)) \
        else f'{x:.{digits}f}'


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.top < 1:
        parser.error(f'--top {args.top}: give at least 1 row')
    try:
        if args.out.exists() and not args.out.is_dir():
            raise CompareError(f'--out {str(args.out)!r} exists and is not a folder')
        comparison = compare_bags(args.bags, args.route, args.vehicle)
        from .compare_report import write_report
        report = write_report(comparison, args.out, top=args.top)
        (args.out / 'metrics.json').write_text(
            json.dumps(_jsonable(comparison.as_dict()), indent=2, allow_nan=False) + '\n')
    except (BagReadError, CompareError, HevModelError) as exc:
        print(f'hev-compare: error: {exc}'.splitlines()[0], file=sys.stderr)
        return 2
    except OSError as exc:
        print(f'hev-compare: error: cannot write {args.out}: {exc.strerror or exc}'
              .splitlines()[0], file=sys.stderr)
        return 2
    for r, m in zip(comparison.runs, comparison.metrics):
        print(f'hev-compare: {r.label}: fuel {m.fuel_g:.2f} g, {_fmt(m.km_per_l, 2)} km/L, SoC '
              f'{m.soc_initial:.4f} -> {m.soc_final:.4f}, speed error RMS '
              f'{m.speed_rms_error_m_s:.3f} m/s (max {m.speed_max_error_m_s:.3f}), engine '
              f'speed error RMS {_fmt(m.engine_rms_error_rpm, 1)} rpm')
    print(f'hev-compare: report {report}')
    return 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
