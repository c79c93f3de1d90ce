"""The switch prices made cheap (issue 11) held to what they were: the spin integration
against SwitchCosts._spin as first written (one midpoint after the other), the compiled
integration and loss map against the numpy path, the batch tables' prices on both paths,
and the engine-speed state's tables evaluated at the bands' centres only against the whole
grid. Every comparison is to the bit."""

from __future__ import annotations

import numpy as np
import pytest

from hev_sim_node.model.cycles import get_cycle
from hev_sim_node.model.params import load_vehicle_params
from hev_sim_node.model.reference_data import find_shared_data
from hev_sim_node.model.switching import _N_POINTS as N_POINTS
from hev_sim_node.model.switching import SwitchCosts

from hev_dp_planner.plan import stage_batch, switch_kernel
from hev_dp_planner.plan.problem import CASES, DEFAULT_SPEED_BAND_RPM, HevDpProblem
from hev_dp_planner.solver import dp_kernel
from hev_dp_planner.studies.synthetic_routes import synthetic_route


def _has_numba() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


needs_numba = pytest.mark.skipif(not _has_numba(), reason='numba is not installed')


@pytest.fixture
def backend():
    """Restores the process's kernel path after a test that sets it."""
    before = dp_kernel._requested
    yield dp_kernel.set_backend
    dp_kernel.set_backend(before)


@pytest.fixture(scope='module')
def params():
    return load_vehicle_params()


@pytest.fixture(scope='module')
def route():
    sources = [get_cycle('nedc'), get_cycle('japan_10_15')]
    data = find_shared_data(required=False)
    if data is not None and (data / 'cycles' / 'cycle_udds.csv').exists():
        sources.append(get_cycle(data / 'cycles' / 'cycle_udds.csv'))
    return synthetic_route(sources, 120, seed=5)


@pytest.fixture(scope='module')
def problem(params, route):
    return HevDpProblem(params, route, CASES[2], 'exact', formulation='drivable',
                        speed_band_rpm=DEFAULT_SPEED_BAND_RPM)


def _costs(problem, array: bool = False) -> SwitchCosts:
    cls = stage_batch._ArraySwitchCosts if array else SwitchCosts
    return cls(problem.exact, problem.components, problem.params.engine.start_fuel_g)


def _spin_as_first_written(self, v, a, w_from, w_to, dt_s, fuelled=False):
    """SwitchCosts._spin at 4b55fc5, verbatim: one midpoint after the other."""
    w0, w1 = np.broadcast_arrays(np.asarray(w_from, dtype=float),
                                 np.asarray(w_to, dtype=float))
    alpha = (w1 - w0) / dt_s
    frac = (np.arange(N_POINTS) + 0.5) / N_POINTS
    ramp = np.maximum(w0[..., None] + (w1 - w0)[..., None] * frac, 0.0)
    # the planner counts the drag along the whole ramp (a start that stalls below the
    # firing speed is worse than one that overshoots its target a little)
    tau_mean = self.engine_torque_on_ramp_nm(ramp, False).mean(axis=-1)
    c = self.model.split_matrix()
    g = self.model.g_rf
    e1 = self._eps1
    tau_g = (c[0, 0] * alpha + c[0, 1] * a - tau_mean) / (1 + e1)            # eq. (32)
    # MG2 makes up for the torque PG1 puts on the ring (eq. 18a at the sun)
    tau_cl = self.model.k * (tau_mean - self._i_e * alpha) - self._i_r1 * g * a
    w_m = self._eps2 * g * v                                              # eq. (15)
    tau_m0 = self._ev_motor_torque(v, a)
    tau_m = tau_m0 - tau_cl / self._eps2
    gen, mot = self.components.generator, self.components.motor
    eng = self.components.engine
    p_m = (tau_m - tau_m0) * w_m + mot.loss_w(tau_m, w_m) - mot.loss_w(tau_m0, w_m)
    h = dt_s / N_POINTS
    w = w0.astype(float).copy()
    energy = np.zeros(w.shape)
    fuel = np.zeros(w.shape)

    def accel(w_now):
        dw = (self.engine_torque_on_ramp_nm(w_now, fuelled) + (1 + e1) * tau_g
              - c[0, 1] * a) / c[0, 0]
        return np.where((w_now <= 0.0) & (dw < 0.0), 0.0, dw)   # held at rest
    for _ in range(N_POINTS):
        w_mid = np.maximum(w + 0.5 * h * accel(w), 0.0)
        w_g = (1 + e1) * w_mid - e1 * g * v                               # eq. (16)
        energy += (tau_g * w_g + gen.loss_w(tau_g, w_g) + p_m) * h
        if fuelled:
            fuel += self.fade_in(w_mid) * eng.fuel_rate_g_s(w_mid, 0.0) * h
        w = np.maximum(w + h * accel(w_mid), 0.0)
    return energy, fuel



