"""Tests of the generic DP core: fast solver against the reference, exact optima,
the boundary-line method against the naive one, closed-loop look-up, error reporting."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hst

from hev_dp_planner.solver import dp_core
from hev_dp_planner.solver.dp_core import (DPGrid, DPSolution, StageTable, TerminalWindow, forward,
                                           lookup, solve)
from hev_dp_planner.solver.dp_reference import reference_nodes, reference_q_values, reference_solve
from hev_dp_planner.errors import DPError, GridError, InfeasibleError, TableError

pytestmark = pytest.mark.filterwarnings('error::RuntimeWarning')


# ---------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------


def grid_of(n_x: int, h: float, x_min: float = 0.01) -> DPGrid:
    grid = DPGrid(x_min, x_min + (n_x - 1) * h + 1e-9, h)
    assert grid.n == n_x
    return grid


def random_tables(seed: int, N: int, n_u: int, dx_scale: float, *, h: float,
                  n_x: int | None = None, two_d: bool = False, inf_frac: float = 0.1,
                  aligned_frac: float = 0.1, dead_steps: tuple[int, ...] = ()) -> list[StageTable]:
    """Convex-ish costs plus noise; some controls +inf, some landing exactly on the grid."""
    rng = np.random.default_rng(seed)
    tables = []
    for k in range(N):
        m = int(rng.integers(max(1, n_u // 2), n_u + 1))
        d = rng.uniform(-dx_scale, dx_scale, m)
        aligned = rng.random(m) < aligned_frac
        d[aligned] = rng.integers(-2, 3, aligned.sum()) * (h / 2.0)
        shift = rng.uniform(-0.5, 0.5)
        c = 1.0 + 3.0 * (d / dx_scale - shift) ** 2 + 0.3 * rng.random(m)
        c[rng.random(m) < inf_frac] = np.inf
        if k in dead_steps:
            c[:] = np.inf
        if two_d:
            assert n_x is not None
            xs = np.linspace(0.0, 1.0, n_x)[:, None]
            d2 = d[None, :] * (1.0 + 0.3 * xs) + 0.05 * dx_scale * rng.standard_normal((n_x, m))
            c2 = c[None, :] * (1.0 + 0.5 * xs) + 0.01 * rng.random((n_x, m))
            c2[rng.random((n_x, m)) < 0.05] = np.inf
            d2[~np.isfinite(c2)] = np.nan  # dx is free where the cost is +inf
            tables.append(StageTable(c2, d2))
        else:
            tables.append(StageTable(c, d))
    return tables


def assert_same_solution(fast: DPSolution, ref: DPSolution, tables: list[StageTable],
                         rtol: float = 1e-9) -> dict[str, float]:
    """Same feasibility report, same finite states, values within rtol, same policy where
    the reference's minimum is not tied (checked with the reference's own Q-values)."""
    assert fast.infeasible_from == ref.infeasible_from, (fast.message, ref.message)
    assert fast.no_control_steps == ref.no_control_steps
    fin = np.isfinite(ref.value)
    np.testing.assert_array_equal(np.isfinite(fast.value), fin)
    np.testing.assert_array_equal(fast.policy >= 0, ref.policy >= 0)
    rel = 0.0
    if fin.any():
        err = np.abs(fast.value[fin] - ref.value[fin]) / np.maximum(1.0, np.abs(ref.value[fin]))
        rel = float(err.max())
        assert rel <= rtol, f'max relative value difference {rel:.3e}'
    if fast.feasible:
        for name in ('x_low', 'x_high', 'value_low', 'value_high'):
            a, b = getattr(fast, name), getattr(ref, name)
            np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=name)
            ok = np.isfinite(b)
            np.testing.assert_allclose(a[ok], b[ok], rtol=1e-9, atol=1e-12, err_msg=name)
    grid = ref.grid
    xs = grid.points
    differ = np.argwhere(fast.policy != ref.policy)
    for k, i in differ:
        P, W = reference_nodes(ref, int(k) + 1)
        q = reference_q_values(tables[k], grid, P, W, float(xs[i]))
        jf, jr = int(fast.policy[k, i]), int(ref.policy[k, i])
        assert abs(q[jf] - q[jr]) <= 1e-9 * (1.0 + abs(q[jr])), (
            f'policy differs at step {k}, state {i} without a tie: fast j={jf} '
            f'Q={q[jf]!r}, reference j={jr} Q={q[jr]!r}')
    return {'rel': rel, 'policy_differences': float(len(differ))}


class CountingProvider:
    """A lazy provider that records every stage(k) call."""

    def __init__(self, tables: list[StageTable]) -> None:
        self.tables = tables
        self.calls: list[int] = []

    @property
    def n_steps(self) -> int:
        return len(self.tables)

    def stage(self, k: int) -> StageTable:
        self.calls.append(k)
        return self.tables[k]


# ---------------------------------------------------------------------------------------
# fast solver == reference solver
# ---------------------------------------------------------------------------------------

STATE_INDEPENDENT_CASES = [
    # seed, N, n_x, n_u, h, dx_scale, window centre
    (1, 40, 10, 500, 0.1, 0.02, 0.6),     # coarse grid, window between grid points
    (2, 20, 99, 300, 0.01, 0.003, 0.6),   # fine grid, realistic dx
    (3, 60, 25, 200, 0.04, 0.05, 0.53),   # several offset groups
    (4, 25, 50, 400, 0.002, 0.01, 0.06),  # many offset groups, hull path
    (5, 30, 99, 250, 0.01, 0.02, 0.45),   # window holding a grid point
]


@pytest.mark.parametrize('seed,N,n_x,n_u,h,dx_scale,centre', STATE_INDEPENDENT_CASES)
def test_fast_matches_reference_state_independent(seed, N, n_x, n_u, h, dx_scale, centre):
    tables = random_tables(seed, N, n_u, dx_scale, h=h)
    grid = grid_of(n_x, h)
    term = TerminalWindow.around(centre, 0.005)
    fast = solve(tables, grid, term)
    ref = reference_solve(tables, grid, term)
    assert fast.feasible, fast.message
    assert np.isfinite(fast.value[0]).sum() >= 2
    out = assert_same_solution(fast, ref, tables)
    # total cost from an off-grid start agrees (the brief asks 0.1 %; it is ~1e-12)
    x0 = centre + 0.3 * h
    vf, vr = fast.value_at(0, x0), ref.value_at(0, x0)
    if math.isfinite(vr):
        assert abs(vf - vr) <= 1e-3 * abs(vr), (vf, vr)
    assert out['rel'] < 1e-9


@pytest.mark.parametrize('seed,N,n_x,n_u,h,dx_scale', [
    (11, 20, 20, 100, 0.05, 0.04),
    (12, 30, 12, 80, 0.08, 0.1),
    (13, 15, 40, 60, 0.02, 0.02),
])
def test_fast_matches_reference_state_dependent(seed, N, n_x, n_u, h, dx_scale):
    tables = random_tables(seed, N, n_u, dx_scale, h=h, n_x=n_x, two_d=True)
    grid = grid_of(n_x, h)
    centre = grid.x_min + 0.55 * (grid.x_last - grid.x_min)
    term = TerminalWindow.around(centre, 0.005)
    fast = solve(tables, grid, term)
    ref = reference_solve(tables, grid, term)
    assert fast.feasible, fast.message
    assert_same_solution(fast, ref, tables)


def test_fast_matches_reference_mixed_and_naive():
    """1-D and 2-D tables in one problem; and the naive method on a fine grid."""
    h, n_x = 0.02, 30
    one = random_tables(21, 12, 120, 0.03, h=h)
    two = random_tables(22, 12, 90, 0.03, h=h, n_x=n_x, two_d=True)
    tables = [one[k] if k % 3 else two[k] for k in range(12)]
    grid = grid_of(n_x, h)
    for method, centre in (('boundary_line', 0.31), ('naive', 0.31), ('naive', 0.3)):
        term = TerminalWindow.around(centre, 0.005)
        fast = solve(tables, grid, term, method=method)
        ref = reference_solve(tables, grid, term, method=method)
        assert_same_solution(fast, ref, tables)


def test_fast_matches_reference_many_offset_groups():
    """dx spans 100 grid cells (> 64 offset groups): the flat brute-force path."""
    h = 0.002
    tables = random_tables(8, 6, 150, 0.1, h=h)
    grid = grid_of(200, h)
    term = TerminalWindow.around(0.2, 0.005)
    fast = solve(tables, grid, term)
    assert fast.stats['flat_steps'] == 6 and fast.feasible
    assert_same_solution(fast, reference_solve(tables, grid, term), tables)


@settings(max_examples=60, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(seed=hst.integers(0, 10**6), n_x=hst.integers(2, 30), n_u=hst.integers(1, 70),
       N=hst.integers(1, 6), h=hst.sampled_from([0.1, 0.05, 0.01]),
       scale=hst.sampled_from([0.3, 1.0, 3.0]), two_d=hst.booleans(),
       lo_off=hst.sampled_from([0.0, 0.5, 0.37]), width=hst.sampled_from([0.0, 0.01, 0.1, 0.3]))
def test_fast_matches_reference_random_small(seed, n_x, n_u, N, h, scale, two_d, lo_off, width):
    """Small random problems, many landing exactly on grid points or on the window edges."""
    tables = random_tables(seed, N, n_u, scale * h, h=h, n_x=n_x, two_d=two_d, inf_frac=0.3,
                           aligned_frac=0.4)
    grid = grid_of(n_x, h, x_min=0.0)
    lo = grid.x_min + (n_x // 2 + lo_off) * h
    term = TerminalWindow(lo, lo + width)
    for method in ('boundary_line', 'naive'):
        fast = solve(tables, grid, term, method=method, prefetch=bool(seed % 2))
        ref = reference_solve(tables, grid, term, method=method)
        assert_same_solution(fast, ref, tables)


# ---------------------------------------------------------------------------------------
# lower convex hull (the fast reduction)
# ---------------------------------------------------------------------------------------


HULL_KINDS = ['cloud', 'parabola', 'collinear', 'duplicates', 'one_f', 'two', 'big_cloud',
              'big_parabola']


def hull_points(kind: str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Points (f, c) of one offset group for the hull tests (also of test_dp_kernel)."""
    m = 3000 if kind.startswith('big') else 200
    f = rng.uniform(0.0, 0.999, m)
    if kind in ('cloud', 'big_cloud'):
        c = 3.0 * (f - 0.4) ** 2 + rng.exponential(0.2, m)
    elif kind in ('parabola', 'big_parabola'):
        c = 5.0 * (f - 0.3) ** 2  # every point on the hull
    elif kind == 'collinear':
        c = 2.0 - 1.5 * f
    elif kind == 'duplicates':
        f = rng.choice(np.linspace(0.0, 0.9, 7), m)
        c = rng.choice([1.0, 1.5, 2.0], m)
    elif kind == 'one_f':
        f = np.full(m, 0.25)
        c = rng.uniform(1.0, 2.0, m)
    else:
        f, c = np.array([0.1, 0.7]), np.array([2.0, 1.0])
    return f, c


