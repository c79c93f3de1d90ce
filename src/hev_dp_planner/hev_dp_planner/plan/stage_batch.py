"""The stage tables of :class:`~hev_dp_planner.plan.problem.HevDpProblem`, many steps at once.

:meth:`HevDpProblem._controls_between` and ``_modal_stage`` evaluate one step at a time:
about a hundred numpy calls of a few thousand elements each, plus, in the drivable
formulation, the switch costs' spin-up integration (16 midpoint steps of the machines'
loss maps) three times. Python's overhead per call, not the arithmetic, was most of the
time (docs/dp-speed.md). :class:`BatchTables` evaluates the same expressions for a chunk of
steps in one pass of 2-D and 3-D arrays (steps x controls), so a route's tables cost one
pass of numpy per chunk of some 2^18 numbers instead of one per step:

- what does not depend on the step is computed once per grid by the problem (the fuel rate
  and the engine envelope on tau_e x omega_e, the machines' speed limits) or here (the
  motor's loss-map coefficients);
- the machine speeds are linear maps of the step's mean speed (eqs. 15, 16, 24), MG1's
  torque a linear map of tau_e and the acceleration (eq. 32), so they stay 1-D per step;
  MG2's torque is 1-D in tau_e unless the battery's charge limit moves part of a braking
  torque to the brake, which is decided exactly per (step, tau_e) from the extremes of
  MG1's power over omega_e; only those rows are evaluated on the whole grid;
- MG1's loss on the grid is separable: two stacked matrix products per chunk;
- the drivable formulation's switch costs (:class:`~hev_sim_node.model.switching.SwitchCosts`)
  are integrated for many steps at once with the lead's own ``SwitchCosts._spin`` (its
  integration and the machines' loss map compiled by :mod:`.switch_kernel` when numba is
  loaded, the same numbers); for the clutch impact from EV (engine at rest) the speeds
  after it are linear in v, so one impact at 1 m/s gives them for every step, and the
  energies follow from the model's ``kinetic_energy_j`` on arrays;
- with the engine-speed state power-split runs at the bands' centre columns only: only
  those columns are evaluated (tables and switch prices), the others' controls are +inf.

The per-step path stays in :mod:`~hev_dp_planner.plan.problem` as the reference; the tests
compare both on routes whose steps do not repeat (``test_stage_batch.py``): equal
feasibility, cost and dx within 1e-12.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np
from numpy._core import multiarray as np_multiarray

from hev_sim_node.model.dynamics import Mode
from hev_sim_node.model.limited_demand import limited_demand
from hev_sim_node.model.params import RPM_TO_RAD_S
from hev_sim_node.model.switching import _N_POINTS, SwitchCosts

from hev_dp_planner.plan import switch_kernel

from hev_dp_planner.solver.dp_core import StageTable
from hev_dp_planner.solver.dp_modal import ListedControls, ModalStage

if TYPE_CHECKING:   # pragma: no cover
    from hev_dp_planner.plan.problem import HevDpProblem

__all__ = ['BatchTables', 'CHUNK_ELEMENTS', 'SECTION_SECONDS']

#: time spent per section of :meth:`BatchTables._chunk` when profiling
#: (``SECTION_SECONDS.clear()`` then ``stage_batch.PROFILE = True``; docs/dp-speed.md)
SECTION_SECONDS: dict[str, float] = {}
PROFILE = False


class _Laps:
    def __init__(self) -> None:
        self.t = time.process_time() if PROFILE else 0.0

    def __call__(self, name: str) -> None:
        if PROFILE:
            now = time.process_time()
            SECTION_SECONDS[name] = SECTION_SECONDS.get(name, 0.0) + now - self.t
            self.t = now

#: numbers per chunk of steps x controls (a few MB: the temporaries stay in cache)
CHUNK_ELEMENTS = 1 << 18


@contextmanager
def _small_pages() -> Iterator[None]:
    """numpy's ``madvise`` of huge pages for new large arrays switched off while tables are
    built (and restored): with the kernel's transparent huge pages in ``madvise`` mode and
    fragmented memory, every first touch of a fresh table then waits for a compaction
    (measured here: 20 ms against 3 ms to fill 8.7 MB of new memory; UDDS case 4's tables
    are 270 MB). An explicit ``NUMPY_MADVISE_HUGEPAGE`` in the environment is left alone."""
    setter = getattr(np_multiarray, '_set_madvise_hugepage', None)
    if setter is None or 'NUMPY_MADVISE_HUGEPAGE' in os.environ:
        yield
        return
    before = setter(False)
    try:
        yield
    finally:
        setter(before)

#: slots of the drivable formulation's switch costs (per control class; split per omega_e)
SLOT_EV, SLOT_EV_BRAKE, SLOT_PAR, SLOT_CUT, SLOT_SPLIT0 = 0, 1, 2, 3, 4

#: what the engine-speed state adds to a change of engine speed that MG1 or the battery
#: cannot carry within one step at the priced torque (g): the plant then falls behind the
#: plan; a finite price keeps routes at the vehicle's limits feasible
SPEED_CHANGE_PENALTY_G = 2.0


class _ArraySwitchCosts(SwitchCosts):
    """:class:`SwitchCosts` whose EV motor torque broadcasts over arrays of steps, so that
    ``_spin`` integrates a whole chunk of steps at once (the same expressions)."""

    def _ev_motor_torque(self, v, a):          # type: ignore[override]
        v = np.asarray(v, dtype=float)
        a = np.asarray(a, dtype=float)
        if v.ndim == 0 and a.ndim == 0:
            return super()._ev_motor_torque(float(v), float(a))
        return self._ev_motor_torque_array(*np.broadcast_arrays(v, a))

    def _integrate(self, w0, tau_g, a, v, p_m, dt_s, fuelled):  # type: ignore[no-untyped-def]
        """The compiled integration when the kernel runs (:mod:`.switch_kernel`, the same
        numbers to the bit), else the numpy one."""
        if switch_kernel.kernel_ready():
            return switch_kernel.integrate(self, w0, tau_g, a, v, p_m, dt_s, _N_POINTS,
                                           fuelled)
        return super()._integrate(w0, tau_g, a, v, p_m, dt_s, fuelled)

    def _loss(self, machine, tau_nm, omega_rad_s):  # type: ignore[no-untyped-def]
        """The compiled loss map when the kernel runs (arrays only: a point of Python
        floats takes the model's scalar formula either way)."""
        if switch_kernel.kernel_ready() and (np.ndim(tau_nm) or np.ndim(omega_rad_s)):
            return switch_kernel.machine_loss(machine, tau_nm, omega_rad_s)
        return machine.loss_w(tau_nm, omega_rad_s)


def _polyval_rows(x: np.ndarray, coef: np.ndarray) -> np.ndarray:
    """numpy's polyval (Horner, the same operations) with one coefficient row per step:
    ``coef`` (S, deg+1) broadcast against ``x`` (S, ...)."""
    extra = (1,) * (x.ndim - 1)
    c = [coef[:, i].reshape((-1,) + extra) for i in range(coef.shape[1])]
    c0 = c[-1] + x * 0
    for i in range(2, len(c) + 1):
        c0 = c[-i] + c0 * x
    return c0


class _MachineAtSpeeds:
    """``ElectricMachine.loss_at_speed_w`` for a speed per step (the same expressions)."""

    def __init__(self, machine) -> None:
        self.m = machine
        fit = machine.fit
        self.fit = fit
        self.sym = fit.symmetric
        self.ps = fit.power_sign

    def _at_y(self, poly, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        coef = np.zeros((y.size, poly._nx + 1))
        for i, j, c in poly._terms:
            coef[:, i] += c * y ** j
        return _polyval_rows(x, coef)

    def loss(self, tau_nm: np.ndarray, omega_rad_s: np.ndarray) -> np.ndarray:
        m, fit = self.m, self.fit
        tau = np.asarray(tau_nm, dtype=float) / m.torque_scale
        omega = np.asarray(omega_rad_s, dtype=float) / m.speed_scale     # (S,)
        extra = (1,) * (tau.ndim - 1)
        abs_tau = np.abs(tau)
        env = fit.envelope_nm(omega).reshape((-1,) + extra)
        tau_in = np.minimum(abs_tau, env)
        t = tau_in / fit.torque_scale
        w = np.minimum(np.abs(omega), fit.speed_domain_max_rad_s) / fit.speed_scale
        sign = np.sign(tau) * np.sign(omega).reshape((-1,) + extra)
        loss = np.maximum(self._at_y(self.sym, t, w) + sign * self._at_y(self.ps, t, w), 0.0)
        ratio = np.divide(abs_tau, tau_in, out=np.ones_like(abs_tau), where=tau_in > 0)
        return m.torque_scale * m.speed_scale * (loss * ratio * ratio)


def _vander_rows(x: np.ndarray, n: int) -> np.ndarray:
    """np.vander(x, n, increasing=True) for every row of x (S, m): (S, m, n)."""
    out = np.empty(x.shape + (n,))
    out[..., 0] = 1.0
    if n > 1:
        out[..., 1:] = x[..., None]
        np.multiply.accumulate(out[..., 1:], out=out[..., 1:], axis=-1)
    return out


def _poly_outer_rows(poly, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``PolyTerms.outer`` per row: x (S, m), y (S, n) -> (S, m, n)."""
    coef = np.zeros((poly._nx + 1, poly._ny + 1))
    for i, j, c in poly._terms:
        coef[i, j] += c
    xv = _vander_rows(x, poly._nx + 1)
    yv = _vander_rows(y, poly._ny + 1)
    return (xv @ coef) @ np.swapaxes(yv, -1, -2)


def _loss_grid_rows(machine, tau_nm: np.ndarray, omega_rad_s: np.ndarray) -> np.ndarray:
    """``ElectricMachine.loss_grid_w`` per step: tau (S, m), omega (S, n) -> (S, m, n)."""
    fit = machine.fit
    tau = np.asarray(tau_nm, dtype=float) / machine.torque_scale
    omega = np.asarray(omega_rad_s, dtype=float) / machine.speed_scale
    t = np.abs(tau) / fit.torque_scale
    w = np.minimum(np.abs(omega), fit.speed_domain_max_rad_s) / fit.speed_scale
    sign = np.sign(tau)[:, :, None] * np.sign(omega)[:, None, :]
    loss = np.maximum(_poly_outer_rows(fit.symmetric, t, w)
                      + sign * _poly_outer_rows(fit.power_sign, t, w), 0.0)
    _fix_outside(fit, loss, tau, omega, w)
    return machine.torque_scale * machine.speed_scale * loss


def _fix_outside(fit, loss: np.ndarray, tau: np.ndarray, omega: np.ndarray,
                 w: np.ndarray, where: np.ndarray | None = None) -> None:
    """``MachineLossFit.loss_w`` at the grid points beyond the map's torque envelope: the
    loss on the envelope (1-D in omega: evaluated once per speed) times (|tau| / env)^2,
    the same expressions as ``loss_w``. tau (S, m), omega and w (S, n), loss (S, m, n)."""
    env = fit.envelope_nm(omega)                                          # (S, n)
    outside = np.abs(tau)[:, :, None] > env[:, None, :]
    if where is not None:       # only the feasible points need their loss
        outside &= where
    if not outside.any():
        return
    si, ti, wi = np.nonzero(outside)
    t_env = env / fit.torque_scale
    sym = fit.symmetric(t_env, w)
    ps = fit.power_sign(t_env, w)
    tau_o = tau[si, ti]
    sgn = np.sign(tau_o * omega[si, wi])
    lo = np.maximum(sym[si, wi] + sgn * ps[si, wi], 0.0)
    ratio = np.abs(tau_o) / env[si, wi]
    loss[si, ti, wi] = lo * ratio * ratio


class BatchTables:
    """Builds :meth:`HevDpProblem.stage` tables for a list of speed pairs at once.

    Only the constant-parameter battery (the paper's eqs. 34-37) has 1-D tables; for the
    SoC-table battery :meth:`tables` falls back to the per-step path.
    """

    def __init__(self, problem: HevDpProblem, i_tau: np.ndarray | None = None,
                 i_w: np.ndarray | None = None, all_columns: bool = False) -> None:
        self.p = problem
        pr = problem
        # a sub-grid (i_tau, i_w) of the problem's (the few candidates of a feasibility
        # pre-scan), else the whole grid
        i_tau = np.arange(pr.tau_e_grid_nm.size) if i_tau is None else np.asarray(i_tau)
        i_w = np.arange(pr.omega_e_grid_rad_s.size) if i_w is None else np.asarray(i_w)
        self.subgrid = not (i_tau.size == pr.tau_e_grid_nm.size
                            and i_w.size == pr.omega_e_grid_rad_s.size)
        self.tau_grid = pr.tau_e_grid_nm[i_tau]
        self.w_grid = pr.omega_e_grid_rad_s[i_w]
        self.i_w = i_w
        n_tau, n_w = self.tau_grid.size, self.w_grid.size
        n_w_all = pr.omega_e_grid_rad_s.size
        flat = (i_tau[:, None] * n_w_all + i_w[None, :]).ravel()
        split_fuel = pr._split_fuel[flat]
        self.n_tau, self.n_w = n_tau, n_w
        self.n_par = n_tau
        self.n_u = 1 + n_tau + n_tau * n_w + (2 if pr.formulation == 'drivable' else 0)
        self.mot = _MachineAtSpeeds(pr.components.motor)
        pe = pr.params.engine
        self.w_e_max = pe.max_speed_rpm * RPM_TO_RAD_S
        self.idle = pe.idle_speed_rpm * RPM_TO_RAD_S
        self.split_ok_static = (pr._split_engine_ok[flat].reshape(n_tau, n_w)
                                & (self.w_grid <= self.w_e_max + 1e-9)[None, :])
        self.fuel_row = np.concatenate([[0.0], np.zeros(n_tau), split_fuel,
                                        np.zeros(2 if pr.formulation == 'drivable' else 0)])
        self.drivable = pr.formulation == 'drivable'
        # the engine-speed columns whose power-split controls are evaluated: with the
        # engine-speed state power-split runs at the bands' centres only, the other columns'
        # controls are infeasible in every step (+inf, dx 0 in the tables, never evaluated)
        # (``all_columns``: every column, the reference the tests compare with)
        self.eval_cols = np.arange(n_w)
        if self.drivable and pr.speed_state and not all_columns:
            self.eval_cols = np.flatnonzero(pr.column_is_centre[i_w])
        n_e = self.eval_cols.size
        self.compact = n_e < n_w
        #: the controls evaluated (their index in the table), in the order _chunk gives them
        self.eval_idx = np.concatenate([
            np.arange(1 + n_tau),
            1 + n_tau + (np.arange(n_tau)[:, None] * n_w + self.eval_cols[None, :]).ravel(),
            np.arange(1 + n_tau + n_tau * n_w, self.n_u)]).astype(np.int64)
        self.n_u_eval = self.eval_idx.size
        self.fuel_row_eval = self.fuel_row[self.eval_idx]
        self.split_ok_eval = self.split_ok_static[:, self.eval_cols]
        self.rows_charge_limited = 0
        self.rows_total = 0
        gfit = pr.components.generator.fit
        self._gen_coef = tuple(self._coef_matrix(poly, gfit) for poly in
                               (gfit.symmetric, gfit.power_sign))
        bat = pr.params.battery
        if not pr.state_dependent:
            u, r = pr.battery._u_const, pr.battery._r_const
            # no NaN root among the powers the discharge limit allows
            self._no_nan = bat.max_discharge_power_w * 4.0 * r < u * u * (1 - 1e-12)
        if self.drivable:
            self.sw = _ArraySwitchCosts(pr.exact, pr.components, pe.start_fuel_g)
            if pr.speed_state:
                # the engine-speed state's solver loads numba anyway: loaded here, before a
                # table worker forks, both processes price the switches compiled
                switch_kernel.preload()
            # split columns the drivable formulation can run (fuelled, at or above firing)
            self.w_split = self.w_grid
            self.split_cols = np.flatnonzero(self.split_ok_static.any(axis=0))
            self.slot = np.concatenate([
                [SLOT_EV], np.full(n_tau, SLOT_PAR),
                SLOT_SPLIT0 + np.tile(np.arange(n_w), n_tau), [SLOT_EV_BRAKE, SLOT_CUT]]
            ).astype(np.int64)
            self.slot.setflags(write=False)
            # the control whose battery power each slot's switch energy is priced at
            self.slot_ref = np.zeros(SLOT_SPLIT0 + n_w, dtype=np.int64)
            if not self.subgrid:
                self.slot_ref[self.slot] = pr.switch_reference_controls
            # the same in the layout of the evaluated controls (-> 0 where not evaluated)
            inv = np.full(self.n_u, -1, dtype=np.int64)
            inv[self.eval_idx] = np.arange(self.n_u_eval)
            self.slot_ref_ok = inv[self.slot_ref] >= 0
            self.slot_ref_eval = np.maximum(inv[self.slot_ref], 0)
            mode = np.concatenate([[Mode.EV], np.full(n_tau, Mode.PARALLEL),
                                   np.full(n_tau * n_w, Mode.SPLIT),
                                   [Mode.EV, Mode.PARALLEL]]).astype(np.int64)
            from hev_dp_planner.plan.problem import STATE_PARALLEL_CUT
            self.speed_state = pr.speed_state
            if self.speed_state:
                # a power-split control leads to the band of its engine speed column
                col = np.tile(i_w, n_tau)
                mode[1 + n_tau:1 + n_tau + n_tau * n_w] = pr.band_state[pr.band_of_column[col]]
                centre = pr.column_is_centre[col]
                off = np.concatenate([np.zeros(1 + n_tau, dtype=bool), ~centre,
                                      np.zeros(2, dtype=bool)])
                self.off_centre = np.flatnonzero(off)
                self.on_centre = np.flatnonzero(~off)      # the controls other than those
                # the same tables on every engine-speed column, when a step needs them
                self._full: BatchTables | None = None
                # power-split runs at the bands' centres only: the other columns' controls
                # are infeasible in every step, their prices never used (left 0, as those
                # of the columns below idle)
                self.split_cols = self.split_cols[pr.column_is_centre[i_w[self.split_cols]]]
                self._init_prices_per_band()
            to_cut = mode.copy()
            to_cut[-1] = STATE_PARALLEL_CUT
            mode.setflags(write=False)
            to_cut.setflags(write=False)
            # the cut control leads to the cut state when its drag torque is negative
            self.to_state = {False: mode, True: to_cut}
            from hev_dp_planner.plan.problem import STATE_PARALLEL_CUT as _CUT
            # per evaluated column, whether the switch prices cover it
            self._priced_eval = np.isin(self.eval_cols, self.split_cols)
            # the controls the compact stages list, with either to-state of the cut control
            self._listed = {cut: ListedControls(self.eval_idx, self.slot, self.to_state[cut])
                            for cut in (False, True)} if self.compact else {}
            self.aliases = {} if self.speed_state else {
                (_CUT, int(Mode.SPLIT)): (int(Mode.PARALLEL), pe.start_fuel_g)}
            self.slot_mode = np.concatenate([[Mode.EV, Mode.EV, Mode.PARALLEL, Mode.PARALLEL],
                                             np.full(n_w, Mode.SPLIT)]).astype(np.int64)
            # the impact of engaging CL2 from EV: speeds linear in v, energy quadratic
            self._impact = {}
            for m_to in (Mode.SPLIT, Mode.PARALLEL):
                s = pr.exact.switch_mode(Mode.EV, m_to, 0.0, 1.0)
                self._impact[m_to] = (s.omega_e_rad_s, s.v_m_s)

    @staticmethod
    def _coef_matrix(poly, fit) -> np.ndarray:
        nx = max((i for i, _ in poly.exponents), default=0)
        ny = max((j for _, j in poly.exponents), default=0)
        nx = max(nx, max((i for i, _ in fit.symmetric.exponents), default=0),
                 max((i for i, _ in fit.power_sign.exponents), default=0))
        ny = max(ny, max((j for _, j in fit.symmetric.exponents), default=0),
                 max((j for _, j in fit.power_sign.exponents), default=0))
        c = np.zeros((nx + 1, ny + 1))
        for i, j, v in poly._terms:
            c[i, j] += v
        return c

    # ------------------------------------------------------------------ public
    def chunk_steps(self) -> int:
        return max(1, CHUNK_ELEMENTS // self.n_u_eval)

    def feasible(self, v0: np.ndarray, v1: np.ndarray) -> np.ndarray:
        """Whether some control of this (sub-)grid meets each step from v0 to v1 (the
        torque, speed and battery limits of :meth:`HevDpProblem.step_feasible`)."""
        out = np.zeros(v0.size, dtype=bool)
        S = self.chunk_steps()
        for i in range(0, v0.size, S):
            cost, _ = self._chunk(v0[i:i + S], v1[i:i + S], base_only=True)
            out[i:i + S] = np.isfinite(cost).any(axis=1)
        return out

    def tables(self, steps: list[int]) -> list[StageTable | ModalStage]:
        """The stage of every step, as ``HevDpProblem._stage`` builds it."""
        pr = self.p
        if pr.state_dependent:
            return [pr._stage(k) for k in steps]
        with _small_pages():
            return self._tables(steps)

    def _tables(self, steps: list[int]) -> list[StageTable | ModalStage]:
        pr = self.p
        out: list[StageTable | ModalStage] = []
        S = self.chunk_steps()
        v_route = pr.cycle.speed_m_s
        ks_all = np.asarray(steps, dtype=np.int64)
        v0_all, v1_all = v_route[ks_all].astype(float), v_route[ks_all + 1].astype(float)
        v_before_all = pr.speed_before_m_s[ks_all] if self.drivable else None
        for i in range(0, ks_all.size, S):
            v0, v1 = v0_all[i:i + S], v1_all[i:i + S]
            if not self.drivable:
                out.extend(self._chunk(v0, v1))
                continue
            cost, dx, p_b = self._chunk(v0, v1, with_power=True)
            # the switch costs, into the power-split columns only where some control of the
            # column meets the step (the others' prices are never used); a start is spun up
            # in the step before (the planner's look-ahead)
            lap = _Laps()
            si, col = self._live_split(cost)
            fuel_s, e_s, is_cut, p_start, impossible = self._switch_prices(
                v0, v1, v_before_all[i:i + S], si, col)
            xc, xd = self._switch_soc_prices(cost, p_b, fuel_s, e_s, p_start, impossible, si,
                                             col)
            lap('switch costs (drivable)')
            if self.compact:
                # the stages list the evaluated controls only (the others, power-split off
                # the bands' centre speeds, are infeasible in every step: the solver never
                # sees them, and the tables are not widened to them)
                chunk = [ModalStage.switched_listed(self._listed[bool(is_cut[s])], cost[s],
                                                    dx[s], xc[s], xd[s])
                         for s in range(v0.size)]
                # a step that no control at the bands' centres meets: on the whole grid, where
                # _centres_only offers it every column
                missed = np.flatnonzero(~np.isfinite(cost).any(axis=1))
                if missed.size:
                    redo = self._whole_grid()._tables([int(ks_all[i + s]) for s in missed])
                    for s, stage in zip(missed, redo):
                        chunk[int(s)] = stage
                out.extend(chunk)
                continue
            if self.speed_state:
                self._centres_only(cost, dx)
            out.extend(ModalStage._trusted_switched(
                StageTable._trusted(cost[s], dx[s]), self.to_state[bool(is_cut[s])],
                self.slot, xc[s], xd[s], self.aliases, shifted=self.speed_state)
                for s in range(v0.size))
        return out

    def _whole_grid(self) -> 'BatchTables':
        """The same tables evaluated on every engine-speed column (built once, when a step
        needs it)."""
        if self._full is None:
            self._full = BatchTables(self.p, all_columns=True)
        return self._full

    def _centres_only(self, cost: np.ndarray, dx: np.ndarray) -> None:
        """The engine-speed state's power-split: at the bands' centre speeds only, except in
        a step that no control there meets (in place, rows of steps).

        Such a step asks for about the engine's full power: the centres of a 200-rpm band
        can miss it where the engine's full-load torque falls between two points of the
        torque grid (synthetic 7200's step 4411, case 2: 3200 rpm gives 134.7 Nm, the grid
        130 or 135) and MG1 overspeeds at the next centre, while a column between them meets
        it. In that step every column is offered, each leading to its nearest band (as a
        measured speed does, :meth:`HevDpProblem.discrete_state_of`) at the prices into that
        column, so that the step is driven rather than declared beyond the vehicle. Routes
        without such a step (NEDC, UDDS, HWFET, synthetic 1800 and 3600) are unchanged."""
        off = self.off_centre
        on = self.on_centre
        rows = np.flatnonzero(np.isfinite(cost[:, on]).any(axis=1))
        if rows.size == cost.shape[0]:
            cost[:, off] = np.inf
            dx[:, off] = 0.0
        elif rows.size:
            cost[np.ix_(rows, off)] = np.inf
            dx[np.ix_(rows, off)] = 0.0

    def _live_split(self, cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The (step, engine-speed column) pairs of a chunk whose power-split slot is priced:
        a column the switch prices cover (:attr:`split_cols`) with some control that meets
        the step. The other columns' prices are never used (no control of theirs is
        feasible): they are left 0, as those of the columns below idle."""
        f = 1 + self.n_tau
        n_e = self.eval_cols.size
        block = cost[:, f:f + self.n_tau * n_e].reshape(cost.shape[0], self.n_tau, n_e)
        live = np.isfinite(block).any(axis=1) & self._priced_eval[None, :]
        si, ei = np.nonzero(live)
        return si, self.eval_cols[ei]

    def _switch_soc_prices(self, cost: np.ndarray, p_b: np.ndarray, fuel_g: np.ndarray,
                           e_j: np.ndarray, p_start: np.ndarray, impossible: np.ndarray,
                           si: np.ndarray, col: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cost and SoC change per (step, from-state, slot) of the switch prices: the
        switch energy e_j through the battery at its slot's reference power (the secant of
        eq. 37, :meth:`Battery.extra_soc_change`), a start from EV at the EV drive's power of
        the step it is spun up in (``p_start``, the engine-speed state), as
        ``HevDpProblem._modal_stage`` does for the mode-only state; ``impossible`` switches
        (the engine-speed state only) cost +inf. The power-split slots are priced at the
        live pairs ``(si, col)`` of :meth:`_live_split` only (SoC change 0 elsewhere)."""
        pr = self.p
        S, D, n_slots = e_j.shape
        # the (step, slot) pairs priced: the mode slots of every step, the live power-split
        # pairs
        rows = np.concatenate([np.repeat(np.arange(S), SLOT_SPLIT0), si])
        slots = np.concatenate([np.tile(np.arange(SLOT_SPLIT0), S), SLOT_SPLIT0 + col])
        # a slot whose reference control is not evaluated (off the bands' centres) or does
        # not meet the step is priced at 0 W
        ref = self.slot_ref_eval[slots]
        p_ref = np.where(np.isfinite(cost[rows, ref]) & self.slot_ref_ok[slots],
                         p_b[rows, ref], 0.0)
        p_ref = np.repeat(p_ref[:, None], D, axis=1)                          # (pairs, D)
        if self.speed_state:
            split = slots >= SLOT_SPLIT0
            p_ref[split, Mode.EV] = p_start[rows[split]]
        xd = np.zeros((S, D, n_slots))
        with np.errstate(invalid='ignore'):
            xd_pairs = pr.battery.extra_soc_change(
                p_ref, np.where(impossible[rows, :, slots], 0.0, e_j[rows, :, slots]), 0.5,
                pr.dt_s)
        xd[rows, :, slots] = np.where(impossible[rows, :, slots], 0.0, xd_pairs)
        u_q = float(pr.battery.ocv_v(0.5)) * pr.params.battery.capacity_c
        gamma = pr.params.cost.gamma_e_g_per_kj * 1e-3
        xc = fuel_g - (gamma * u_q) * xd                                     # eq. (33), (36)
        xc = np.where(impossible, np.inf, xc)
        return xc, xd

    def pack(self, stage: ModalStage) -> tuple:
        """A compact modal stage without its shared arrays (for a table worker's pipe): the
        listed controls' table of a stage that lists some, else the whole base table."""
        cut = stage.to_state is self.to_state[True]
        if stage.listed is not None:
            table = stage.solver_view()[0]
            return ('listed', table.cost, table.dx, cut, stage.extra_cost, stage.extra_dx)
        assert stage.base is not None
        return ('modal', stage.base.cost, stage.base.dx, cut, stage.extra_cost,
                stage.extra_dx, stage.aliases)

    def unpack(self, packed: tuple) -> ModalStage:
        if packed[0] == 'listed':
            _, cost, dx, cut, xc, xd = packed
            return ModalStage.switched_listed(self._listed[bool(cut)], cost, dx, xc, xd)
        _, cost, dx, cut, xc, xd, aliases = packed
        return ModalStage._trusted_switched(StageTable._trusted(cost, dx),
                                            self.to_state[bool(cut)], self.slot, xc, xd,
                                            aliases, shifted=self.speed_state)

    # ------------------------------------------------------------------ controls
    def _chunk(self, v0: np.ndarray, v1: np.ndarray, base_only: bool = False,
               with_power: bool = False):
        pr = self.p
        p = pr.params
        model = pr.model
        eng = pr.components.engine
        gen = pr.components.generator
        charge = p.battery.max_charge_power_w
        S = v0.size
        lap = _Laps()
        v = 0.5 * (v0 + v1)
        a = (v1 - v0) / pr.dt_s
        moving = (v0 > 0) | (v1 > 0)
        w_m = pr.exact.motor_speed_rad_s(v)                                   # eq. (15)
        motor_speed_ok = np.abs(w_m) <= p.motor.max_speed_rad_s
        ev = model.demand_torques(Mode.EV, v, a, moving=moving, charge_limit_w=charge)
        # parallel: engine speed fixed by the vehicle speed, eq. (24)
        w_par = pr.exact.parallel_engine_speed_rad_s(v)
        tau_par = self.tau_grid
        vc, ac, mc = v[:, None], a[:, None], moving[:, None]
        par = model.demand_torques(Mode.PARALLEL, vc, ac, tau_e_nm=tau_par[None, :],
                                   moving=mc, charge_limit_w=charge)
        firing = (w_par >= self.idle)[:, None]
        par_engine_ok = np.where(
            firing, tau_par[None, :] <= eng.max_torque_nm(w_par[:, None]) + 1e-9,
            (tau_par[None, :] == 0.0) & (not self.drivable))
        par_fuel = eng.fuel_rate_g_s(np.broadcast_to(w_par[:, None], (S, self.n_par)),
                                     tau_par[None, :])
        # power-split, d omega_e/dt = 0: MG1's torque and MG2's without the charge limit
        # are 1-D in tau_e, MG1's speed 1-D in omega_e (the model's limited_demand would
        # evaluate the whole tau_e x omega_e grid per step; the per-step path, which uses it,
        # is held equal to these tables by test_stage_batch)
        spl = model.demand_torques(Mode.SPLIT, vc, ac, tau_e_nm=self.tau_grid[None, :],
                                   omega_e_rad_s=0.0, domega_ed_rad_s2=0.0, moving=mc,
                                   charge_limit_w=None)
        tau_g = np.broadcast_to(spl.tau_g_nm, (S, self.n_tau))
        tau_m_free = np.broadcast_to(spl.tau_m_nm, (S, self.n_tau))  # max(req, -limit)
        spl_feasible = np.broadcast_to(spl.feasible, (S, self.n_tau))
        w_g = pr.exact.generator_speed_rad_s(self.w_grid[None, :], vc)    # eq. (16)
        # where the charge limit can bind is decided on the whole grid (below), the rest
        # on the evaluated columns only
        w_g_lo = w_g.min(axis=1, keepdims=True)
        w_g_hi = w_g.max(axis=1, keepdims=True)
        if self.compact:
            w_g = w_g[:, self.eval_cols]
        gen_ok = np.abs(w_g) <= p.generator.max_speed_rad_s                   # (S, n_w)
        # the charge limit: tau_m = max(tau_m_free, min(tau_m_batt, 0)) with
        # tau_m_batt = (-P_chg - tau_g w_g) / w_m; it can bind in a row only where
        # tau_m_free lies below its largest value over omega_e (exact, rounding-monotone)
        wm_pos = (w_m > 1e-9)[:, None]
        wm_div = np.maximum(w_m, 1e-9)[:, None]
        pg_lo = np.minimum(tau_g * w_g_lo, tau_g * w_g_hi)
        batt_hi = np.where(wm_pos, (-charge - pg_lo) / wm_div, -np.inf)
        rows2d = tau_m_free < np.minimum(batt_hi, 0.0)                       # (S, n_tau)
        gen_lim = gen.max_torque_nm(w_g)                                      # (S, n_w)
        spl_ok = (spl_feasible[:, :, None] & self.split_ok_eval[None, :, :]
                  & (np.abs(tau_g)[:, :, None] <= gen_lim[:, None, :] + 1e-9)
                  & gen_ok[:, None, :])
        lap('1-D torques and limits (EV, parallel, split) + split feasibility')
        # battery power, eq. (35): MG2's terms are 1-D in tau_e (rows where the charge
        # limit binds aside); MG1's loss is one stacked matrix product
        loss_m1 = self.mot.loss(tau_m_free, w_m)                              # (S, n_tau)
        front = loss_m1 + tau_m_free * w_m[:, None]
        lap('split: MG2 loss (1-D)')
        gen_loss = self._gen_loss(tau_g, w_g, spl_ok)                         # (S, n_tau, n_w)
        lap('split: MG1 loss (matrix product)')
        # front + tau_g w_g on the grid: a rank-2 product
        p_b_spl = gen_loss + np.matmul(np.stack([front, tau_g], axis=2),
                                       np.stack([np.ones_like(w_g), w_g], axis=1))
        lap('split: MG1 power + MG2 (rank-2 product)')
        self.rows_charge_limited += int(rows2d.sum())
        self.rows_total += rows2d.size
        if rows2d.any():
            # the rows where the charge limit binds, on the whole grid (as the per-step
            # path does)
            si, ti = np.nonzero(rows2d)
            pg = tau_g[si, ti][:, None] * w_g[si]                             # (R, n_w)
            batt = np.where(wm_pos[si], (-charge - pg) / wm_div[si], -np.inf)
            tm2 = np.maximum(tau_m_free[si, ti][:, None], np.minimum(batt, 0.0))
            p2 = (self.mot.loss(tm2, w_m[si]) + pg) + gen_loss[si, ti]
            p2 += tm2 * w_m[si][:, None]
            p_b_spl[si, ti] = p2
        lap('split: rows where the charge limit binds')
        tau_m_front = np.concatenate([ev.tau_m_nm[:, None],
                                      np.broadcast_to(par.tau_m_nm, (S, self.n_par))], axis=1)
        p_b_front = tau_m_front * w_m[:, None] + self.mot.loss(tau_m_front, w_m)
        ok_par = (np.broadcast_to(par.feasible, (S, self.n_par)) & par_engine_ok
                  & (w_par <= self.w_e_max + 1e-9)[:, None])
        parts_p = [p_b_front, p_b_spl.reshape(S, -1)]
        parts_ok = [ev.feasible[:, None], ok_par, spl_ok.reshape(S, -1)]
        if self.drivable:
            ev0 = model.demand_torques(Mode.EV, v, a, moving=moving, charge_limit_w=0.0)
            braking = ev.tau_m_nm < 0.0
            brake_ok = braking & ev0.feasible
            tau_cut = -eng.friction_torque_nm(w_par)
            cut = model.demand_torques(Mode.PARALLEL, v, a, tau_e_nm=tau_cut, moving=moving,
                                       charge_limit_w=charge)
            cut_ok = cut.feasible & (w_par > 0.0) & (w_par <= self.w_e_max + 1e-9)
            tm_x = np.stack([ev0.tau_m_nm, cut.tau_m_nm], axis=1)
            parts_p.append(tm_x * w_m[:, None] + self.mot.loss(tm_x, w_m))
            parts_ok.append(np.stack([brake_ok, cut_ok], axis=1))
        p_b = np.concatenate(parts_p, axis=1)
        ok = np.concatenate(parts_ok, axis=1)
        ok &= motor_speed_ok[:, None]
        fuel = np.broadcast_to(self.fuel_row_eval, (S, self.n_u_eval)).copy()
        fuel[:, 1:1 + self.n_par] = par_fuel
        lap('assembly (EV, parallel, extras; concatenation)')
        cost, dx = self._base(p_b, fuel, ok)
        lap('battery: SoC rate and cost (33)-(37)')
        if with_power:
            return cost, dx, p_b
        if base_only:
            return cost, dx
        if not self.drivable:
            return [StageTable._trusted(cost[s], dx[s]) for s in range(S)]
        raise AssertionError('drivable stages are assembled in tables()')  # pragma: no cover

    def _gen_loss(self, tau_g: np.ndarray, w_g: np.ndarray, feasible: np.ndarray
                  ) -> np.ndarray:
        """MG1's loss on the split grid (``ElectricMachine.loss_grid_w`` per step): the fit's
        two polynomials in one matrix product of (S, n_tau, 2 (n_y + 1)) by
        (S, 2 (n_y + 1), n_w); beyond the map's envelope only at ``feasible`` points."""
        gen = self.p.components.generator
        fit = gen.fit
        tau = tau_g / gen.torque_scale
        omega = w_g / gen.speed_scale
        t = np.abs(tau) / fit.torque_scale
        w = np.minimum(np.abs(omega), fit.speed_domain_max_rad_s) / fit.speed_scale
        cs, cp = self._gen_coef
        xv = _vander_rows(t, cs.shape[0])
        yv = _vander_rows(w, cs.shape[1])
        left = np.concatenate([xv @ cs, (xv * np.sign(tau)[:, :, None]) @ cp], axis=2)
        right = np.concatenate([yv, yv * np.sign(omega)[:, :, None]], axis=2)
        loss = np.matmul(left, np.swapaxes(right, 1, 2))
        np.maximum(loss, 0.0, out=loss)
        _fix_outside(fit, loss, tau, omega, w, feasible)
        loss *= gen.torque_scale * gen.speed_scale
        return loss

    def _base(self, p_b: np.ndarray, fuel: np.ndarray, ok: np.ndarray):
        """``HevDpProblem._base_table`` for the constant battery, every row: eqs. (33),
        (34), (36), (37) with the constants folded (one root and one division per control)."""
        pr = self.p
        bat = pr.params.battery
        dt = pr.dt_s
        gamma = pr.params.cost.gamma_e_g_per_kj * 1e-3
        u_q = float(pr.battery.ocv_v(0.5)) * bat.capacity_c
        u, r = pr.battery._u_const, pr.battery._r_const
        ok &= p_b <= bat.max_discharge_power_w
        ok &= p_b >= -bat.max_charge_power_w * (1 + 1e-9) - 1e-6
        disc = p_b * (-4.0 * r)
        disc += u * u                                                         # eq. (34)
        if not self._no_nan:
            ok &= disc >= 0.0
        with np.errstate(invalid='ignore'):
            np.sqrt(disc, out=disc)
        disc += u
        q = np.divide(p_b, disc, out=disc)                # I_b = 2 q, rate = -2 q / Q_b
        k_dx = -2.0 / bat.capacity_c * dt
        k_cost = -u_q * gamma * k_dx                      # (m_f + Gamma_e m_e) dt, eq. (33)
        cost = fuel * dt
        cost += k_cost * q
        cost[~ok] = np.inf
        dx = q * k_dx
        dx[~ok] = 0.0
        return cost, dx

    # ------------------------------------------------------------------ switch costs
    def _impact_energy(self, mode_to: Mode, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """``SwitchCosts._impact_energy`` for every step (0 at rest)."""
        pr = self.p
        sw = self.sw
        cw, cv = self._impact[mode_to]
        w_new, v_new = cw * v, cv * v
        e_taken = (pr.exact.kinetic_energy_j(mode_to, w_new, v)
                   - pr.exact.kinetic_energy_j(mode_to, w_new, v_new))
        g = pr.exact.g_rf
        w_m = sw._eps2 * g * v
        mot = pr.components.motor
        tau_m0 = sw._ev_motor_torque(v, a)
        with np.errstate(divide='ignore', invalid='ignore'):
            d_tau = e_taken / (pr.dt_s * w_m)
            e = e_taken + (mot.loss_w(tau_m0 + d_tau, w_m) - mot.loss_w(tau_m0, w_m)) * pr.dt_s
        return np.where((v > 0.0) & (e_taken > 0.0), e, 0.0)

    def _init_prices_per_band(self) -> None:
        """What the engine-speed state's prices need once: each column's band, and the
        torque each speed change is priced at (the engine's lowest-BSFC torque of the grid
        at the column it changes to)."""
        pr = self.p
        best = pr.lowest_bsfc_torque_index
        self.tau_ref = np.where(best >= 0, pr.tau_e_grid_nm[np.maximum(best, 0)], 0.0)

    def _band_prices(self, v0: np.ndarray, v1: np.ndarray, e_j: np.ndarray,
                     fuel: np.ndarray, si: np.ndarray, col: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
        """The engine-speed state's rows: from a band of power-split (the engine at the
        band's centre speed) into every live power-split column ``(si, col)`` of another
        band the speed change (:meth:`SwitchCosts.split_speed_change`, +inf where MG1
        cannot hold it), within the band nothing, into EV the stop from the band's speed,
        into parallel nothing (the planner synchronises the engine first)."""
        from hev_dp_planner.plan.problem import N_MODES
        pr = self.p
        sw = self.sw
        dt = pr.dt_s
        S = v0.size
        a = (v1 - v0) / dt
        v_mid = 0.5 * (v0 + v1)
        D = pr.n_discrete
        n_slots = e_j.shape[2]
        E = np.zeros((S, D, n_slots))
        F = np.zeros((S, D, n_slots))
        E[:, :N_MODES] = e_j
        F[:, :N_MODES] = fuel
        w_b = pr.band_speed_rad_s                                 # (B,)
        rows = pr.band_state
        if si.size:
            # (pair, band): from every band into the pair's column
            sp = SLOT_SPLIT0 + col
            w_c = self.w_split[col]
            band_c = pr.band_of_column[self.i_w[col]]
            e, f, ok = sw.split_speed_change(
                v_mid[si][:, None], a[si][:, None], w_b[None, :], w_c[:, None],
                self.tau_ref[self.i_w[col]][:, None], dt)
            same = band_c[:, None] == np.arange(w_b.size)[None, :]
            e = np.where(same, 0.0, e)
            f = np.where(same, 0.0, np.where(ok, f, f + SPEED_CHANGE_PENALTY_G))
            E[si[:, None], rows[None, :], sp[:, None]] = e
            F[si[:, None], rows[None, :], sp[:, None]] = f
        # into EV: MG1 stops the engine from the band's speed
        e_stop, _ = sw._spin(v0[:, None], a[:, None], np.broadcast_to(w_b, (S, w_b.size)),
                             0.0, dt)
        for slot in (SLOT_EV, SLOT_EV_BRAKE):
            E[:, rows, slot] = e_stop
        return E, F                 # (into parallel: 0, as the arrays start)

    def _switch_prices(self, v0: np.ndarray, v1: np.ndarray, v_before: np.ndarray,
                       si: np.ndarray, col: np.ndarray):
        """``HevDpProblem._modal_stage``'s switch costs for every step: the fuel (with the
        drivability penalty) and the battery energy per (from-state, slot), (S, N_MODES,
        n_slots) each (:meth:`_switch_soc_prices` turns the energy into SoC at each chunk's
        battery powers), and whether the cut control leads to the cut state. Into
        power-split only at the live (step, column) pairs ``(si, col)`` of
        :meth:`_live_split` (0 elsewhere: no control there meets the step)."""
        from hev_dp_planner.plan.problem import N_MODES, STATE_PARALLEL_CUT
        pr = self.p
        sw = self.sw
        dt = pr.dt_s
        S = v0.size
        a = (v1 - v0) / dt
        w_par_mid = pr.exact.parallel_engine_speed_rad_s(0.5 * (v0 + v1))
        tau_cut = -pr.components.engine.friction_torque_nm(w_par_mid)
        v = v0                          # the switch happens at the step's start
        vc, ac = v[:, None], a[:, None]
        start_fuel = pr.params.engine.start_fuel_g
        n_slots = SLOT_SPLIT0 + self.n_w
        e_j = np.zeros((S, N_MODES, n_slots))
        fuel = np.zeros((S, N_MODES, n_slots))
        impossible = np.zeros((S, N_MODES, n_slots), dtype=bool)
        # EV -> power-split: impact, spin-up from the speed after it, start fuel. With the
        # engine-speed state, in the EV step before (the planner spins the engine up there:
        # its mean speed, acceleration and EV drive), impossible beyond what the battery
        # gives beside that drive; the mode-only state keeps the start at the step's start
        # (``HevDpProblem._modal_stage``)
        if self.speed_state:
            v_sp, a_sp = 0.5 * (v_before + v0), (v0 - v_before) / dt
        else:
            v_sp, a_sp = v, a
        p_start = sw.ev_drive_power_w(v_sp, a_sp) if self.speed_state else None
        if si.size:
            sp = SLOT_SPLIT0 + col
            w_after = np.maximum(self._impact[Mode.SPLIT][0] * v_sp, 0.0)
            # parallel -> power-split: MG1 takes the engine from k G_rf v to the new speed
            w_par0 = pr.exact.parallel_engine_speed_rad_s(v)
            # both spin-ups of every pair in one integration (element by element the same
            # expressions)
            e_sp, f_sp = sw._spin(np.stack([v_sp[si], v[si]], axis=1),
                                  np.stack([a_sp[si], a[si]], axis=1),
                                  np.stack([w_after[si], w_par0[si]], axis=1),
                                  self.w_split[col][:, None], dt, fuelled=True)
            e_st, f_st, e_ps, f_ps = e_sp[:, 0], f_sp[:, 0], e_sp[:, 1], f_sp[:, 1]
            e_st = e_st + self._impact_energy(Mode.SPLIT, v_sp, a_sp)[si]
            e_j[si, Mode.EV, sp] = e_st
            fuel[si, Mode.EV, sp] = f_st + start_fuel
            if self.speed_state:
                assert p_start is not None
                impossible[si, Mode.EV, sp] = ~sw.within_battery(e_st, p_start[si], dt)
                no_ps = ~sw.within_battery(e_ps, sw.ev_drive_power_w(v, a)[si], dt)
                impossible[si, Mode.PARALLEL, sp] = no_ps
                impossible[si, STATE_PARALLEL_CUT, sp] = no_ps
            e_j[si, Mode.PARALLEL, sp] = e_ps
            fuel[si, Mode.PARALLEL, sp] = f_ps
            e_j[si, STATE_PARALLEL_CUT, sp] = e_ps
            fuel[si, STATE_PARALLEL_CUT, sp] = f_ps + start_fuel
        # EV -> parallel (fuelled) and parallel cut: the impact (+ start fuel when fuelled)
        e_en = self._impact_energy(Mode.PARALLEL, v, a)
        e_j[:, Mode.EV, SLOT_PAR] = e_en
        fuel[:, Mode.EV, SLOT_PAR] = start_fuel
        is_cut = tau_cut < 0.0
        e_j[:, Mode.EV, SLOT_CUT] = e_en
        fuel[:, Mode.EV, SLOT_CUT] = np.where(is_cut, 0.0, start_fuel)
        fuel[:, STATE_PARALLEL_CUT, SLOT_PAR] = start_fuel
        fuel[:, STATE_PARALLEL_CUT, SLOT_CUT] = np.where(is_cut, 0.0, start_fuel)
        if self.speed_state:
            e_j, fuel = self._band_prices(v0, v1, e_j, fuel, si, col)
        else:
            # power-split -> EV: the engine spun down from idle
            e_stop, _ = sw._spin(vc, ac, np.full((S, 1), self.idle), 0.0, dt)
            e_j[:, Mode.SPLIT, SLOT_EV] = e_stop[:, 0]
            e_j[:, Mode.SPLIT, SLOT_EV_BRAKE] = e_stop[:, 0]
        pen = pr.switch_penalty_g
        d_mode = pr.state_mode
        penalty = np.where(self.slot_mode[None, :] != d_mode[:, None], pen, 0.0)
        # the cut control's class: the cut state, or parallel when its drag is 0
        if self.speed_state:
            impossible = np.concatenate(
                [impossible, np.zeros((S, e_j.shape[1] - N_MODES, n_slots), dtype=bool)],
                axis=1)
        else:
            p_start = np.full(S, np.nan)                  # unused: starts at the slot's power
        return fuel + penalty[None, :, :], e_j, is_cut, p_start, impossible


def decode(problem: HevDpProblem, steps: np.ndarray, j: np.ndarray):
    """What control ``j[i]`` of step ``steps[i]`` does, for every i at once: the
    :class:`~hev_dp_planner.plan.problem.ControlSet` of :meth:`HevDpProblem.chosen_controls`,
    one entry per (step, control) pair, evaluated with the model's limited demand
    (:func:`~hev_sim_node.model.limited_demand.limited_demand`, its inversion's torques as
    the problem's control sets hold them) on arrays of steps (mode by mode) instead of one
    step at a time."""
    from hev_dp_planner.plan.problem import ControlSet
    pr = problem
    p = pr.params
    model = pr.model
    eng = pr.components.engine
    mot = pr.components.motor
    gen = pr.components.generator
    charge = p.battery.max_charge_power_w
    steps = np.asarray(steps, dtype=np.int64)
    j = np.asarray(j, dtype=np.int64)
    n = steps.size
    v_r = pr.cycle.speed_m_s
    v0, v1 = v_r[steps].astype(float), v_r[steps + 1].astype(float)
    v = 0.5 * (v0 + v1)
    a = (v1 - v0) / pr.dt_s
    moving = (v0 > 0) | (v1 > 0)
    w_m = pr.exact.motor_speed_rad_s(v)
    w_par = pr.exact.parallel_engine_speed_rad_s(v)
    n_par = pr.tau_e_grid_nm.size
    out = {name: np.zeros(n) for name in ('tau_e_nm', 'omega_e_rad_s', 'tau_m_nm',
                                          'tau_g_nm', 'tau_b_nm', 'p_batt_w', 'fuel_rate_g_s')}
    mode = np.zeros(n, dtype=np.int8)
    is_extra = j >= pr.n_controls_paper
    is_ev = (j == 0) | (is_extra & (j == pr.j_ev_brake))
    is_par = ((j >= 1) & (j <= n_par)) | (is_extra & (j == pr.j_parallel_cut))
    is_split = (j > n_par) & ~is_extra
    mach = _MachineAtSpeeds(mot)

    def front(sel: np.ndarray, dem, tau_e: np.ndarray, w_e: np.ndarray, m: int,
              fuel: np.ndarray) -> None:
        tm = np.asarray(dem.demand.tau_m_nm, dtype=float)
        mode[sel] = m
        out['tau_e_nm'][sel] = tau_e
        out['omega_e_rad_s'][sel] = w_e
        out['tau_m_nm'][sel] = tm
        out['tau_b_nm'][sel] = dem.tau_b_nm
        out['p_batt_w'][sel] = tm * w_m[sel] + mach.loss(tm, w_m[sel])
        out['fuel_rate_g_s'][sel] = fuel

    for sel, limit in ((is_ev & ~is_extra, charge), (is_ev & is_extra, 0.0)):
        s = np.flatnonzero(sel)
        if s.size:
            dem = limited_demand(model, Mode.EV, v[s], a[s], moving=moving[s],
                                 charge_limit_w=limit)
            front(s, dem, np.zeros(s.size), np.zeros(s.size), Mode.EV, np.zeros(s.size))
    s = np.flatnonzero(is_par & ~is_extra)
    if s.size:
        tau_e = pr.tau_e_grid_nm[j[s] - 1]
        dem = limited_demand(model, Mode.PARALLEL, v[s], a[s], tau_e_nm=tau_e, moving=moving[s],
                             charge_limit_w=charge)
        front(s, dem, tau_e, w_par[s], Mode.PARALLEL, eng.fuel_rate_g_s(w_par[s], tau_e))
    s = np.flatnonzero(is_par & is_extra)
    if s.size:
        tau_e = -eng.friction_torque_nm(w_par[s])
        dem = limited_demand(model, Mode.PARALLEL, v[s], a[s], tau_e_nm=tau_e, moving=moving[s],
                             charge_limit_w=charge)
        front(s, dem, tau_e, w_par[s], Mode.PARALLEL, np.zeros(s.size))
    s = np.flatnonzero(is_split)
    if s.size:
        i = j[s] - 1 - n_par
        tau_e, w_e = pr._split_tau[i], pr._split_omega[i]
        dem = limited_demand(model, Mode.SPLIT, v[s], a[s], tau_e_nm=tau_e, omega_e_rad_s=w_e,
                             domega_e_rad_s2=0.0, moving=moving[s], charge_limit_w=charge)
        tm = np.asarray(dem.demand.tau_m_nm, dtype=float)
        tg = np.asarray(dem.demand.tau_g_nm, dtype=float)
        w_g = dem.omega_g_rad_s
        mode[s] = Mode.SPLIT
        out['tau_e_nm'][s] = tau_e
        out['omega_e_rad_s'][s] = w_e
        out['tau_m_nm'][s] = tm
        out['tau_g_nm'][s] = tg
        out['tau_b_nm'][s] = dem.tau_b_nm
        out['p_batt_w'][s] = ((mach.loss(tm, w_m[s]) + tg * w_g)
                              + _loss_grid_rows(gen, tg[:, None], w_g[:, None])[:, 0, 0]
                              + tm * w_m[s])
        out['fuel_rate_g_s'][s] = pr._split_fuel[i]
    ok = np.ones(n, dtype=bool)
    return ControlSet(mode, out['tau_e_nm'], out['omega_e_rad_s'], out['tau_m_nm'],
                      out['tau_g_nm'], out['tau_b_nm'], out['p_batt_w'],
                      out['fuel_rate_g_s'], ok)