def _steps(problem, n=40):
    v = problem.cycle.speed_m_s
    k = np.arange(min(n, v.size - 1))
    return v[k].astype(float), (v[k + 1] - v[k]).astype(float) / problem.dt_s


@pytest.mark.parametrize('fuelled', [True, False])
def test_spin_equals_the_midpoint_loop_as_first_written(problem, fuelled, backend):
    """One point (Python floats: the model's scalar formulas), a point's array of target
    speeds, and arrays of steps (the batch tables' layouts), numpy path."""
    backend('numpy')
    sw = _costs(problem)
    idle = problem.params.engine.idle_speed_rpm * np.pi / 30.0
    w_to = problem.band_speed_rad_s
    for v, a, w0, w1 in ((12.0, 0.4, idle, 0.0), (0.0, 0.0, 0.0, 2.0 * idle),
                         (8.0, -0.6, 30.0, w_to), (15.0, 0.2, idle, w_to)):
        got = sw._spin(v, a, w0, w1, 1.0, fuelled=fuelled)
        ref = _spin_as_first_written(sw, v, a, w0, w1, 1.0, fuelled=fuelled)
        for x, y in zip(got, ref):
            assert np.shape(x) == np.shape(y) and np.array_equal(x, y)
    arr = _costs(problem, array=True)
    v0, a = _steps(problem)
    w_from = np.stack([0.9 * v0, problem.exact.parallel_engine_speed_rad_s(v0)], axis=1)
    for args in ((v0[:, None], a[:, None], np.broadcast_to(w_to, (v0.size, w_to.size)), 0.0),
                 (v0[:, None, None], a[:, None, None], w_from[:, :, None],
                  w_to[None, None, :])):
        got = arr._spin(*args, 1.0, fuelled=fuelled)
        ref = _spin_as_first_written(arr, *args, 1.0, fuelled=fuelled)
        for x, y in zip(got, ref):
            assert x.shape == y.shape and np.array_equal(x, y)


def _random_integration_inputs(n=700, seed=11):
    rng = np.random.default_rng(seed)
    w0 = rng.uniform(-20.0, 500.0, n)
    w0[:50] = 0.0                                   # at rest (held there)
    tau_g = rng.uniform(-150.0, 150.0, n)           # beyond MG1's envelope too
    a = rng.uniform(-2.0, 2.0, n)
    v = rng.uniform(0.0, 40.0, n)
    p_m = rng.uniform(-3e3, 3e3, n)
    return w0, tau_g, a, v, p_m


@needs_numba
@pytest.mark.parametrize('fuelled', [True, False])
def test_compiled_integration_equals_numpy(problem, fuelled, backend):
    backend('numpy')
    sw = _costs(problem)
    w0, tau_g, a, v, p_m = _random_integration_inputs()
    ref = sw._integrate(w0, tau_g, a, v, p_m, 1.0, fuelled)
    backend('numba')
    got = switch_kernel.integrate(sw, w0, tau_g, a, v, p_m, 1.0, N_POINTS, fuelled)
    for x, y in zip(got, ref):
        assert np.array_equal(x, y)
    # the layouts of the batch tables (broadcast arguments, a 3-D block)
    w0b = w0[:600].reshape(20, 2, 15)
    got = switch_kernel.integrate(sw, w0b, tau_g[:600].reshape(20, 2, 15),
                                  a[:20, None, None], v[:20, None, None],
                                  p_m[:600].reshape(20, 2, 15), 1.0, N_POINTS, fuelled)
    backend('numpy')
    ref = sw._integrate(w0b, tau_g[:600].reshape(20, 2, 15), a[:20, None, None],
                        v[:20, None, None], p_m[:600].reshape(20, 2, 15), 1.0, fuelled)
    for x, y in zip(got, ref):
        assert x.shape == (20, 2, 15) and np.array_equal(x, y)


