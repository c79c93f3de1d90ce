"""The compiled kernel of the DP (dp_kernel, numba) against the pure-numpy path of dp_core:
the same solutions on the problems of the DP tests and on HEV stage tables, its hull, the
choice of the path; conftest.py runs test_dp_core and test_dp_modal on both paths."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from hev_dp_planner.solver import dp_core, dp_kernel
from hev_dp_planner.solver.dp_core import DPGrid, StageTable, TerminalWindow, forward, solve
from hev_dp_planner.solver.dp_modal import ModalStage, forward_modal, solve_modal

from test_dp_core import HULL_KINDS, STATE_INDEPENDENT_CASES, grid_of, hull_points, random_tables

numba = pytest.importorskip('numba')

REL = 1e-12


def _both(fn: Callable[[], Any]) -> tuple[Any, Any]:
    """``fn()`` on the numpy path and on the compiled one."""
    before = dp_kernel._requested
    try:
        dp_kernel.set_backend('numpy')
        a = fn()
        dp_kernel.set_backend('numba')
        b = fn()
    finally:
        dp_kernel.set_backend(before)
    return a, b


def _assert_same(a: Any, b: Any, fields: tuple[str, ...] = (
        'value', 'policy', 'node_low', 'node_high', 'value_low', 'value_high')) -> None:
    """Identical feasibility and policies, values within 1e-12 relative (in practice: to
    the bit, which is asserted too where it holds for every field)."""
    assert a.infeasible_from == b.infeasible_from, (a.message, b.message)
    assert a.no_control_steps == b.no_control_steps
    for name in fields:
        x, y = getattr(a, name), getattr(b, name)
        if x.dtype.kind in 'iu':
            np.testing.assert_array_equal(x, y, err_msg=name)
            continue
        np.testing.assert_array_equal(np.isfinite(x), np.isfinite(y), err_msg=name)
        ok = np.isfinite(x)
        np.testing.assert_allclose(y[ok], x[ok], rtol=REL, atol=REL, err_msg=name)
        np.testing.assert_array_equal(x, y, err_msg=f'{name}: not identical to the bit')
    for key in ('groups_per_step', 'hulls_per_step', 'hull_queries', 'direct_queries',
                'brute_force_states', 'flat_steps'):
        assert a.stats[key] == b.stats[key], key


@pytest.mark.parametrize('seed,N,n_x,n_u,h,dx_scale,centre', STATE_INDEPENDENT_CASES)
def test_kernel_equals_numpy_on_the_dp_core_problems(seed, N, n_x, n_u, h, dx_scale, centre):
    tables = random_tables(seed, N, n_u, dx_scale, h=h)
    grid = grid_of(n_x, h)
    window = TerminalWindow.around(centre, 0.005)
    a, b = _both(lambda: solve(tables, grid, window))
    assert a.feasible
    assert a.stats['hull_queries'] + a.stats['direct_queries'] > 0
    _assert_same(a, b)
    x0 = float(grid.points[int(np.flatnonzero(np.isfinite(a.value[0]))[0])])
    ta, tb = _both(lambda: forward(a, tables, grid, window, x0))
    np.testing.assert_array_equal(ta.control, tb.control)
    np.testing.assert_array_equal(ta.x, tb.x)
    np.testing.assert_array_equal(ta.cost_to_go, tb.cost_to_go)


def test_kernel_equals_numpy_many_groups_mixed_naive_and_dead_steps():
    grid = grid_of(60, 0.002)
    window = TerminalWindow.around(0.07, 0.005)
    tables = random_tables(8, 20, 300, 0.03, h=0.002)   # up to 31 offset groups
    two_d = random_tables(9, 6, 80, 0.01, h=0.002, n_x=60, two_d=True)
    mixed = tables[:7] + two_d + tables[7:]
    for method in ('boundary_line', 'naive'):
        a, b = _both(lambda: solve(mixed, grid, window, method=method))
        _assert_same(a, b)
    dead = random_tables(10, 12, 200, 0.01, h=0.002, dead_steps=(4,))
    a, b = _both(lambda: solve(dead, grid, window))
    assert not a.feasible
    _assert_same(a, b)


def test_kernel_equals_numpy_on_exact_ties():
    """Binary-exact tied totals on hull edges and duplicated optimal controls."""
    rng = np.random.default_rng(3)
    d = rng.uniform(-0.003, 0.003, 120)
    c = 1.0 + 100.0 * d ** 2 + rng.random(120)
    d[77] = d[5] = 0.0011
    c[77] = c[5] = 0.2
    for n_x, h in ((60, 0.01), (8, 0.1)):
        grid = grid_of(n_x, h)
        term = TerminalWindow(grid.x_min, grid.x_last)
        a, b = _both(lambda: solve([StageTable(c, d)] * 6, grid, term))
        _assert_same(a, b)
    h = 0.0625
    grid = DPGrid(0.0, 4.0, h)
    last = StageTable(np.arange(grid.n, dtype=float)[:, None], np.zeros((grid.n, 1)))
    f = rng.uniform(0.0, 0.9, 60)
    cc = 2.0 + rng.random(60)
    f[10], cc[10] = 0.25, 1.0
    f[40], cc[40] = 0.5, 0.75
    a, b = _both(lambda: solve([StageTable(cc, f * h), last], grid, TerminalWindow(0.0, 4.0)))
    _assert_same(a, b)


def test_kernel_equals_numpy_modal():
    rng = np.random.default_rng(5)
    grid = DPGrid(0.1, 0.9, 0.01)
    window = TerminalWindow.around(0.5, 0.005)
    stages = []
    for _ in range(30):
        to = rng.integers(0, 3, 400)
        tabs = []
        for _d in range(3):
            cost = rng.uniform(0.0, 2.0, 400)
            cost[rng.random(400) < 0.2] = np.inf
            tabs.append(StageTable(cost, rng.uniform(-0.04, 0.04, 400)))
        stages.append(ModalStage(tabs, to))
    a, b = _both(lambda: solve_modal(stages, grid, window))
    assert a.feasible
    _assert_same(a, b)
    ta, tb = _both(lambda: forward_modal(a, stages, 0.5, 0))
    np.testing.assert_array_equal(ta.control, tb.control)
    np.testing.assert_array_equal(ta.x, tb.x)


@pytest.fixture(scope='module')
def hev_route():
    from hev_sim_node.model.cycles import get_cycle
    from hev_dp_planner.studies.synthetic_routes import synthetic_route
    return synthetic_route([get_cycle('nedc'), get_cycle('japan_10_15')], 60, seed=3)


@pytest.mark.parametrize('formulation', ['paper', 'drivable'])
@pytest.mark.parametrize('case', [2, 4])
def test_kernel_equals_numpy_on_hev_tables(hev_route, formulation, case):
    from hev_sim_node.model.params import load_vehicle_params
    from hev_dp_planner.plan.problem import CASES, HevDpProblem
    spec = CASES[case]
    problem = HevDpProblem(load_vehicle_params(), hev_route, spec, formulation=formulation)
    stages = [problem.stage(k) for k in range(problem.n_steps)]
    grid = DPGrid(spec.soc_min, spec.soc_max, spec.dx_soc)
    window = TerminalWindow.around(0.6, 0.005)
    fn = solve_modal if formulation == 'drivable' else solve
    a, b = _both(lambda: fn(stages, grid, window))
    assert a.feasible
    assert a.stats['hulls_per_step'] > 0
    _assert_same(a, b)


@pytest.mark.parametrize('case', [2, 4])
def test_kernel_equals_numpy_on_hev_engine_speed_stages(hev_route, case):
    """The engine-speed discrete state (shifted stages, dp_shifted's combination compiled):
    values, policies, boundary nodes to the bit, and the same plan forward."""
    from hev_sim_node.model.params import load_vehicle_params
    from hev_dp_planner.plan.problem import CASES, DEFAULT_SPEED_BAND_RPM, HevDpProblem
    spec = CASES[case]
    problem = HevDpProblem(load_vehicle_params(), hev_route, spec, formulation='drivable',
                           speed_band_rpm=DEFAULT_SPEED_BAND_RPM)
    stages = [problem.stage(k) for k in range(problem.n_steps)]
    assert all(s.shifted for s in stages)
    grid = DPGrid(spec.soc_min, spec.soc_max, spec.dx_soc)
    window = TerminalWindow.around(0.6, 0.005)
    a, b = _both(lambda: solve_modal(stages, grid, window))
    assert a.feasible
    _assert_same(a, b)
    ta, tb = _both(lambda: forward_modal(a, stages, 0.6, 0))
    np.testing.assert_array_equal(ta.control, tb.control)
    np.testing.assert_array_equal(ta.x, tb.x)
    # the soft look-up of the closed loop, inside and outside the feasible tube
    from hev_dp_planner.solver.dp_modal import lookup_modal
    for k in (0, 17, 41):
        for d in range(0, a.n_discrete, 5):
            for x in (0.35, 0.58, 0.6, 0.62, 0.8):
                for pen in (None, 1e4):
                    ra, rb = _both(lambda: lookup_modal(a, stages[k], k, x, d, pen))
                    assert ra == rb, (k, d, x, pen)


@pytest.mark.parametrize('seed', range(4))
def test_kernel_equals_numpy_on_random_shifted_stages(seed):
    """Random shifted stages: jumps off the grid, within the snap tolerance of whole steps,
    impossible switches (+inf), a jump off the grid's end."""
    rng = np.random.default_rng(40 + seed)
    grid = DPGrid(0.0, 1.0, 0.01)
    window = TerminalWindow(0.4, 0.6)
    n_u, D, n_slots = 60, 6, 7
    slot = rng.integers(0, n_slots, n_u)
    to = (slot % D).astype(np.int64)
    stages = []
    for _ in range(12):
        cost = rng.uniform(0.0, 3.0, n_u)
        cost[rng.random(n_u) < 0.1] = np.inf
        dx = rng.uniform(-0.04, 0.04, n_u)
        xc = rng.uniform(0.0, 1.0, (D, n_slots))
        xc[rng.random((D, n_slots)) < 0.15] = np.inf
        xd = rng.uniform(-0.03, 0.03, (D, n_slots))
        xd[rng.random((D, n_slots)) < 0.3] = np.round(xd[0, 0] / grid.dx) * grid.dx + 1e-12
        xd[1, 2] = 0.9
        stages.append(ModalStage.switched(StageTable(cost, dx), to, slot, xc, xd,
                                          shifted=True))
    a, b = _both(lambda: solve_modal(stages, grid, window))
    assert a.feasible
    _assert_same(a, b)


@pytest.mark.parametrize('kind', HULL_KINDS)
def test_kernel_hull_minimises_every_slope_and_matches_numpy(kind):
    from hev_dp_planner.solver import dp_kernel_numba as kn
    rng = np.random.default_rng(7)
    f, c = hull_points(kind, rng)
    HI = np.empty(f.size, dtype=np.int64)
    HS = np.empty(f.size)
    h = kn.lower_hull(f, c, 0, f.size, HI, HS)
    hull = HI[:h]
    assert np.all(np.diff(f[hull]) > 0.0)
    np.testing.assert_array_equal(HS[:h - 1], np.diff(c[hull]) / np.diff(f[hull]))
    for s in np.concatenate((rng.normal(0.0, 5.0, 200), [0.0, 1.5, -1e6, 1e6])):
        brute = np.min(c + f * s)
        assert np.min(c[hull] + f[hull] * s) == pytest.approx(brute, rel=1e-12, abs=1e-12)
    if kind != 'collinear':  # the same vertices as the numpy hull
        np.testing.assert_array_equal(hull, dp_core._lower_hull(f, c), err_msg=kind)
    # points collinear to round-off: either hull may keep some of them as vertices (the
    # one place where the two paths may differ, by round-off: see dp_kernel)


def test_backend_choice_and_errors():
    before = dp_kernel._requested
    try:
        dp_kernel.set_backend('numpy')
        assert dp_kernel.backend() == 'numpy' and not dp_kernel.enabled()
        dp_kernel.set_backend('numba')
        assert dp_kernel.backend() == 'numba'
        assert dp_kernel.jit_seconds() > 0.0
        with pytest.raises(ValueError, match="HEV_DP_KERNEL = 'fortran'"):
            dp_kernel.set_backend('fortran')
    finally:
        dp_kernel.set_backend(before)
    # the environment variable, read at import; a bad value names itself
    env = dict(os.environ, HEV_DP_KERNEL='numpy')
    code = 'from hev_dp_planner.solver import dp_kernel; print(dp_kernel.backend())'
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == 'numpy', out.stderr
    env['HEV_DP_KERNEL'] = 'gpu'
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True)
    assert out.returncode != 0 and "HEV_DP_KERNEL = 'gpu'" in out.stderr