@pytest.mark.parametrize('kind', HULL_KINDS)
def test_lower_hull_minimises_every_slope(kind):
    rng = np.random.default_rng(7)
    f, c = hull_points(kind, rng)
    hull = dp_core._lower_hull(f, c)
    assert np.all(np.diff(f[hull]) > 0.0)
    for s in np.concatenate((rng.normal(0.0, 5.0, 200), [0.0, 1.5, -1e6, 1e6])):
        brute = np.min(c + f * s)
        best = np.min(c[hull] + f[hull] * s)
        assert best == pytest.approx(brute, rel=1e-12, abs=1e-12), (kind, s)
    if kind == 'duplicates':  # among identical points the lowest index is kept
        for j in hull:
            same = np.flatnonzero((f == f[j]) & (c == c[j]))
            assert j == same[0]


def test_ties_prefer_lower_control_index():
    """Duplicated optimal controls: the policy names the first one (hull and direct paths)."""
    rng = np.random.default_rng(3)
    for n_x, h in ((60, 0.01), (8, 0.1)):
        d = rng.uniform(-0.003, 0.003, 120)
        c = 1.0 + 100.0 * d ** 2 + rng.random(120)
        d[77] = d[5] = 0.0011
        c[77] = c[5] = 0.2  # cheapest by far, twice
        tables = [StageTable(c, d)] * 6
        grid = grid_of(n_x, h)
        term = TerminalWindow(grid.x_min, grid.x_last)
        sol = solve(tables, grid, term)
        assert (sol.stats['hull_queries'] > 0) == (n_x > 48)
        used = sol.policy[sol.policy >= 0]
        assert 77 not in used and 5 in used


