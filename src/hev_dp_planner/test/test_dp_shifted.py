"""The modal update whose switch prices jump the state (dp_shifted) against the exact
update of dp_modal, and its interpolation against dp_core's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hev_dp_planner.solver.dp_core import DPGrid, StageTable, TerminalWindow, _interp, _Nodes
from hev_dp_planner.solver.dp_modal import (ListedControls, ModalStage, _realised_modal,
                                            forward_modal, lookup_modal, solve_modal)
from hev_dp_planner.solver.dp_shifted import _shifted_values, interp_rows
from hev_dp_planner.errors import TableError


def _random_rows(rng: np.random.Generator, G: int, n: int, integer_ends: bool):
    lo = rng.uniform(0.0, 10.0, G)
    hi = np.minimum(lo + rng.uniform(0.0, 18.0, G), n - 1.0)
    if integer_ends:
        lo, hi = np.round(lo), np.round(hi)
    lo[0] = np.nan                      # an empty row
    hi = np.where(np.isnan(lo), np.nan, np.maximum(hi, lo))
    pos = np.arange(n)
    W = rng.uniform(0.0, 5.0, (G, n))
    W[rng.random((G, n)) < 0.05] = np.inf
    vlo, vhi = rng.uniform(0.0, 5.0, G), rng.uniform(0.0, 5.0, G)
    for g in range(G):
        W[g][(pos < lo[g]) | (pos > hi[g]) | np.isnan(lo[g])] = np.inf
        # a boundary node on a grid point has that point's value (as the solver makes it)
        for e, v in ((lo[g], vlo), (hi[g], vhi)):
            if np.isfinite(e) and e == np.floor(e):
                W[g, int(e)] = v[g]
    return lo, vlo, hi, vhi, W


@pytest.mark.parametrize('seed', range(6))
def test_interp_rows_is_dp_core_interp_row_by_row(seed):
    rng = np.random.default_rng(seed)
    n, G = 30, 6
    lo, vlo, hi, vhi, W = _random_rows(rng, G, n, seed % 2 == 0)
    q = np.concatenate([rng.uniform(-2.0, n + 1.0, 200), np.arange(-1.0, n + 1.0),
                        lo[1:], hi[1:], lo[1:] - 1e-12, hi[1:] + 1e-12])
    for g in range(G):
        ref = _interp(_Nodes(lo[g], vlo[g], hi[g], vhi[g], W[g]), q)
        got = interp_rows(lo, vlo, hi, vhi, W, np.full(q.shape, g), q)
        np.testing.assert_array_equal(np.isinf(got), np.isinf(ref))
        fin = np.isfinite(ref)
        np.testing.assert_allclose(got[fin], ref[fin], rtol=0, atol=1e-12)


@pytest.mark.parametrize('seed', range(6))
def test_shifted_windows_equal_interp_rows(seed):
    rng = np.random.default_rng(100 + seed)
    n, G, D = 30, 6, 5
    lo, vlo, hi, vhi, W = _random_rows(rng, G, n, seed % 2 == 0)
    sh = rng.uniform(-6.0, 6.0, (D, G))
    whole = rng.random((D, G)) < 0.3
    sh[whole] = np.round(sh[whole])
    sh[0, 1], sh[1, 2] = 2.0 - 1e-12, -1.0 + 1e-12       # within the snap tolerance
    got = _shifted_values(lo, vlo, hi, vhi, W, sh, n)
    ref = interp_rows(lo, vlo, hi, vhi, W, np.arange(G)[None, :, None],
                      np.arange(n)[None, None, :] + sh[:, :, None])
    np.testing.assert_array_equal(np.isinf(got), np.isinf(ref))
    fin = np.isfinite(ref)
    np.testing.assert_allclose(got[fin], ref[fin], rtol=0, atol=1e-12)


def _stages(rng: np.random.Generator, n_steps: int, h: float, aligned: bool,
            shifted: bool, n_u: int = 30, D: int = 5, n_slots: int = 6) -> list[ModalStage]:
    slot = rng.integers(0, n_slots, n_u)
    to = (slot % D).astype(np.int64)            # every class leads to one state
    out = []
    for _ in range(n_steps):
        cost = rng.uniform(0.0, 3.0, n_u)
        cost[rng.random(n_u) < 0.1] = np.inf
        dx = rng.integers(-3, 4, n_u) * h if aligned else rng.uniform(-0.03, 0.03, n_u)
        xc = rng.uniform(0.0, 1.0, (D, n_slots))
        xd = rng.integers(-2, 3, (D, n_slots)) * h if aligned else rng.uniform(
            -0.02, 0.02, (D, n_slots))
        out.append(ModalStage.switched(StageTable(cost, dx), to, slot, xc, xd,
                                       shifted=shifted))
    return out


@pytest.mark.parametrize('seed', range(4))
def test_whole_grid_shifts_give_the_exact_update(seed):
    """With every dx and every jump a whole number of grid steps the interpolation of W is
    exact: the shifted update equals the exact one (the tube stays inside the grid)."""
    grid = DPGrid(0.0, 1.0, 0.01)
    window = TerminalWindow(0.45, 0.55)
    exact = solve_modal(_stages(np.random.default_rng(seed), 6, grid.dx, True, False),
                        grid, window)
    stages = _stages(np.random.default_rng(seed), 6, grid.dx, True, True)
    fast = solve_modal(stages, grid, window)
    np.testing.assert_array_equal(np.isfinite(fast.value), np.isfinite(exact.value))
    fin = np.isfinite(exact.value)
    np.testing.assert_allclose(fast.value[fin], exact.value[fin], rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.node_low, exact.node_low, atol=1e-12)
    np.testing.assert_allclose(fast.node_high, exact.node_high, atol=1e-12)
    np.testing.assert_allclose(fast.value_low, exact.value_low, atol=1e-12)
    exact_stages = _stages(np.random.default_rng(seed), 6, grid.dx, True, False)
    for x0 in (0.47, 0.5, 0.53):
        a = forward_modal(exact, exact_stages, x0, 0)
        b = forward_modal(fast, stages, x0, 0)
        assert b.total_cost == pytest.approx(a.total_cost, abs=1e-12)
        np.testing.assert_array_equal(a.control, b.control)


@pytest.mark.parametrize('seed', range(3))
def test_lookup_is_the_exact_minimum_at_the_measured_state(seed):
    grid = DPGrid(0.0, 1.0, 0.01)
    stages = _stages(np.random.default_rng(seed), 6, grid.dx, False, True)
    sol = solve_modal(stages, grid, TerminalWindow(0.45, 0.55))
    k = 2
    st = stages[k]
    nodes = [sol.nodes(k + 1, t) for t in range(st.n_discrete)]
    for d in range(st.n_discrete):
        for x in (0.41, 0.4999, 0.537):
            tab = st.table(d)
            vals = [tab.cost[j] + _interp(nodes[st.to_state[j]], np.array(
                [(x + tab.dx[j] - grid.x_min) / grid.dx]))[0] for j in range(st.n_controls)]
            j, v = lookup_modal(sol, st, k, x, d)
            best = float(np.min(vals))
            if math.isinf(best):
                assert j == -1
            else:
                assert v == pytest.approx(best, abs=1e-12)
                assert vals[j] == pytest.approx(best, abs=1e-12)


def test_an_infinite_price_is_a_switch_never_taken():
    grid = DPGrid(0.0, 1.0, 0.01)
    rng = np.random.default_rng(7)
    stages = _stages(rng, 8, grid.dx, False, True)
    banned = []
    for st in stages:
        assert st.extra_cost is not None
        xc = st.extra_cost.copy()
        xc[0, :] = np.inf                      # nothing may leave state 0 but slot 0
        xc[0, 0] = 0.0
        banned.append(ModalStage.switched(st.base, st.to_state, st.slot, xc, st.extra_dx,
                                          shifted=True))
    sol = solve_modal(banned, grid, TerminalWindow(0.45, 0.55))
    traj = forward_modal(sol, banned, 0.5, 0)
    for k in range(len(banned)):
        if traj.d[k] == 0:
            assert banned[k].slot[traj.control[k]] == 0


def test_shifted_stage_needs_a_1d_table_and_no_nan():
    slot = np.zeros(3, dtype=np.int64)
    to = np.zeros(3, dtype=np.int64)
    two_d = StageTable(np.zeros((4, 3)), np.zeros((4, 3)))
    with pytest.raises(TableError, match='shifted'):
        ModalStage.switched(two_d, to, slot, np.zeros((1, 1)), np.zeros((1, 1)), shifted=True)
    with pytest.raises(TableError, match='extra_cost'):
        ModalStage.switched(StageTable(np.zeros(3), np.zeros(3)), to, slot,
                            np.full((1, 1), np.nan), np.zeros((1, 1)), shifted=True)


def _listed_pair(rng: np.random.Generator, n_steps: int, h: float):
    """Shifted stages whose controls of some slots are infeasible in every step, each as a
    stage of every control and as one listing only the others."""
    stages = _stages(rng, n_steps, h, False, True, n_u=40, D=5, n_slots=8)
    slot, to = stages[0].slot, stages[0].to_state
    assert slot is not None
    index = np.flatnonzero(slot % 3 != 1)               # slots 1, 4, 7 never feasible
    listed = ListedControls(index, slot, to)
    full, short = [], []
    for st in stages:
        assert st.base is not None
        cost = st.base.cost.copy()
        cost[slot % 3 == 1] = np.inf
        dx = np.where(np.isfinite(cost), st.base.dx, 0.0)
        full.append(ModalStage.switched(StageTable(cost, dx), to, slot, st.extra_cost,
                                        st.extra_dx, shifted=True))
        short.append(ModalStage.switched_listed(listed, cost[index], dx[index],
                                                st.extra_cost, st.extra_dx))
    return full, short, listed


@pytest.mark.parametrize('seed', range(3))
def test_a_stage_listing_its_feasible_controls_solves_as_the_whole_stage(seed):
    """A stage that lists only the controls that can be feasible gives the same values,
    policy (in the full list's indices), boundary nodes, look-ups and plan, to the bit;
    its base table widens to the whole stage's."""
    grid = DPGrid(0.0, 1.0, 0.01)
    window = TerminalWindow(0.45, 0.55)
    full, short, listed = _listed_pair(np.random.default_rng(60 + seed), 7, grid.dx)
    a = solve_modal(full, grid, window)
    b = solve_modal(short, grid, window)
    assert a.feasible
    for name in ('value', 'policy', 'node_low', 'node_high', 'value_low', 'value_high'):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert set(np.unique(b.policy[b.policy >= 0])) <= set(listed.index.tolist())
    ta, tb = forward_modal(a, full, 0.5, 0), forward_modal(b, short, 0.5, 0)
    np.testing.assert_array_equal(ta.control, tb.control)
    np.testing.assert_array_equal(ta.x, tb.x)
    for k in (0, 3):
        for d in range(full[k].n_discrete):
            for x in (0.43, 0.5, 0.571):
                for pen in (None, 50.0):
                    assert lookup_modal(a, full[k], k, x, d, pen) == \
                        lookup_modal(b, short[k], k, x, d, pen)
        for j in (0, int(np.flatnonzero(full[k].slot % 3 == 1)[0]), int(listed.index[-1])):
            assert _realised_modal(full[k], grid, 2, j, 0.5) == \
                _realised_modal(short[k], grid, 2, j, 0.5)
        widened = short[k].base
        assert widened is not None and full[k].base is not None
        np.testing.assert_array_equal(widened.cost, full[k].base.cost)
        np.testing.assert_array_equal(widened.dx, full[k].base.dx)
        assert short[k].table(3).cost.shape == (listed.slot.size,)


def test_listed_controls_must_be_increasing_indices_of_the_list():
    slot = np.zeros(5, dtype=np.int64)
    to = np.zeros(5, dtype=np.int64)
    for bad in ([0, 2, 2], [3, 1], [0, 5], [-1, 2]):
        with pytest.raises(TableError, match='index'):
            ListedControls(np.array(bad), slot, to)
    with pytest.raises(TableError, match='to_state'):
        ListedControls(np.array([0, 1]), slot, to[:4])
    listed = ListedControls(np.array([1, 3]), slot, to)
    assert [listed.position(j) for j in range(5)] == [-1, 0, -1, 1, -1]


def test_trusted_switched_is_the_checked_stage():
    """The batch builder's constructor without checks gives the stage of ``switched`` (the
    dx of an impossible switch zeroed as there) and the same solution, to the bit."""
    grid = DPGrid(0.0, 1.0, 0.01)
    rng = np.random.default_rng(11)
    checked, trusted = [], []
    for st in _stages(rng, 6, grid.dx, False, True):
        assert st.extra_cost is not None and st.extra_dx is not None and st.base is not None
        xc = st.extra_cost.copy()
        xc[1, 2] = np.inf                       # an impossible switch, its dx not zero
        xd = st.extra_dx + 0.001
        checked.append(ModalStage.switched(st.base, st.to_state, st.slot, xc, xd,
                                           shifted=True))
        trusted.append(ModalStage._trusted_switched(st.base, st.to_state, st.slot, xc, xd,
                                                    shifted=True))
    for a, b in zip(checked, trusted):
        assert b.shifted and b.compact and b.n_discrete == a.n_discrete
        assert b.base is a.base and b.aliases == a.aliases == {}
        for name in ('to_state', 'slot', 'extra_cost', 'extra_dx'):
            x, y = getattr(a, name), getattr(b, name)
            assert x.dtype == y.dtype and np.array_equal(x, y)
    window = TerminalWindow(0.45, 0.55)
    sa, sb = solve_modal(checked, grid, window), solve_modal(trusted, grid, window)
    assert np.array_equal(sa.value, sb.value) and np.array_equal(sa.policy, sb.policy)
    ta, tb = forward_modal(sa, checked, 0.5, 0), forward_modal(sb, trusted, 0.5, 0)
    assert ta.total_cost == tb.total_cost and np.array_equal(ta.control, tb.control)


def test_a_step_no_group_passes_has_no_value():
    """A step whose to-states all have empty intervals: every value +inf, no control, no
    boundary node (the compiled step writes these itself; its caller does not fill them)."""
    from collections import OrderedDict

    from hev_dp_planner.solver.dp_modal import _NO_NODES, _shifted_preps
    from hev_dp_planner.solver.dp_shifted import step_shifted
    grid = DPGrid(0.0, 1.0, 0.01)
    st = _stages(np.random.default_rng(3), 1, grid.dx, False, True)[0]
    assert st.extra_cost is not None and st.extra_dx is not None
    D, n = st.n_discrete, grid.n
    preps, groups = _shifted_preps(st, 0, grid.dx, n, OrderedDict())
    nan = np.full(D, np.nan)
    V, pol, n_lo, n_hi, v_lo, v_hi = step_shifted(
        preps, groups, st.extra_cost, st.extra_dx, grid.dx, n, [_NO_NODES] * D, nan, nan,
        lambda p, nd: (np.full(n, np.inf), np.full(n, -1)), np.full((D, n), np.inf), nan,
        nan, None)
    assert V.shape == (D, n) and np.isposinf(V).all() and (pol == -1).all()
    assert all(np.isnan(a).all() for a in (n_lo, n_hi, v_lo, v_hi))