def test_kernel_equals_numpy_when_a_hull_has_more_vertices_than_kept():
    """Every control on a parabola: hulls of hundreds of vertices, more than the kernel
    keeps per group (rebuilt at every use), the same table object at every step."""
    h = 0.01
    d = np.linspace(-0.0149, 0.0149, 900)  # three offset groups of 300 points
    table = StageTable(1.0 + 50.0 * (d / h) ** 2, d)
    grid = grid_of(40, h)
    window = TerminalWindow.around(0.2, 0.005)
    a, b = _both(lambda: solve([table] * 8, grid, window))
    assert a.feasible
    assert a.stats['hull_points_per_hull'] > dp_kernel.HULL_CAP
    _assert_same(a, b)


def test_auto_loads_numba_only_for_a_problem_that_pays_for_it():
    """``auto`` in a fresh process: a small solve stays on numpy (numba not even imported),
    a big enough one loads the kernel, after which every problem uses it."""
    code = '\n'.join([
        'import sys, numpy as np',
        'from hev_dp_planner.solver import dp_kernel',
        'from hev_dp_planner.solver.dp_core import DPGrid, StageTable, TerminalWindow, solve',
        'rng = np.random.default_rng(1)',
        'd = rng.uniform(-0.02, 0.02, 400)',
        't = StageTable(1.0 + (d / 0.01) ** 2, d)',
        'g, w = DPGrid(0.1, 0.9, 0.01), TerminalWindow(0.45, 0.55)',
        'a = solve([t] * 20, g, w)',
        "print(dp_kernel.backend(), 'numba' in sys.modules)",
        'assert dp_kernel.consider(3000, 10000)',
        'b = solve([t] * 20, g, w)',
        "print(dp_kernel.backend(), np.array_equal(a.value, b.value))",
    ])
    env = dict(os.environ, HEV_DP_KERNEL='auto')
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ['numpy', 'False', 'numba', 'True'], out.stdout