def test_exact_ties_across_groups_and_on_hull_edges():
    """Exactly tied totals (binary-exact numbers): the lower control index wins."""
    # across offset groups: dx = -0.05 (group -1) and +0.05 (group 0), same cost, V_N = 0
    grid = DPGrid(0.0, 1.0, 0.1)
    term = TerminalWindow(0.0, 1.0)
    for cost, expect in (([1.0, 1.0], 0), ([1.0, 1.0, 0.5], 2)):
        dx = [-0.05, 0.05, 0.05][:len(cost)]
        sol = solve([StageTable(np.array(cost), np.array(dx))], grid, term)
        inner = sol.policy[0, 1:-1]
        assert np.all(inner == expect), inner
    # on a hull edge: V_1(x_i) = i exactly (a 2-D step), h = 1/16, so with fractions
    # f = 0.25 and 0.5 and costs 1.0 and 0.75 both give i + 1.25 exactly (65 states: hull)
    h = 0.0625
    grid = DPGrid(0.0, 4.0, h)
    n_x = grid.n
    last = StageTable(np.arange(n_x, dtype=float)[:, None], np.zeros((n_x, 1)))
    rng = np.random.default_rng(0)
    for first_is_low_f in (True, False):
        f = rng.uniform(0.0, 0.9, 60)
        c = 2.0 + rng.random(60)
        a, b = (10, 40) if first_is_low_f else (40, 10)
        f[a], c[a] = 0.25, 1.0
        f[b], c[b] = 0.5, 0.75
        tables = [StageTable(c, f * h), last]
        sol = solve(tables, grid, TerminalWindow(0.0, 4.0))
        assert sol.stats['hull_queries'] > 0
        ref = reference_solve(tables, grid, TerminalWindow(0.0, 4.0))
        inner = sol.policy[0, :n_x - 2]
        assert np.all(inner == 10), inner
        np.testing.assert_array_equal(sol.policy[0], ref.policy[0])