@needs_numba
@pytest.mark.parametrize('machine', ['generator', 'motor'])
def test_compiled_loss_map_equals_loss_w(problem, machine, backend):
    backend('numba')
    m = getattr(problem.components, machine)
    rng = np.random.default_rng(7)
    tau = rng.uniform(-1.5, 1.5, 4000) * m.params.max_torque_nm
    omega = rng.uniform(-1.2, 1.2, 4000) * m.params.max_speed_rad_s
    tau[:40] = 0.0
    omega[20:60] = 0.0
    assert np.array_equal(switch_kernel.machine_loss(m, tau, omega), m.loss_w(tau, omega))
    got = switch_kernel.machine_loss(m, tau[:100, None], omega[None, :30])
    assert got.shape == (100, 30)
    assert np.array_equal(got, m.loss_w(tau[:100, None], omega[None, :30]))


def _tables(problem, all_columns=False):
    bt = stage_batch.BatchTables(problem, all_columns=all_columns)
    todo = {}
    for k in range(problem.n_steps):
        todo.setdefault(problem._key(k), k)
    return bt, bt.tables(list(todo.values()))


def _used(stage):
    """The slots with a feasible control in the stage (the prices the DP can use)."""
    out = np.zeros(stage.extra_cost.shape[1], dtype=bool)
    out[np.unique(stage.slot[np.isfinite(stage.base.cost)])] = True
    return out


def _route_and_previous(problem, bt=None):
    """Each step's route speeds and the speed before it (a start is spun up there), with
    every (step, power-split column) pair of ``bt``'s priced columns."""
    v = problem.cycle.speed_m_s.astype(float)
    out = (v[:-1], v[1:], problem.speed_before_m_s)
    if bt is None:
        return out
    si, col = np.meshgrid(np.arange(v.size - 1), bt.split_cols, indexing='ij')
    return out + (si.ravel(), col.ravel())


@needs_numba
def test_switch_prices_equal_on_both_paths(problem, backend):
    got = {}
    for name in ('numpy', 'numba'):
        backend(name)
        bt = stage_batch.BatchTables(problem)
        got[name] = (bt._switch_prices(*_route_and_previous(problem, bt)),
                     _tables(problem)[1])
    for x, y in zip(got['numpy'][0], got['numba'][0]):
        assert np.array_equal(x, y)
    for s, t in zip(got['numpy'][1], got['numba'][1]):
        for f in ('extra_cost', 'extra_dx'):
            assert np.array_equal(getattr(s, f), getattr(t, f))
        assert np.array_equal(s.base.cost, t.base.cost)
        assert np.array_equal(s.base.dx, t.base.dx)


def test_centre_columns_give_the_tables_of_the_whole_grid(problem):
    """With the engine-speed state only the bands' centre columns of power-split are
    evaluated: the tables are those of the whole grid with the other columns made
    infeasible, to the bit, and so are the prices of every slot the DP can use."""
    bt, fast = _tables(problem)
    assert bt.compact and bt.n_u_eval < bt.n_u
    ref_bt, ref = _tables(problem, all_columns=True)
    assert not ref_bt.compact
    for s, t in zip(fast, ref):
        assert np.array_equal(s.base.cost, t.base.cost)
        assert np.array_equal(s.base.dx, t.base.dx)
        assert s.to_state is bt.to_state[True] or s.to_state is bt.to_state[False]
        used = _used(t)
        assert np.array_equal(_used(s), used)
        for f in ('extra_cost', 'extra_dx'):
            assert np.array_equal(getattr(s, f)[:, used], getattr(t, f)[:, used])