@pytest.mark.parametrize('backend', ['numpy', 'numba'])
def test_prepare_gathered_equals_preparing_the_gathered_sub_table(backend):
    """dp_core._prepare_gathered (a compact modal stage's pair, gathered in the kernel)
    against _prepare of the sub-table numpy gathers, then the value update of both."""
    rng = np.random.default_rng(4)
    n_u, h, n_x = 3000, 0.01, 60
    cost = rng.uniform(0.0, 2.0, n_u)
    cost[rng.random(n_u) < 0.2] = np.inf
    base = StageTable(cost, rng.uniform(-0.03, 0.03, n_u))
    slot = rng.integers(0, 5, n_u)
    xc, xd = rng.uniform(0.0, 0.5, 5), rng.uniform(-0.002, 0.002, 5)
    V = 1.0 + ((np.arange(n_x) - 30.0) / 10.0) ** 2
    V[:3] = np.inf
    nodes = dp_core._Nodes(2.5, 7.0, 55.25, 6.0, V)
    before = dp_kernel._requested
    try:
        dp_kernel.set_backend(backend)
        for idx in (np.flatnonzero(slot != 2), np.flatnonzero(slot == 4)[:7]):
            for extra in (False, True):
                if extra:
                    want = StageTable(base.cost[idx] + xc[slot[idx]], base.dx[idx] + xd[slot[idx]])
                    got = dp_core._prepare_gathered(3, base, idx, h, n_x, True, slot, xc, xd)
                else:
                    want = StageTable(base.cost[idx], base.dx[idx])
                    got = dp_core._prepare_gathered(3, base, idx, h, n_x, True)
                ref = dp_core._prepare(3, want, h, n_x, True)
                for name in ('n_u', 'empty', 'flat', 'umin', 'umax'):
                    assert getattr(got, name) == getattr(ref, name), name
                for name in ('J', 'c', 'u', 'top', 'bot'):
                    np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), name)
                st = dp_core._Stats()
                apply = dp_core._apply_flat if ref.flat else (
                    lambda p, nd, n: dp_core._apply_groups(p, nd, n, st))
                va, ja = apply(ref, nodes, n_x)
                vb, jb = apply(got, nodes, n_x)
                np.testing.assert_array_equal(va, vb)
                np.testing.assert_array_equal(ja, jb)
                assert np.isfinite(va).any()
        with pytest.raises(dp_core.TableError, match='together'):
            dp_core._prepare_gathered(3, base, idx, h, n_x, True, slot, xc, None)
    finally:
        dp_kernel.set_backend(before)