# ---------------------------------------------------------------------------------------
# exact optimum by enumeration
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize('state_dependent', [False, True])
def test_tiny_problem_matches_enumeration(state_dependent):
    """4 steps x 3 controls, dx in {-0.1, 0, +0.1} lands on grid points: interpolation is
    exact, so the DP optimum must equal the best of the 81 control sequences."""
    rng = np.random.default_rng(42)
    grid = DPGrid(0.0, 1.0, 0.1)
    xs = grid.points
    N, x0_index = 4, 5
    term = TerminalWindow.around(0.5, 0.005)
    moves = np.array([-1, 0, 1])
    tables = []
    for _ in range(N):
        base = rng.uniform(1.0, 3.0, 3)
        if state_dependent:
            cost = base[None, :] * (1.0 + xs[:, None]) + rng.uniform(0.0, 0.5, (grid.n, 3))
            tables.append(StageTable(cost, np.tile(moves * 0.1, (grid.n, 1))))
        else:
            tables.append(StageTable(base, moves * 0.1))
    best, best_seq = math.inf, None
    for seq in itertools.product(range(3), repeat=N):
        i, total = x0_index, 0.0
        for k, j in enumerate(seq):
            cost = tables[k].cost
            total += cost[i, j] if state_dependent else cost[j]
            i += moves[j]
        if i == x0_index and total < best:
            best, best_seq = total, seq
    sol = solve(tables, grid, term)
    assert sol.value[0, x0_index] == pytest.approx(best, rel=1e-12)
    ref = reference_solve(tables, grid, term)
    assert ref.value[0, x0_index] == pytest.approx(best, rel=1e-12)
    traj = forward(sol, tables, grid, term, float(xs[x0_index]))
    assert tuple(traj.control) == best_seq
    assert traj.total_cost == pytest.approx(best, rel=1e-12)
    assert traj.in_window


