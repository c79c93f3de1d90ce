"""The HEV energy-management problem (38)-(39) as stage tables for the DP core.

For every step k of the route the candidate controls are enumerated once:

- EV (u_c1, u_c2) = (0, 0): one control, tau_e = omega_e = 0;
- parallel (1, 1): tau_e on [0 : dtau_e : tau_max], omega_e fixed by the vehicle speed (24);
- power-split (0, 1): tau_e x omega_e on [0 : dtau_e : tau_max] x [0 : domega_e : omega_max].

For each control the demand torques (30)-(32) (d omega_e/dt = 0, as in the paper) give
tau_m, tau_g and the friction brake; every constraint of (38) is checked (engine torque
curve, machine torque and speed limits, battery power limits); the stage cost is
(m_f + Gamma_e m_e) dt, eq. (33), and the SoC change comes from eq. (37). The controls are
evaluated at the step's mean speed (v(k) + v(k+1))/2 with dv/dt = (v(k+1) - v(k))/dt.

The DP core sees only (cost, dSoC) tables; this module keeps what each control means.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from itertools import chain
from typing import Literal

import numpy as np

from hev_sim_node.model.battery import Battery
from hev_sim_node.model.components import Components, load_components
from hev_sim_node.model.cycles import DriveCycle
from hev_sim_node.model.dynamics import BaselineModel, Mode, PowertrainModel
from hev_sim_node.model.limited_demand import limited_demand
from hev_sim_node.model.params import RPM_TO_RAD_S, VehicleParams
from hev_sim_node.model.switching import SwitchCosts

from hev_dp_planner.solver.dp_core import StageTable
from hev_dp_planner.solver.dp_modal import ModalStage
from hev_dp_planner.errors import GridError

__all__ = ['GridSpec', 'CASES', 'HevDpProblem', 'ControlSet', 'ModelKind', 'Formulation',
           'FORMULATIONS', 'N_MODES', 'STATE_PARALLEL_CUT', 'DEFAULT_SPEED_BAND_RPM',
           'discrete_state']

ModelKind = Literal['exact', 'baseline']
Formulation = Literal['paper', 'drivable']
#: ``paper``: problem (38)-(39) as printed (x = SoC, switches free, an unfuelled engine turns
#: at no cost). ``drivable``: x = (SoC, mode of the previous step), the switch costs of
#: :mod:`hev_sim_node.model.switching`, engine drag and fuel cut, friction-brake blending.
FORMULATIONS: tuple[str, ...] = ('paper', 'drivable')
#: discrete states of the drivable formulation (what the vehicle did in the previous step):
#: the Mode codes EV 0, PARALLEL 1 (engine fuelled), SPLIT 2, and parallel with the engine
#: unfuelled (fuel cut, or below its firing speed)
STATE_PARALLEL_CUT = 3
N_MODES = 4
#: the width of the engine-speed bands of the drivable formulation's discrete state in
#: power-split that ``plan_route``, ``hev-dp`` and the planner node use unless told otherwise
#: (docs/drivable.md: 100, 150 and 200 rpm close the plan-to-plant gap alike, 200 rpm beats
#: the mode-only state in closed loop on all four routes measured and is the fastest: 23
#: bands from idle to 5400 rpm)
DEFAULT_SPEED_BAND_RPM = 200.0


def discrete_state(mode: int, tau_e_nm: float, omega_e_rad_s: float,
                   firing_speed_rad_s: float) -> int:
    """The drivable formulation's discrete state of a measured plant state.

    Parallel with the engine unfuelled (a fuel cut, or below its firing speed) is
    ``STATE_PARALLEL_CUT``; power-split with the engine below its firing speed (stopped, or
    spun down before EV) is EV: starting it again costs a start, stopping it costs nothing
    more."""
    if int(mode) == Mode.PARALLEL and (tau_e_nm < 0.0 or omega_e_rad_s < firing_speed_rad_s):
        return STATE_PARALLEL_CUT
    if int(mode) == Mode.SPLIT and omega_e_rad_s < firing_speed_rad_s:
        return int(Mode.EV)
    return int(mode)


@dataclass(frozen=True)
class GridSpec:
    """Discretisation of Table 2: SoC step, engine torque step (Nm), engine speed step (rpm)."""

    dx_soc: float
    dtau_e_nm: float
    domega_e_rpm: float
    soc_min: float = 0.01
    soc_max: float = 0.99

    def validate(self, tau_max_nm: float, omega_max_rpm: float) -> None:
        for name, step, span in (('dx_soc', self.dx_soc, self.soc_max - self.soc_min),
                                 ('dtau_e_nm', self.dtau_e_nm, tau_max_nm),
                                 ('domega_e_rpm', self.domega_e_rpm, omega_max_rpm)):
            if not np.isfinite(step) or step <= 0:
                raise GridError(name, step, 'a grid step must be a positive number')
            if step > span:
                raise GridError(name, step, f'is larger than its range ({span:g})')
        if not (0.0 <= self.soc_min < self.soc_max <= 1.0):
            raise GridError('soc_min', self.soc_min, f'SoC bounds [{self.soc_min!r}, '
                            f'{self.soc_max!r}] must satisfy 0 <= soc_min < soc_max <= 1')


#: The four cases of Table 2.
CASES: dict[int, GridSpec] = {
    1: GridSpec(0.1, 1.0, 50.0),
    2: GridSpec(0.01, 5.0, 50.0),
    3: GridSpec(0.01, 1.0, 100.0),
    4: GridSpec(0.01, 1.0, 50.0),
}


@dataclass(frozen=True)
class ControlSet:
    """The candidate controls of one step and what each one does (arrays of length n_u)."""

    mode: np.ndarray          # Mode codes (int8)
    tau_e_nm: np.ndarray
    omega_e_rad_s: np.ndarray
    tau_m_nm: np.ndarray
    tau_g_nm: np.ndarray
    tau_b_nm: np.ndarray
    p_batt_w: np.ndarray
    fuel_rate_g_s: np.ndarray
    feasible: np.ndarray      # bool

    @property
    def size(self) -> int:
        return int(self.mode.size)


@dataclass(frozen=True)
class _Candidates:
    """Which candidates :meth:`HevDpProblem._build_controls` evaluates: EV, the parallel
    engine torques ``tau_par``, and power-split on the grid ``tau_1d`` x ``w_1d`` (tau-major),
    with the step-independent columns of that list. The full set is every grid point; a
    subset (the controls a trajectory chose) costs a fraction of it."""

    tau_par: np.ndarray
    tau_1d: np.ndarray
    w_1d: np.ndarray
    split_engine_ok: np.ndarray       # (len(tau_1d), len(w_1d)) bool
    split_fuel: np.ndarray            # (len(tau_1d) * len(w_1d),) g/s
    mode: np.ndarray                  # int8, EV, parallel..., split...
    tau_e_nm: np.ndarray
    omega_e_rad_s: np.ndarray         # parallel entries 0 (filled in per step)


class HevDpProblem:
    """Stage tables of problem (38) for one route, grid and model.

    Args:
        params: the vehicle.
        cycle: the route, sampled at the control step (dt = 1 s in the paper).
        grid: the discretisation (see :data:`CASES`).
        model: ``'exact'`` (mode-dependent dynamics, eqs. 30-32) or ``'baseline'``
            (the one-dimensional model of eq. 1), everything else equal.
        components, battery: override the models built from ``params``.
    """

    def __init__(self, params: VehicleParams, cycle: DriveCycle, grid: GridSpec,
                 model: ModelKind = 'exact', components: Components | None = None,
                 battery: Battery | None = None, formulation: Formulation = 'paper',
                 switch_penalty_g: float = 0.0, speed_band_rpm: float = 0.0) -> None:
        if model not in ('exact', 'baseline'):
            raise GridError('model', model, "use 'exact' or 'baseline'")
        if formulation not in FORMULATIONS:
            raise GridError('formulation', formulation, f'use one of {list(FORMULATIONS)}')
        if not (np.isfinite(switch_penalty_g) and switch_penalty_g >= 0.0):
            raise GridError('switch_penalty_g', switch_penalty_g,
                            'must be a finite number >= 0 (g of fuel per mode switch)')
        if not (np.isfinite(speed_band_rpm) and speed_band_rpm >= 0.0):
            raise GridError('speed_band_rpm', speed_band_rpm,
                            'must be a finite number >= 0 (rpm; 0: no engine-speed state)')
        if speed_band_rpm > 0.0 and formulation != 'drivable':
            raise GridError('speed_band_rpm', speed_band_rpm,
                            "the engine-speed state belongs to formulation 'drivable'")
        if speed_band_rpm > 0.0 and params.battery.model != 'constant':
            raise GridError('speed_band_rpm', speed_band_rpm,
                            "the engine-speed state needs battery.model 'constant' (1-D "
                            'tables); set speed_band_rpm 0 for the SoC-table battery')
        self.formulation: Formulation = formulation
        self.switch_penalty_g = float(switch_penalty_g)
        e = params.engine
        grid.validate(e.max_torque_nm, e.max_speed_rpm)
        dt = np.diff(cycle.time_s)
        if dt.size < 1 or not np.allclose(dt, dt[0], rtol=0, atol=1e-9):
            raise GridError('cycle', cycle.name, 'must be sampled at a constant step; '
                            'resample it to the control step first')
        self.params = params
        self.cycle = cycle
        self.grid = grid
        self.model_kind: ModelKind = model
        self.dt_s = float(dt[0])
        self.model = PowertrainModel(params) if model == 'exact' else BaselineModel(params)
        self.exact = PowertrainModel(params)
        self.components = components if components is not None else load_components(params)
        self.battery = battery if battery is not None else Battery(
            params.battery, params.resolve('.'))
        self.state_dependent = params.battery.model != 'constant'
        v = cycle.speed_m_s
        self.v_mid_m_s = 0.5 * (v[:-1] + v[1:])
        self.a_m_s2 = np.diff(v) / self.dt_s
        self.n_steps = int(v.size - 1)
        # engine operating grid, shared by every step
        self.tau_e_grid_nm = np.arange(0.0, e.max_torque_nm + 1e-9, grid.dtau_e_nm)
        self.omega_e_grid_rad_s = np.arange(0.0, e.max_speed_rpm + 1e-9,
                                            grid.domega_e_rpm) * RPM_TO_RAD_S
        tau, w = np.meshgrid(self.tau_e_grid_nm, self.omega_e_grid_rad_s, indexing='ij')
        self._split_tau = tau.ravel()
        self._split_omega = w.ravel()
        eng = self.components.engine
        self._split_fuel = eng.fuel_rate_g_s(self._split_omega, self._split_tau)
        idle = e.idle_speed_rpm * RPM_TO_RAD_S
        off = self._split_omega == 0.0
        firing = self._split_omega >= idle
        self._split_engine_ok = (off & (self._split_tau == 0.0)) | (
            firing & (self._split_tau <= eng.max_torque_nm(self._split_omega) + 1e-9))
        if formulation == 'drivable':
            # engine off is EV; power-split runs the engine fuelled at or above its firing speed
            self._split_engine_ok &= self._split_omega >= idle * (1 - 1e-9)
        self.switch_costs = SwitchCosts(self.exact, self.components,
                                        params.engine.start_fuel_g)
        n_tau, n_w = self.tau_e_grid_nm.size, self.omega_e_grid_rad_s.size
        self._all = self._candidates(np.arange(n_tau), np.arange(n_tau), np.arange(n_w))
        self._few = self._candidates(np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64),
                                     np.array([min(n_w - 1, int(np.ceil(
                                         e.idle_speed_rpm / grid.domega_e_rpm)))]))
        self.soc_grid = np.arange(grid.soc_min, grid.soc_max + 1e-12, grid.dx_soc)
        self._tables: dict[tuple[float, float], StageTable] = {}
        self._controls: dict[tuple[float, float], ControlSet] = {}
        self._feasible_steps: dict[tuple[float, float], bool] = {}
        self._batch = None
        self._route_scanned = False
        self._init_speed_bands(float(speed_band_rpm))

    def _init_speed_bands(self, band_rpm: float) -> None:
        """The discrete states. Without the engine-speed state (``band_rpm`` 0): EV,
        parallel, power-split, parallel unfuelled (:data:`N_MODES`). With it, power-split is
        split into bands of engine speed, each centred on a column of the engine-speed grid
        (``band_rpm`` rounded to a whole number of the grid's steps), and power-split runs at
        the centres only, so that the state is the engine's speed itself and every change of
        it is priced from where the engine is (a band quantised around its centre would let
        the DP gain kinetic energy from round trips between the edges of two bands): state 2
        is the lowest band, states 4, 5, ... the next ones, so that the mode codes keep their
        meaning."""
        self.speed_band_rpm = band_rpm
        w = self.omega_e_grid_rad_s
        if band_rpm <= 0.0 or self.formulation != 'drivable':
            self.n_discrete = N_MODES if self.formulation == 'drivable' else 1
            self.state_mode = np.array([Mode.EV, Mode.PARALLEL, Mode.SPLIT, Mode.PARALLEL],
                                       dtype=np.int64)[:self.n_discrete]
            self.band_of_column = np.zeros(w.size, dtype=np.int64)
            self.band_speed_rad_s = np.zeros(1)
            self.band_column = np.zeros(0, dtype=np.int64)
            self.column_is_centre = np.zeros(w.size, dtype=bool)
            self.band_state = np.array([int(Mode.SPLIT)], dtype=np.int64)
            return
        idle = self.params.engine.idle_speed_rpm * RPM_TO_RAD_S
        cols = np.flatnonzero(w >= idle * (1 - 1e-9))
        m = max(1, int(round(band_rpm / self.grid.domega_e_rpm)))
        first = int(cols[0])
        centres = np.arange(first, int(cols[-1]) + 1, m)
        self.band_speed_rad_s = w[centres]
        self.band_column = centres
        self.column_is_centre = np.isin(np.arange(w.size), centres)
        B = centres.size
        band = np.clip(np.rint((np.arange(w.size) - first) / m).astype(np.int64), 0, B - 1)
        self.band_of_column = band
        self.band_state = np.concatenate([[int(Mode.SPLIT)],
                                          N_MODES + np.arange(B - 1)]).astype(np.int64)
        self.n_discrete = N_MODES + B - 1
        self.state_mode = np.concatenate([[Mode.EV, Mode.PARALLEL, Mode.SPLIT, Mode.PARALLEL],
                                          np.full(B - 1, Mode.SPLIT)]).astype(np.int64)

    @property
    def speed_state(self) -> bool:
        """Whether the discrete state carries the engine speed in power-split."""
        return self.speed_band_rpm > 0.0 and self.formulation == 'drivable'

    def discrete_state_of(self, mode: int, tau_e_nm: float, omega_e_rad_s: float) -> int:
        """The discrete state of a measured plant state (:func:`discrete_state`, and in
        power-split the band nearest the engine speed)."""
        d = discrete_state(mode, tau_e_nm, omega_e_rad_s,
                           self.components.engine.firing_speed_rad_s)
        if d != Mode.SPLIT or not self.speed_state:
            return d
        b = int(np.argmin(np.abs(self.band_speed_rad_s - float(omega_e_rad_s))))
        return int(self.band_state[b])

    @property
    def n_controls_paper(self) -> int:
        """EV, the parallel engine torques and the power-split grid (problem 38)."""
        return 1 + self.tau_e_grid_nm.size + self._split_tau.size

    @property
    def n_controls_max(self) -> int:
        """The paper's controls; the drivable formulation appends two: EV with the friction
        brake taking the whole braking torque, and parallel with the fuel cut."""
        extra = 2 if self.formulation == 'drivable' else 0
        return self.n_controls_paper + extra

    @property
    def j_ev_brake(self) -> int:
        """Index of the EV control with friction braking only (drivable formulation)."""
        return self.n_controls_paper

    @property
    def j_parallel_cut(self) -> int:
        """Index of the parallel control with the fuel cut (drivable formulation)."""
        return self.n_controls_paper + 1

    # ------------------------------------------------------------------ controls
    def _candidates(self, i_par: np.ndarray, i_tau: np.ndarray, i_w: np.ndarray) -> _Candidates:
        """The candidate list of parallel torques ``tau_e_grid[i_par]`` and power-split points
        ``tau_e_grid[i_tau]`` x ``omega_e_grid[i_w]``, with its step-independent columns."""
        n_w_all = self.omega_e_grid_rad_s.size
        flat = (i_tau[:, None] * n_w_all + i_w[None, :]).ravel()    # into the full split grid
        tau_par = self.tau_e_grid_nm[i_par]
        n_par, n_split = tau_par.size, flat.size
        mode = np.concatenate([[Mode.EV], np.full(n_par, Mode.PARALLEL),
                               np.full(n_split, Mode.SPLIT)]).astype(np.int8)
        tau_e = np.concatenate([[0.0], tau_par, self._split_tau[flat]])
        omega_e = np.concatenate([[0.0], np.zeros(n_par), self._split_omega[flat]])
        for arr in (mode, tau_e, omega_e):
            arr.setflags(write=False)
        return _Candidates(tau_par, self.tau_e_grid_nm[i_tau], self.omega_e_grid_rad_s[i_w],
                           self._split_engine_ok[flat].reshape(i_tau.size, i_w.size),
                           self._split_fuel[flat], mode, tau_e, omega_e)

    def _build_controls(self, k: int, cand: _Candidates | None = None) -> ControlSet:
        """What every candidate of step k does (all of them, or those of ``cand``)."""
        return self._controls_between(float(self.cycle.speed_m_s[k]),
                                      float(self.cycle.speed_m_s[k + 1]), cand)

    def _controls_between(self, v0_m_s: float, v1_m_s: float,
                          cand: _Candidates | None = None) -> ControlSet:
        """What every candidate does over a step from v0 to v1 (evaluated at the mean speed
        with the constant acceleration, as the route's steps are)."""
        cand = self._all if cand is None else cand
        p = self.params
        v = 0.5 * (v0_m_s + v1_m_s)
        a = (v1_m_s - v0_m_s) / self.dt_s
        moving = bool(v0_m_s > 0 or v1_m_s > 0)
        eng = self.components.engine
        mot, gen = self.components.motor, self.components.generator
        charge = p.battery.max_charge_power_w
        # the limited demand (speeds, demand torques, machine limits) of every candidate: a
        # control beyond a machine's torque limit is rejected (within_limits); the control
        # set holds the inversion's torques (``.demand``), which for every control kept are
        # the limited ones
        # EV
        ev = limited_demand(self.model, Mode.EV, v, a, moving=moving, charge_limit_w=charge)
        w_m = ev.omega_m_rad_s                                               # eq. (15)
        motor_speed_ok = abs(w_m) <= p.motor.max_speed_rad_s
        # parallel: engine speed fixed by the vehicle speed, eq. (24)
        w_par = self.exact.parallel_engine_speed_rad_s(v)
        tau_par = cand.tau_par
        par = limited_demand(self.model, Mode.PARALLEL, v, a, tau_e_nm=tau_par, moving=moving,
                             charge_limit_w=charge)
        idle = p.engine.idle_speed_rpm * RPM_TO_RAD_S
        if w_par >= idle:
            par_engine_ok = tau_par <= eng.max_torque_nm(np.full_like(tau_par, w_par)) + 1e-9
        else:   # not firing: the paper lets it turn free; the drivable formulation drags it
            par_engine_ok = (tau_par == 0.0) & (self.formulation != 'drivable')
        par_fuel = eng.fuel_rate_g_s(np.full_like(tau_par, w_par), tau_par)
        # power-split, d omega_e/dt = 0 (paper section 4.2), on the grid tau_e x omega_e:
        # tau_g depends on tau_e only and omega_g on omega_e only (eq. 16), so both stay 1-D
        # and only what needs both is evaluated on the whole grid
        tau_1d, w_e_1d = cand.tau_1d, cand.w_1d
        n_tau, n_w = tau_1d.size, w_e_1d.size
        spl = limited_demand(self.model, Mode.SPLIT, v, a, tau_e_nm=tau_1d[:, None],
                             omega_e_rad_s=w_e_1d[None, :], domega_e_rad_s2=0.0,
                             moving=moving, charge_limit_w=charge)
        tau_g_1d = np.broadcast_to(spl.demand.tau_g_nm, (n_tau, n_w))[:, 0]
        w_g_1d = spl.omega_g_rad_s[0]                                           # eq. (16)
        gen_ok_1d = ((np.abs(w_g_1d) <= p.generator.max_speed_rad_s)
                     & (w_e_1d <= p.engine.max_speed_rpm * RPM_TO_RAD_S + 1e-9))
        spl_ok = (np.broadcast_to(spl.within_limits, (n_tau, n_w))
                  & cand.split_engine_ok
                  & gen_ok_1d[None, :])
        tau_m_spl = np.broadcast_to(spl.demand.tau_m_nm, (n_tau, n_w))
        # battery power, eq. (35): MG1's loss on the 1-D grids (two small matrix products);
        # MG2's loss depends on tau_e only unless the battery's charge limit moved part of
        # a braking torque to the brake, then on the whole grid
        if bool((tau_m_spl == tau_m_spl[:, :1]).all()):
            loss_m = mot.loss_at_speed_w(tau_m_spl[:, 0], w_m)[:, None]
        else:
            loss_m = mot.loss_at_speed_w(tau_m_spl, w_m)
        p_b_spl = (loss_m + tau_g_1d[:, None] * w_g_1d[None, :]) + gen.loss_grid_w(tau_g_1d,
                                                                                   w_g_1d)
        p_b_spl += tau_m_spl * w_m
        # the candidate list: EV, parallel tau_e, power-split tau_e x omega_e
        n_par = tau_par.size
        tau_m_front = np.concatenate([np.atleast_1d(ev.demand.tau_m_nm),
                                      np.broadcast_to(par.demand.tau_m_nm, n_par)])
        p_b_front = tau_m_front * w_m + mot.loss_at_speed_w(tau_m_front, w_m)
        omega_e = cand.omega_e_rad_s.copy()
        omega_e[1:1 + n_par] = w_par
        ok = np.concatenate([
            np.atleast_1d(ev.within_limits),
            np.broadcast_to(par.within_limits, n_par) & par_engine_ok
            & (w_par <= p.engine.max_speed_rpm * RPM_TO_RAD_S + 1e-9),
            spl_ok.ravel()])
        if not motor_speed_ok:
            ok[:] = False
        cs = ControlSet(
            cand.mode, cand.tau_e_nm, omega_e,
            np.concatenate([tau_m_front, tau_m_spl.ravel()]),
            np.concatenate([np.zeros(1 + n_par), np.repeat(tau_g_1d, n_w)]),
            np.concatenate([np.atleast_1d(ev.tau_b_nm), np.broadcast_to(par.tau_b_nm, n_par),
                            np.broadcast_to(spl.tau_b_nm, (n_tau, n_w)).ravel()]),
            np.concatenate([p_b_front, p_b_spl.ravel()]),
            np.concatenate([[0.0], par_fuel, cand.split_fuel]),
            ok)
        if self.formulation != 'drivable':
            return cs
        return _concat(cs, self._drivable_extras(v, a, moving, w_par, w_m, motor_speed_ok))

    def step_feasible(self, v0_m_s: float, v1_m_s: float) -> bool:
        """Whether some control meets a step from v0 to v1 (torque, speed and battery
        limits), whatever the SoC. A few candidates first (EV, the lowest parallel torque, one
        power-split point): most steps pass there, and only the others build all controls."""
        key = (float(v0_m_s), float(v1_m_s))
        known = self._feasible_steps.get(key)
        if known is None and not self._route_scanned and self.table_path == 'batch' \
                and not self.state_dependent:
            self._scan_route()
            known = self._feasible_steps.get(key)
        if known is None:
            known = bool(self._usable(self._controls_between(*key, self._few)).any()) \
                or bool(self._usable(self._controls_between(*key)).any())
            self._feasible_steps[key] = known
        return known

    def _scan_route(self) -> None:
        """:meth:`step_feasible` of every step of the route at once: a sub-grid of
        candidates for every distinct speed pair in one batch, then the whole table of the
        pairs it does not settle (built here and kept for the DP).

        The sub-grid: EV, parallel and power-split at five engine torques (0, a quarter, half
        and three quarters of the grid's range, and the row below its top, which at most
        speeds lies above the full-load torque) and every 200 rpm from idle, about a hundred
        controls. It settles every step of NEDC, UDDS, HWFET and synthetic 1800 (EV and one
        split point at idle left a quarter of UDDS's pairs to whole tables, 0.4 s in this
        process before the table worker starts)."""
        from hev_dp_planner.plan.stage_batch import BatchTables
        self._route_scanned = True
        self.batch_tables()
        keys = list(dict.fromkeys(self._pair(k) for k in range(self.n_steps)))
        kv = np.asarray(keys, dtype=float).reshape(-1, 2)
        n_tau, n_w = self.tau_e_grid_nm.size, self.omega_e_grid_rad_s.size
        i_idle = min(n_w - 1, int(np.ceil(self.params.engine.idle_speed_rpm
                                          / self.grid.domega_e_rpm)))
        i_tau = np.unique(np.concatenate([
            np.rint(np.linspace(0, n_tau - 1, 5)[:-1]), [max(n_tau - 2, 0)]]).astype(np.int64))
        i_w = np.arange(i_idle, n_w, max(1, int(round(200.0 / self.grid.domega_e_rpm))))
        few = BatchTables(self, i_tau, i_w.astype(np.int64))
        ok = few.feasible(kv[:, 0], kv[:, 1])
        rest = [key for key, o in zip(keys, ok) if not o]
        for key, o in zip(keys, ok):
            if o:
                self._feasible_steps[key] = True
        if rest:
            steps = {self._pair(k): k for k in range(self.n_steps - 1, -1, -1)}
            self.build_stages([steps[key] for key in rest])
            for key in rest:
                t = self._tables[self._key(steps[key])]
                base = t.base if isinstance(t, ModalStage) and t.base is not None else (
                    t.tables[0] if isinstance(t, ModalStage) else t)
                if isinstance(t, ModalStage) and t.base is None:
                    fin = any(bool(np.isfinite(x.cost).any()) for x in t.tables)
                else:
                    fin = bool(np.isfinite(base.cost).any())
                self._feasible_steps[key] = fin

    def _usable(self, c: ControlSet) -> np.ndarray:
        """:meth:`_limits_ok`, and with the engine-speed state power-split only at the
        bands' centre speeds unless no control there meets the step (what the stage tables
        offer, ``BatchTables._centres_only``)."""
        ok = self._limits_ok(c)
        if self.speed_state:
            col = np.rint(c.omega_e_rad_s / (self.grid.domega_e_rpm * RPM_TO_RAD_S))
            centre = self.column_is_centre[np.clip(col.astype(np.int64), 0,
                                                   self.column_is_centre.size - 1)]
            on = ok & ((c.mode != Mode.SPLIT) | centre)
            return on if on.any() else ok
        return ok

    def _limits_ok(self, c: ControlSet) -> np.ndarray:
        bat = self.params.battery
        return c.feasible & (c.p_batt_w <= bat.max_discharge_power_w) \
            & (c.p_batt_w >= -bat.max_charge_power_w * (1 + 1e-9) - 1e-6)

    def _drivable_extras(self, v: float, a: float, moving: bool, w_par: float,
                         w_m: float, motor_speed_ok: bool) -> ControlSet:
        """The two controls the drivable formulation adds: EV braking with the friction
        brake only (regeneration is optional), and parallel with the fuel cut (the engine
        dragged at k G_rf v, -tau_f, no fuel)."""
        p = self.params
        mot = self.components.motor
        eng = self.components.engine
        charge = p.battery.max_charge_power_w
        ev = limited_demand(self.model, Mode.EV, v, a, moving=moving, charge_limit_w=charge)
        braking = float(ev.tau_m_nm) < 0.0
        # EV, brake only: no motor torque, the brake takes the whole (negative) demand
        ev0 = limited_demand(self.model, Mode.EV, v, a, moving=moving, charge_limit_w=0.0)
        brake_ok = braking and bool(ev0.within_limits)
        tau_cut = -float(eng.friction_torque_nm(w_par))
        cut = limited_demand(self.model, Mode.PARALLEL, v, a, tau_e_nm=tau_cut, moving=moving,
                             charge_limit_w=charge)
        cut_ok = (bool(cut.within_limits) and w_par > 0.0
                  and w_par <= p.engine.max_speed_rpm * RPM_TO_RAD_S + 1e-9)
        tau_m = np.array([float(ev0.demand.tau_m_nm), float(cut.demand.tau_m_nm)])
        p_b = tau_m * w_m + mot.loss_at_speed_w(tau_m, w_m)
        return ControlSet(
            np.array([Mode.EV, Mode.PARALLEL], dtype=np.int8), np.array([0.0, tau_cut]),
            np.array([0.0, w_par]), tau_m, np.zeros(2),
            np.array([float(ev0.tau_b_nm), float(cut.tau_b_nm)]), p_b, np.zeros(2),
            np.array([brake_ok and motor_speed_ok, cut_ok and motor_speed_ok]))

    # ------------------------------------------------------------------ tables
    def _soc_rate(self, p_b: np.ndarray, soc) -> np.ndarray:
        return self.battery.soc_rate_per_s(p_b, soc)

    def operating_point(self, k: int, j: int) -> tuple[Mode, float, float]:
        """(mode, tau_e, omega_e) of control j of step k, from the enumeration order alone
        (EV, then parallel tau_e, then power-split tau_e x omega_e); no table is built."""
        n_par = self.tau_e_grid_nm.size
        if j == 0:
            return Mode.EV, 0.0, 0.0
        if j >= self.n_controls_paper:       # the drivable formulation's two extras
            if j == self.j_ev_brake:
                return Mode.EV, 0.0, 0.0
            w_par = self.exact.parallel_engine_speed_rad_s(float(self.v_mid_m_s[k]))
            return Mode.PARALLEL, -float(self.components.engine.friction_torque_nm(w_par)), w_par
        if j <= n_par:
            w_par = self.exact.parallel_engine_speed_rad_s(float(self.v_mid_m_s[k]))
            return Mode.PARALLEL, float(self.tau_e_grid_nm[j - 1]), w_par
        i = j - 1 - n_par
        return Mode.SPLIT, float(self._split_tau[i]), float(self._split_omega[i])

    def _pair(self, k: int) -> tuple[float, float]:
        """Step k's route speeds (v(k), v(k+1)): what its base table depends on."""
        return (float(self.cycle.speed_m_s[k]), float(self.cycle.speed_m_s[k + 1]))

    @cached_property
    def speed_before_m_s(self) -> np.ndarray:
        """Per step k, the route speed at the start of the step before, v(k-1) (before the
        first step the vehicle stood, or rolled, at the first speed: v(0)). With the
        engine-speed state a start is priced in that step, where the planner spins the
        engine up (``stage_batch``). Read-only."""
        v = np.asarray(self.cycle.speed_m_s, dtype=float)
        out = np.concatenate([v[:1], v[:-2]])
        out.setflags(write=False)
        return out

    def _key(self, k: int) -> tuple[float, ...]:
        """What step k's table depends on, the key it is memoised by: its speed pair, and
        with the engine-speed state the speed before it too (:attr:`speed_before_m_s`)."""
        pair = self._pair(k)
        if not self.speed_state:
            return pair
        return (float(self.speed_before_m_s[k]), *pair)

    def stage(self, k: int) -> StageTable | ModalStage:
        """(cost [g], dSoC) for every control of step k; +inf cost where infeasible.

        Steps with the same pair of route speeds (v(k), v(k+1)) have the same table (idle
        periods, the four identical ECE-15 parts of NEDC), so tables are memoised by it.
        """
        key = self._key(k)
        table = self._tables.get(key)
        if table is None:
            if self.table_path == 'step':
                table = self._stage(k)
                self._tables[key] = table
            else:
                self.build_stages(self._unbuilt_near(k))
                table = self._tables[key]
        return table

    #: ``'batch'``: tables built for chunks of steps at once (:mod:`.stage_batch`);
    #: ``'step'``: one step at a time (:meth:`_stage`, the reference path)
    table_path: Literal['batch', 'step'] = 'batch'

    def build_stages(self, steps: list[int]) -> None:
        """Build (and memoise) the tables of ``steps`` whose speed pair has none yet, in
        chunks of steps evaluated together (:class:`~.stage_batch.BatchTables`)."""
        todo: dict[tuple[float, float], int] = {}
        for k in steps:
            key = self._key(k)
            if key not in self._tables:
                todo.setdefault(key, k)
        if not todo:
            return
        for key, table in zip(todo, self.batch_tables().tables(list(todo.values()))):
            self._tables[key] = table

    def batch_tables(self):
        """The batch builder of this problem (made once, before any worker forks, so that
        its shared arrays exist in both processes)."""
        if self._batch is None:
            from hev_dp_planner.plan.stage_batch import BatchTables
            self._batch = BatchTables(self)
        return self._batch

    def pack_stage(self, stage):
        """What a table worker sends of a stage: a compact modal stage without the arrays
        every stage shares (:meth:`unpack_stage` puts this process's back)."""
        if isinstance(stage, ModalStage) and stage.compact and self._batch is not None:
            return self._batch.pack(stage)
        return stage

    def unpack_stage(self, packed):
        if isinstance(packed, tuple):
            return self.batch_tables().unpack(packed)
        return packed

    @property
    def chunk_steps(self) -> int:
        """How many steps' tables are built together (one batch of :meth:`build_stages`)."""
        from hev_dp_planner.plan.stage_batch import CHUNK_ELEMENTS
        want = max(1, CHUNK_ELEMENTS // max(self.n_controls_max, 1))
        if self.formulation == 'drivable':     # the switch costs gain from more steps
            want = max(want, 64)
        return want

    def _unbuilt_near(self, k: int) -> list[int]:
        """Steps from k down (then up) whose tables are not built: one chunk's worth (the
        backward pass asks for k, k-1, ...)."""
        want = self.chunk_steps
        out: list[int] = []
        seen: set[tuple[float, float]] = set()
        for j in chain(range(k, -1, -1), range(k + 1, self.n_steps)):
            key = self._key(j)
            if key in self._tables or key in seen:
                continue
            seen.add(key)
            out.append(j)
            if len(out) >= want:
                break
        return out

    def controls(self, k: int) -> ControlSet:
        """Every candidate control of step k with its torques, power and feasibility."""
        key = self._key(k)
        c = self._controls.get(key)
        if c is None:
            c = self._build_controls(k)
            if len(self._controls) < 64:
                self._controls[key] = c
        return c

    def chosen_controls(self, k: int, j: np.ndarray) -> tuple[ControlSet, np.ndarray]:
        """Only the candidates ``j`` of step k (indices into the list of :meth:`controls`),
        evaluated as :meth:`controls` evaluates them, and where each ``j`` is in the result.
        Decoding a trajectory this way builds a few candidates per step, not all of them."""
        j = np.asarray(j, dtype=np.int64)
        n_par, n_w = self.tau_e_grid_nm.size, self.omega_e_grid_rad_s.size
        if j.size and (j.min() < 0 or j.max() >= self.n_controls_max):
            raise GridError('j', int(j.min() if j.min() < 0 else j.max()),
                            f'is not a control index of this grid (0..{self.n_controls_max - 1})')
        is_extra = j >= self.n_controls_paper          # drivable formulation's two extras
        is_par, is_split = (j >= 1) & (j <= n_par), (j > n_par) & ~is_extra
        split = j[is_split] - 1 - n_par

        def chosen(idx: np.ndarray) -> np.ndarray:
            # at least one point of each grid keeps every array of the build non-empty
            return np.unique(idx) if idx.size else np.zeros(1, dtype=np.int64)
        i_par, i_tau, i_w = chosen(j[is_par] - 1), chosen(split // n_w), chosen(split % n_w)
        where = np.zeros(j.size, dtype=np.int64)
        where[is_par] = 1 + np.searchsorted(i_par, j[is_par] - 1)
        where[is_split] = (1 + i_par.size + np.searchsorted(i_tau, split // n_w) * i_w.size
                           + np.searchsorted(i_w, split % n_w))
        where[is_extra] = (1 + i_par.size + i_tau.size * i_w.size
                           + (j[is_extra] - self.n_controls_paper))
        return self._build_controls(k, self._candidates(i_par, i_tau, i_w)), where

    def decode(self, steps: np.ndarray, j: np.ndarray) -> ControlSet:
        """What control ``j[i]`` of step ``steps[i]`` does, one entry per i: the values
        :meth:`chosen_controls` gives, for all the steps of a plan at once."""
        from hev_dp_planner.plan.stage_batch import decode
        j = np.asarray(j, dtype=np.int64)
        if j.size and (j.min() < 0 or j.max() >= self.n_controls_max):
            raise GridError('j', int(j.min() if j.min() < 0 else j.max()),
                            f'is not a control index of this grid (0..{self.n_controls_max - 1})')
        return decode(self, np.asarray(steps, dtype=np.int64), j)

    def _stage(self, k: int) -> StageTable | ModalStage:
        if self.speed_state:
            # the engine-speed state has one table builder (1-D tables, batched)
            return self.batch_tables().tables([k])[0]
        c = self._build_controls(k)
        base = self._base_table(c)
        if self.formulation != 'drivable':
            return base
        return self._modal_stage(k, c, base)

    def stage_from(self, k: int, d: int) -> StageTable:
        """The table of step k in from-state ``d`` alone (mode-only discrete state): what a
        causal controller that knows its state needs, without the switch costs of the other
        from-states (:class:`~hev_dp_planner.control.ecms_core.EcmsPolicy`). Equal to
        ``stage(k).table(d)``."""
        if self.formulation != 'drivable' or self.speed_state:
            st = self.stage(k)
            return st.table(int(d)) if isinstance(st, ModalStage) else st
        if not 0 <= int(d) < N_MODES:
            raise GridError('d', d, f'is not a discrete state (0..{N_MODES - 1})')
        c = self._build_controls(k)
        base = self._base_table(c)
        return self._modal_stage(k, c, base, rows=(int(d),)).table(int(d))

    def _modal_stage(self, k: int, c: ControlSet, base: StageTable,
                     rows: tuple[int, ...] = tuple(range(N_MODES))) -> ModalStage:
        """Tables per discrete state (what the previous step did: EV, parallel fuelled,
        power-split, parallel unfuelled): the base table plus the cost and SoC change of
        switching from there into each control (:mod:`hev_sim_node.model.switching`) and the
        drivability penalty per mode switch.

        ===============  =====================  ==================  ===================
        from \\ to       parallel (fuelled)     power-split         EV
        ===============  =====================  ==================  ===================
        EV               impact + start fuel    start + start fuel  -
        parallel         -                      spin k G_rf v -> w  -
        parallel, cut    start fuel             spin + start fuel   -
        power-split      (engine synchronised)  -                   stop from idle
        ===============  =====================  ==================  ===================

        EV -> parallel unfuelled costs the impact. A power-split engine stops from its idle
        speed: the discrete state does not carry the speed it had (stops come at low power).
        ``rows``: the from-states whose prices are computed (the others get the base table).
        """
        sw = self.switch_costs
        v = float(self.cycle.speed_m_s[k])         # the switch happens at the step's start
        a = float(self.a_m_s2[k])
        dt = self.dt_s
        bat = self.params.battery
        u_q = float(self.battery.ocv_v(0.5)) * bat.capacity_c       # J per unit of SoC
        gamma = self.params.cost.gamma_e_g_per_kj * 1e-3             # g per J
        mode = c.mode
        to = mode.astype(np.int64)
        cut = (mode == Mode.PARALLEL) & (c.tau_e_nm < 0.0)
        to[cut] = STATE_PARALLEL_CUT
        split = to == Mode.SPLIT
        par = to == Mode.PARALLEL
        ev = to == Mode.EV
        e_j = np.zeros((N_MODES, to.size))
        fuel = np.zeros((N_MODES, to.size))
        start_fuel = self.params.engine.start_fuel_g
        if split.any() and Mode.EV in rows:
            st = sw.engine_start(v, a, c.omega_e_rad_s[split], dt)
            e_j[Mode.EV, split] = st.battery_j
            fuel[Mode.EV, split] = st.fuel_g
        if split.any() and (Mode.PARALLEL in rows or STATE_PARALLEL_CUT in rows):
            ps = sw.parallel_to_split(v, a, c.omega_e_rad_s[split], dt, False)
            e_j[Mode.PARALLEL, split] = ps.battery_j
            fuel[Mode.PARALLEL, split] = ps.fuel_g
            e_j[STATE_PARALLEL_CUT, split] = ps.battery_j
            fuel[STATE_PARALLEL_CUT, split] = ps.fuel_g + start_fuel
        for sel, fuelled in ((par, True), (cut, False)):
            if sel.any() and Mode.EV in rows:
                en = sw.parallel_engagement(v, a, dt, fuelled)
                e_j[Mode.EV, sel] = float(en.battery_j)
                fuel[Mode.EV, sel] = float(en.fuel_g)
        fuel[STATE_PARALLEL_CUT, par] = start_fuel
        if Mode.SPLIT in rows:
            stop = sw.engine_stop(v, a, self.params.engine.idle_speed_rpm * RPM_TO_RAD_S, dt)
            e_j[Mode.SPLIT, ev] = float(stop.battery_j)
        pen = self.switch_penalty_g
        # a switch's energy flows through the battery with the step's own power: its SoC
        # change is the secant of eq. (37) at the power of the control's reference
        p_ref = self.switch_reference_power_w(c, base)
        soc = self.soc_grid[:, None] if base.state_dependent else 0.5
        u_q_soc = self.battery.ocv_v(soc) * bat.capacity_c if base.state_dependent else u_q
        tables: list[StageTable] = []
        for d in range(N_MODES):
            if d not in rows:
                tables.append(base)
                continue
            mode_d = Mode.PARALLEL if d == STATE_PARALLEL_CUT else d
            penalty = np.where(mode != mode_d, pen, 0.0)
            if not (fuel[d] + penalty).any() and not e_j[d].any():
                tables.append(base)
                continue
            dx = self.battery.extra_soc_change(p_ref, e_j[d], soc, dt)
            extra_cost = fuel[d] + penalty - gamma * u_q_soc * dx       # eq. (33), (36)
            tables.append(StageTable(base.cost + extra_cost, base.dx + dx))
        return ModalStage(tuple(tables), to)

    @cached_property
    def lowest_bsfc_torque_index(self) -> np.ndarray:
        """Per engine-speed column of the grid, the index of the torque with the lowest
        brake-specific fuel consumption on the grid (-1 where the engine runs at no torque
        there): the power-split control a switch into that column is priced at."""
        n_tau, n_w = self.tau_e_grid_nm.size, self.omega_e_grid_rad_s.size
        fuel = self._split_fuel.reshape(n_tau, n_w)
        ok = self._split_engine_ok.reshape(n_tau, n_w)
        tau = self.tau_e_grid_nm[:, None]
        w = self.omega_e_grid_rad_s[None, :]
        with np.errstate(divide='ignore', invalid='ignore'):
            bsfc = np.where(ok & (tau > 0.0), fuel / (tau * w), np.inf)
        return np.where(np.isfinite(bsfc.min(axis=0)), np.argmin(bsfc, axis=0), -1)

    @cached_property
    def switch_reference_controls(self) -> np.ndarray:
        """For every control of a step, the control whose battery power a switch into it is
        priced at (:meth:`switch_reference_power_w`): EV, the brake-only EV and the unfuelled
        parallel control themselves; parallel at EV's power (the motor carries the impact);
        power-split at the lowest-BSFC torque of its engine-speed column. Every step has the
        same grid, so this is built once (read-only)."""
        n_tau, n_w = self.tau_e_grid_nm.size, self.omega_e_grid_rad_s.size
        best = self.lowest_bsfc_torque_index
        col = np.arange(n_w)
        split_ref = np.where(best >= 0, 1 + n_tau + np.maximum(best, 0) * n_w + col, 0)
        ref = np.concatenate([[0], np.zeros(n_tau, dtype=np.int64), np.tile(split_ref, n_tau)])
        if self.formulation == 'drivable':
            ref = np.concatenate([ref, [self.n_controls_paper, self.n_controls_paper + 1]])
        ref = ref.astype(np.int64)
        ref.setflags(write=False)
        return ref

    def switch_reference_power_w(self, c: ControlSet, base: StageTable) -> np.ndarray:
        """The battery power (W) a switch into each control is priced at: the power of its
        reference control (:meth:`switch_reference_controls`) where that control is
        feasible in this step, else 0. One number per class of controls, as the engine-speed
        state's solver needs (:mod:`~hev_dp_planner.solver.dp_shifted`)."""
        ref = self.switch_reference_controls
        ok = np.isfinite(base.cost)
        if ok.ndim == 2:
            ok = ok.any(axis=0)
        return np.where(ok[ref], np.asarray(c.p_batt_w, dtype=float)[ref], 0.0)

    def _base_table(self, c: ControlSet) -> StageTable:
        bat = self.params.battery
        gamma = self.params.cost.gamma_e_g_per_kj * 1e-3             # g per J
        u_q = self.battery.ocv_v(0.5) * bat.capacity_c if not self.state_dependent else None
        ok = self._limits_ok(c)
        if not self.state_dependent:
            rate = np.where(ok, self._soc_rate(np.where(ok, c.p_batt_w, 0.0), 0.5), 0.0)
            ok &= np.isfinite(rate)
            rate = np.where(ok, rate, 0.0)
            m_e = -u_q * rate                                          # eq. (36)
            cost = np.where(ok, (c.fuel_rate_g_s + gamma * m_e) * self.dt_s, np.inf)  # eq. (33)
            return StageTable(cost=cost, dx=rate * self.dt_s)
        soc = self.soc_grid[:, None]
        p_b = np.where(ok, c.p_batt_w, 0.0)[None, :]
        rate = self._soc_rate(np.broadcast_to(p_b, (soc.size, p_b.size)), soc)
        okx = ok[None, :] & np.isfinite(rate)
        rate = np.where(okx, rate, 0.0)
        m_e = -self.battery.ocv_v(soc) * bat.capacity_c * rate
        cost = np.where(okx, (c.fuel_rate_g_s[None, :] + gamma * m_e) * self.dt_s, np.inf)
        return StageTable(cost=cost, dx=rate * self.dt_s)


def _concat(a: ControlSet, b: ControlSet) -> ControlSet:
    """The candidates of ``a`` followed by those of ``b``."""
    return ControlSet(*(np.concatenate([getattr(a, f), getattr(b, f)]) for f in (
        'mode', 'tau_e_nm', 'omega_e_rad_s', 'tau_m_nm', 'tau_g_nm', 'tau_b_nm', 'p_batt_w',
        'fuel_rate_g_s', 'feasible')))
