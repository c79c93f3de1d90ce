"""The compiled look-up of a shifted modal stage (dp_lookup_numba, issue 12) against the numpy
path of dp_shifted.lookup_shifted: the same control and the same value, to the bit."""

from __future__ import annotations

import numpy as np
import pytest

from hev_dp_planner.solver import dp_kernel, dp_shifted
from hev_dp_planner.solver.dp_core import StageTable

numba_lookup = pytest.importorskip('hev_dp_planner.solver.dp_lookup_numba')


def _stage(rng: np.random.Generator, n: int, G: int, n_u: int, n_slots: int, D: int):
    """A random shifted stage and next-step value rows with boundary nodes (some empty, some
    infinite values, some positions exactly on grid points and ends)."""
    lo = rng.uniform(0.0, n / 3.0, G)
    hi = np.minimum(lo + rng.uniform(0.0, n, G), n - 1.0)
    whole = rng.random(G) < 0.3
    lo[whole], hi[whole] = np.round(lo[whole]), np.round(hi[whole])
    lo[0] = np.nan
    hi = np.where(np.isnan(lo), np.nan, np.maximum(hi, lo))
    W = rng.uniform(0.0, 5.0, (G, n))
    W[rng.random((G, n)) < 0.05] = np.inf
    pos = np.arange(n)
    for g in range(G):
        W[g][(pos < lo[g]) | (pos > hi[g]) | np.isnan(lo[g])] = np.inf
    vlo = np.where(np.isnan(lo), np.nan, rng.uniform(0.0, 5.0, G))
    vhi = np.where(np.isnan(hi), np.nan, rng.uniform(0.0, 5.0, G))
    vhi[rng.random(G) < 0.2] = np.inf
    h = 0.01
    cost = rng.uniform(0.0, 3.0, n_u)
    cost[rng.random(n_u) < 0.1] = np.inf
    dx = rng.uniform(-0.04, 0.04, n_u)
    dx[rng.random(n_u) < 0.3] = rng.integers(-4, 5, n_u)[:1] * h     # whole grid steps
    slot = rng.integers(0, n_slots, n_u).astype(np.int64)
    to = rng.integers(0, G, n_u).astype(np.int64)
    slot.setflags(write=False)
    to.setflags(write=False)
    xc = rng.uniform(0.0, 1.0, (D, n_slots))
    xc[rng.random((D, n_slots)) < 0.1] = np.inf
    xd = rng.uniform(-0.02, 0.02, (D, n_slots))
    return StageTable(cost, dx), slot, to, xc, xd, h, lo, vlo, hi, vhi, W


@pytest.mark.parametrize('seed', range(8))
@pytest.mark.parametrize('penalty', [None, 3.5])
def test_compiled_lookup_is_the_numpy_one_to_the_bit(seed, penalty):
    rng = np.random.default_rng(seed)
    n = 40
    base, slot, to, xc, xd, h, lo, vlo, hi, vhi, W = _stage(rng, n, 7, 400, 9, 5)
    qs = np.concatenate([rng.uniform(-3.0, n + 2.0, 60), np.arange(-1.0, n + 1.0),
                         [0.0, n - 1.0, 1e-12, n - 1.0 - 1e-12]])
    before = dp_kernel._requested
    compared = 0
    try:
        for d in range(xc.shape[0]):
            for q0 in qs:
                args = (base, slot, to, xc, xd, d, float(q0), h, lo, vlo, hi, vhi, W, penalty)
                dp_kernel._requested = 'numpy'
                want = dp_shifted.lookup_shifted(*args)
                dp_kernel._requested = before
                got = numba_lookup.lookup_shifted(
                    base.cost, base.dx, slot, to, xc, xd, d, float(q0), h, lo, vlo, hi, vhi,
                    W, penalty is not None, 0.0 if penalty is None else penalty)
                assert (int(got[0]), float(got[1])) == want, (d, q0)
                compared += want[0] >= 0
    finally:
        dp_kernel._requested = before
    assert compared > 50         # most look-ups found a control


def test_lookup_shifted_takes_the_compiled_path_once_numba_is_loaded():
    if dp_kernel._load(required=False) is None:
        pytest.skip('numba is not installed')
    before = dp_kernel._requested
    try:
        dp_kernel._requested = 'auto'
        assert dp_shifted._compiled_lookup() is numba_lookup.lookup_shifted
        dp_kernel._requested = 'numpy'
        assert dp_shifted._compiled_lookup() is None
    finally:
        dp_kernel._requested = before