# ---------------------------------------------------------------------------------------
# boundary line versus naive
# ---------------------------------------------------------------------------------------


def _aligned_tables(N: int, seed: int) -> list[StageTable]:
    """Controls dx = -0.020, -0.019, ..., 0.020 (multiples of 0.001), convex costs."""
    rng = np.random.default_rng(seed)
    dxs = np.round(np.arange(-0.020, 0.0201, 0.001), 3)
    return [StageTable(1.0 + 400.0 * (dxs - rng.uniform(-0.006, 0.006)) ** 2
                       + 0.05 * rng.random(dxs.size), dxs.copy()) for _ in range(N)]


def test_coarse_grid_naive_fails_boundary_line_finds_optimum():
    """Grid spacing 0.1 (0.01, 0.11, ..., 0.91), window [0.595, 0.605] holds no grid point."""
    tables = _aligned_tables(12, 3)
    term = TerminalWindow.around(0.6, 0.005)
    coarse = DPGrid(0.01, 0.99, 0.1)
    assert not np.any((coarse.points >= term.lo) & (coarse.points <= term.hi))
    # truth: grid 0.001 aligned with every reachable state and with the window edges
    fine_grid = DPGrid(0.01, 0.91, 0.001)
    fine = solve(tables, fine_grid, term)
    truth = fine.value_at(0, 0.6)
    assert forward(fine, tables, fine_grid, term, 0.6).total_cost == pytest.approx(truth, 1e-12)

    naive = solve(tables, coarse, term, method='naive')
    assert not naive.feasible
    assert naive.infeasible_from == 12 and 'no grid point' in naive.message

    bl = solve(tables, coarse, term, method='boundary_line')
    traj = forward(bl, tables, coarse, term, 0.6)
    assert traj.in_window, traj.x[-1]
    # coarse-grid interpolation costs about 1 %; stated tolerance 2 %
    assert traj.total_cost >= truth - 1e-9
    assert traj.total_cost <= 1.02 * truth, (
        f'boundary line on the 0.1 grid: realised {traj.total_cost:.5f}, truth {truth:.5f}')
    assert bl.value_at(0, 0.6) <= 1.03 * truth


def test_fine_grid_naive_is_biased_next_to_infinity():
    """dx = 0.01: the window holds one grid point (0.60); naive interpolation next to +inf
    forbids every target in a cell touching an infinite node, which biases the cost."""
    rng = np.random.default_rng(5)
    tables = []
    for _ in range(20):
        shift = rng.uniform(-0.004, 0.004)
        d = rng.uniform(-0.012, 0.012, 200)
        c = 1.0 + 300.0 * (d - shift) ** 2 + 0.02 * rng.random(200)
        # grid-aligned controls (dx = -0.01, 0, +0.01), dearer: the only ones naive can use
        # to land on the window's single grid point
        tables.append(StageTable(np.r_[1.5, 1.5, 1.5, c], np.r_[-0.01, 0.0, 0.01, d]))
    term = TerminalWindow.around(0.6, 0.005)
    grid = DPGrid(0.01, 0.99, 0.01)
    fine_grid = DPGrid(0.01, 0.99, 0.0005)
    truth = forward(solve(tables, fine_grid, term), tables, fine_grid, term, 0.6).total_cost
    naive = solve(tables, grid, term, method='naive')
    bl = solve(tables, grid, term)
    v_naive, v_bl = naive.value_at(0, 0.6), bl.value_at(0, 0.6)
    realised_bl = forward(bl, tables, grid, term, 0.6).total_cost
    msg = (f'V0(0.6): naive {v_naive:.5f}, boundary line {v_bl:.5f} (realised '
           f'{realised_bl:.5f}), fine-grid (dx=0.0005) truth {truth:.5f}')
    assert naive.feasible, msg
    assert v_naive > 1.01 * truth, msg  # naive: more than 1 % too dear
    assert abs(v_bl - truth) < 2e-3 * truth, msg  # boundary line: within 0.2 %
    assert abs(realised_bl - truth) < 2e-3 * truth, msg
    with pytest.raises(InfeasibleError, match='step 19'):  # off-grid states never land on 0.60
        forward(naive, tables, grid, term, 0.6)