def test_read_only_and_strided_tables_reuse_the_compiled_kernel():
    """Tables of read-only or strided arrays are copied for the kernel, not compiled for:
    the number of compiled versions stays, the solution is the numpy path's."""
    from hev_dp_planner.solver import dp_kernel_numba as kn
    rng = np.random.default_rng(6)
    tables = []
    for k in range(12):
        d = rng.uniform(-0.02, 0.02, 600)
        c = 1.0 + (d / 0.01 - 0.3) ** 2 + rng.random(600)
        if k % 2:
            c.flags.writeable = False
            d.flags.writeable = False
            tables.append(StageTable(c, d))
        else:
            tables.append(StageTable(np.repeat(c, 2)[::2], np.repeat(d, 2)[::2]))
    grid = grid_of(50, 0.01)
    window = TerminalWindow.around(0.25, 0.005)
    _both(lambda: None)  # the kernel loaded (and warmed)
    fns = (kn.prepare_1d, kn.apply_groups, kn.apply_flat, kn.bellman_1d)
    before = [len(f.signatures) for f in fns]
    a, b = _both(lambda: solve(tables, grid, window))
    _both(lambda: forward(b, tables, grid, window, 0.25))
    assert [len(f.signatures) for f in fns] == before
    _assert_same(a, b)


@pytest.mark.parametrize('name', ['scipy', 'coverage'])
def test_loading_the_kernel_leaves_scipy_unimported_and_importable(name):
    """numba's BLAS check is kept from importing scipy while the kernel loads (the kernel
    needs no linear algebra), and its coverage support from importing coverage.py (no
    measurement runs); both can be imported afterwards as usual."""
    code = '\n'.join([
        'import sys',
        'from hev_dp_planner.solver import dp_kernel',
        "dp_kernel.set_backend('numba')",
        f"print({name!r} in sys.modules)",
        'try:',
        f'    import {name} as mod',
        'except ImportError:',
        "    print('absent')",
        'else:',
        "    print(mod.__name__)",
    ])
    env = {k: v for k, v in os.environ.items() if not k.startswith('COV_CORE')}
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         env=env)
    assert out.returncode == 0, out.stderr
    first, second = out.stdout.split()
    assert first == 'False'
    assert second in (name, 'absent')