def test_prices_of_the_centre_columns_equal_those_of_every_column(problem):
    """The switch prices are computed for the bands' centre columns only (power-split runs
    nowhere else): those are the prices every column's computation gives them."""
    bt = stage_batch.BatchTables(problem)
    fast = bt._switch_prices(*_route_and_previous(problem, bt))
    centre = bt.split_cols
    bt.split_cols = np.flatnonzero(bt.split_ok_static.any(axis=0))
    assert bt.split_cols.size > centre.size
    every = bt._switch_prices(*_route_and_previous(problem, bt))
    slots = np.concatenate([np.arange(stage_batch.SLOT_SPLIT0),
                            stage_batch.SLOT_SPLIT0 + centre])
    for x, y in zip(fast[:2] + fast[4:], every[:2] + every[4:]):   # fuel, energy, impossible
        assert np.array_equal(x[:, :, slots], y[:, :, slots])
    assert np.array_equal(fast[2], every[2]) and np.array_equal(fast[3], every[3])


def test_prices_at_the_live_columns_are_those_of_every_column(problem):
    """A stage's power-split slots are priced only where some control of the column meets
    the step: at every slot the DP can use, the prices are those computed at every (step,
    column) pair, to the bit, and the other slots cost no SoC."""
    bt, stages = _tables(problem)
    steps = list(range(problem.n_steps))
    v0, v1, vb, si, col = _route_and_previous(problem, bt)
    cost, _dx, p_b = bt._chunk(v0, v1, with_power=True)
    fuel, e_j, _cut, p_start, impossible = bt._switch_prices(v0, v1, vb, si, col)
    xc, xd = bt._switch_soc_prices(cost, p_b, fuel, e_j, p_start, impossible, si, col)
    split_used = 0
    for k in steps:
        s = problem.stage(k)
        used = _used(s)
        assert np.array_equal(s.extra_cost[:, used], xc[k][:, used])
        assert np.array_equal(s.extra_dx[:, used], xd[k][:, used])
        unused_split = ~used
        unused_split[:stage_batch.SLOT_SPLIT0] = False
        assert not s.extra_dx[:, unused_split].any()
        split_used += int(used[stage_batch.SLOT_SPLIT0:].sum())
    assert split_used > problem.n_steps            # power-split in many steps


def test_packed_stage_unpacks_to_the_same_stage(problem):
    """A table worker sends the evaluated controls only (the stages list those); the stage
    unpacked is the one packed, to the bit."""
    bt, stages = _tables(problem)
    for s in stages[:20]:
        packed = bt.pack(s)
        assert packed[0] == 'listed' and packed[1].size == bt.n_u_eval < bt.n_u
        t = bt.unpack(packed)
        assert t.listed is s.listed
        assert np.array_equal(t.base.cost, s.base.cost)
        assert np.array_equal(t.base.dx, s.base.dx)
        assert t.to_state is s.to_state and t.slot is s.slot
        assert np.array_equal(t.extra_cost, s.extra_cost)
        assert np.array_equal(t.extra_dx, s.extra_dx)


def test_huge_pages_are_off_while_tables_are_built_and_restored(problem, monkeypatch):
    from numpy._core import multiarray
    monkeypatch.delenv('NUMPY_MADVISE_HUGEPAGE', raising=False)
    seen = []
    bt = stage_batch.BatchTables(problem)
    real = bt._chunk

    def spy(*a, **k):
        seen.append(multiarray._get_madvise_hugepage())
        return real(*a, **k)
    monkeypatch.setattr(bt, '_chunk', spy)
    before = multiarray._set_madvise_hugepage(True)
    try:
        bt.tables([0, 1, 2])
        assert seen and not any(seen)
        assert multiarray._get_madvise_hugepage()
        seen.clear()
        monkeypatch.setenv('NUMPY_MADVISE_HUGEPAGE', '1')     # the user's choice stays
        bt.tables([3, 4])
        assert seen and all(seen)
    finally:
        multiarray._set_madvise_hugepage(before)