# ---------------------------------------------------------------------------------------
# closed loop: forward() and lookup()
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize('two_d', [False, True])
def test_forward_off_grid_ends_in_window_and_matches_value(two_d):
    h, n_x = 0.002, 301  # 0.3 .. 0.9
    tables = random_tables(31, 40, 300, 0.01, h=h, n_x=n_x, two_d=two_d, inf_frac=0.1,
                           aligned_frac=0.0)
    grid = DPGrid(0.3, 0.9, h)
    assert grid.n == n_x
    x0 = 0.6013
    term = TerminalWindow.around(x0, 0.005)
    sol = solve(tables, grid, term)
    traj = forward(sol, tables, grid, term, x0)
    assert traj.in_window, traj.x[-1]
    assert term.lo - 1e-12 <= traj.x[-1] <= term.hi + 1e-12
    assert traj.expected_cost == pytest.approx(sol.value_at(0, x0))
    assert abs(traj.total_cost - traj.expected_cost) <= 2e-3 * traj.expected_cost, (
        traj.total_cost, traj.expected_cost)
    # the look-up's expected cost-to-go is consistent along the trajectory
    assert traj.cost_to_go[0] == pytest.approx(traj.total_cost, rel=2e-3)
    # each applied step is the one the look-up evaluated: realised stage cost and state
    # reproduce its value, cost_k(x_k) + V_{k+1}(x_{k+1}) = lookup value, to round-off
    for k in range(sol.n_steps):
        again = traj.stage_cost[k] + sol.value_at(k + 1, float(traj.x[k + 1]))
        assert again == pytest.approx(traj.cost_to_go[k], rel=1e-12, abs=1e-12), k


def test_lookup_at_grid_points_agrees_with_policy():
    h, n_x = 0.01, 99
    tables = random_tables(41, 40, 2000, 0.01, h=h, aligned_frac=0.05)
    grid = DPGrid(0.01, 0.99, h)
    assert grid.n == n_x
    term = TerminalWindow.around(0.6, 0.005)
    sol = solve(tables, grid, term)
    assert sol.stats['hull_queries'] > 0  # the hull path is exercised
    xs = grid.points
    checked = 0
    for k in (0, 7, 39):
        for i in np.flatnonzero(sol.policy[k] >= 0):
            j, v = lookup(sol, tables[k], k, float(xs[i]))
            assert v == pytest.approx(sol.value[k, i], rel=1e-12)
            if j != sol.policy[k, i]:  # only an exact tie may differ
                P, W = reference_nodes(sol, k + 1)
                q = reference_q_values(tables[k], grid, P, W, float(xs[i]))
                assert q[j] == pytest.approx(q[sol.policy[k, i]], rel=1e-12)
            checked += 1
    assert checked > 20
    # outside the feasible interval: no control
    assert lookup(sol, tables[39], 39, 0.2) == (-1, math.inf)


def test_closed_loop_argument_errors():
    tables = random_tables(43, 5, 50, 0.003, h=0.01)
    grid = DPGrid(0.01, 0.99, 0.01)
    term = TerminalWindow.around(0.6, 0.005)
    sol = solve(tables, grid, term)
    with pytest.raises(DPError, match='k = 5'):
        lookup(sol, tables[0], 5, 0.6)
    with pytest.raises(DPError, match='x = nan'):
        lookup(sol, tables[0], 0, float('nan'))
    with pytest.raises(DPError, match='grid'):
        forward(sol, tables, DPGrid(0.01, 0.99, 0.02), term, 0.6)
    with pytest.raises(DPError, match='terminal'):
        forward(sol, tables, grid, TerminalWindow.around(0.5, 0.005), 0.6)
    with pytest.raises(DPError, match='steps'):
        forward(sol, tables[:4], grid, term, 0.6)
    assert sol.value_at(5, 0.6) == 0.0 and math.isinf(sol.value_at(5, 0.61))
    lo, hi = sol.feasible_interval(0)
    assert lo < 0.6 < hi


# ---------------------------------------------------------------------------------------
# infeasibility reporting
# ---------------------------------------------------------------------------------------


def test_step_without_feasible_control_is_reported():
    tables = random_tables(51, 12, 100, 0.02, h=0.02, dead_steps=(3, 7))
    grid = grid_of(40, 0.02)
    term = TerminalWindow.around(0.4, 0.005)
    sol = solve(tables, grid, term)
    assert not sol.feasible
    assert sol.no_control_steps == (3, 7)
    assert sol.infeasible_from == 7
    assert sol.infeasible_steps == tuple(range(8))
    assert 'step 7 has no feasible control' in sol.message
    assert np.all(np.isinf(sol.value[:8])) and np.isfinite(sol.value[8:]).any()
    assert np.all(sol.policy[:8] == -1)
    with pytest.raises(InfeasibleError, match='from step 7') as info:
        solve(tables, grid, term, on_infeasible='raise')
    assert info.value.step == 7 and info.value.solution.no_control_steps == (3, 7)
    with pytest.raises(InfeasibleError):
        forward(sol, tables, grid, term, 0.4)
    assert reference_solve(tables, grid, term).no_control_steps == (3, 7)


def test_unreachable_window_names_the_step():
    """Every control discharges by 0.1..0.2 per step: the window [0.9, 0.91] can be reached
    at the end only from x(9) >= 1.0 = x_last, and from step 8 not at all."""
    rng = np.random.default_rng(0)
    tables = [StageTable(rng.uniform(1, 2, 20), rng.uniform(-0.2, -0.1, 20)) for _ in range(10)]
    for t in tables:
        t.dx[0] = -0.1  # the least discharging control, exactly
    grid = DPGrid(0.0, 1.0, 0.1)
    term = TerminalWindow(0.9, 0.91)
    sol = solve(tables, grid, term)
    assert sol.infeasible_from == 8
    assert 'from step 8' in sol.message and 'cannot' not in sol.message.lower()[:0]
    with pytest.raises(InfeasibleError, match=r'infeasible from step 8') as info:
        solve(tables, grid, term, on_infeasible='raise')
    assert info.value.step == 8
    assert sol.feasible_interval(9) == pytest.approx((1.0, 1.0))
    assert sol.feasible_interval(8) is None
    ref = reference_solve(tables, grid, term)
    assert ref.infeasible_from == 8


def test_window_outside_grid_and_x0_outside_interval():
    tables = random_tables(61, 5, 50, 0.02, h=0.1)
    grid = DPGrid(0.01, 0.99, 0.1)
    sol = solve(tables, grid, TerminalWindow(0.95, 0.97))  # above x_last = 0.91
    assert sol.infeasible_from == 5 and 'does not intersect' in sol.message
    term = TerminalWindow.around(0.6, 0.005)
    sol = solve(tables, grid, term)
    assert sol.feasible
    with pytest.raises(InfeasibleError, match='step 0'):
        forward(sol, tables, grid, term, 0.2)  # too far from the window for 5 steps


# ---------------------------------------------------------------------------------------
# input validation
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize('kwargs,field,value', [
    ({'x_min': 0.0, 'x_max': 1.0, 'dx': 0.0}, 'dx', '0.0'),
    ({'x_min': 0.0, 'x_max': 1.0, 'dx': -0.1}, 'dx', '-0.1'),
    ({'x_min': 0.0, 'x_max': 1.0, 'dx': 1.5}, 'dx', '1.5'),
    ({'x_min': float('nan'), 'x_max': 1.0, 'dx': 0.1}, 'x_min', 'nan'),
    ({'x_min': 0.0, 'x_max': float('inf'), 'dx': 0.1}, 'x_max', 'inf'),
    ({'x_min': 0.5, 'x_max': 0.2, 'dx': 0.1}, 'x_max', '0.2'),
    ({'x_min': 0.0, 'x_max': 1.0, 'dx': 'a'}, 'dx', "'a'"),
    ({'x_min': 0.0, 'x_max': 1.0, 'dx': 1e-9}, 'dx', '1e-09'),
])
def test_bad_grid_raises_grid_error_naming_field_and_value(kwargs, field, value):
    with pytest.raises(GridError) as info:
        DPGrid(**kwargs)
    assert info.value.field == field
    assert str(info.value).startswith(f'{field} = {value}')
    assert isinstance(info.value, ValueError) and isinstance(info.value, DPError)


def test_grid_points_and_window():
    g = DPGrid(0.01, 0.99, 0.1)
    assert g.n == 10 and g.x_last == pytest.approx(0.91)
    assert DPGrid(0.01, 0.99, 0.01).n == 99
    w = TerminalWindow.around(0.6, 0.005)
    assert (w.lo, w.hi) == pytest.approx((0.595, 0.605))
    with pytest.raises(GridError, match='hi = 0.1'):
        TerminalWindow(0.2, 0.1)


def test_bad_tables_raise_table_error():
    with pytest.raises(TableError, match=r'cost\[1\] = nan'):
        StageTable(np.array([1.0, np.nan]), np.zeros(2))
    with pytest.raises(TableError, match='-inf'):
        StageTable(np.array([1.0, -np.inf]), np.zeros(2))
    with pytest.raises(TableError, match=r'dx\[0\] = nan'):
        StageTable(np.array([1.0, np.inf]), np.array([np.nan, np.nan]))
    with pytest.raises(TableError, match='shape'):
        StageTable(np.ones(3), np.ones(4))
    with pytest.raises(TableError, match='n_u = 0'):
        StageTable(np.ones(0), np.ones(0))
    StageTable(np.array([1.0, np.inf]), np.array([0.0, np.nan]))  # free dx where infeasible
    grid = DPGrid(0.0, 1.0, 0.1)
    bad = [StageTable(np.ones(3), np.zeros(3)), StageTable(np.ones((4, 3)), np.zeros((4, 3)))]
    with pytest.raises(TableError, match='step 1') as info:
        solve(bad, grid, TerminalWindow(0.4, 0.6))
    assert info.value.step == 1
    with pytest.raises(TableError):
        solve([], grid, TerminalWindow(0.4, 0.6))
    with pytest.raises(DPError, match='method'):
        solve(bad[:1], grid, TerminalWindow(0.4, 0.6), method='level_set')  # type: ignore


# ---------------------------------------------------------------------------------------
# lazy provider, prefetch, progress
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize('prefetch', [False, True])
def test_provider_called_once_per_step_and_progress(prefetch):
    tables = random_tables(71, 30, 400, 0.003, h=0.01)
    prov = CountingProvider(tables)
    grid = DPGrid(0.01, 0.99, 0.01)
    term = TerminalWindow.around(0.6, 0.005)
    seen: list[tuple[int, int]] = []
    sol = solve(prov, grid, term, progress=lambda d, n: seen.append((d, n)), prefetch=prefetch)
    assert prov.calls == list(range(29, -1, -1))
    assert seen == [(d, 30) for d in range(1, 31)]
    other = solve(tables, grid, term, prefetch=not prefetch)
    np.testing.assert_array_equal(sol.value, other.value)
    np.testing.assert_array_equal(sol.policy, other.policy)
    assert sol.solve_seconds > 0.0


def test_provider_error_propagates_with_prefetch():
    class Broken(CountingProvider):
        def stage(self, k: int) -> StageTable:
            if k == 10:
                raise RuntimeError('table builder failed at step 10')
            return super().stage(k)

    prov = Broken(random_tables(72, 20, 50, 0.003, h=0.01))
    with pytest.raises(RuntimeError, match='step 10'):
        solve(prov, DPGrid(0.01, 0.99, 0.01), TerminalWindow.around(0.6, 0.005), prefetch=True)
