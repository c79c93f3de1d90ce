"""The compiled kernel of the DP's value update (issue 11), with the numpy path as fallback.

:mod:`hev_dp_planner.solver.dp_core` spends the backward pass of a route without repeated steps in
per-group Python: for every offset group of a step (a few hundred to a few thousand
controls) a lower convex hull, a search per state, the brute-force states beside a boundary
node, the update of the best value. With numba (``dp_kernel_numba``, compiled on first use
and cached on disk) a prepared table's groups are one layout of flat arrays and the whole
update of a step is one compiled call; the numpy code of ``dp_core`` stays as the fallback
and as the reference the tests compare the kernel with.

Which path runs:

- ``HEV_DP_KERNEL`` (environment, read at import): ``auto`` (default: numba when it can be
  imported and the problem pays for loading it, see below), ``numba`` (always; an error
  when it cannot be imported), ``numpy``;
- :func:`set_backend` (the same three names) changes it for the rest of the process (the
  tests run both paths this way).

Loading numba costs a process about 0.45 s on an idle machine (its import, the scipy it
imports, its target context; 0.7-1 s when the machine is loaded) and the first process
after an install compiles the kernel, about 5 s, into the disk cache. With ``auto``,
:func:`hev_dp_planner.solver.dp_core.solve` therefore asks for the kernel (:func:`consider`) only
when the problem is big enough for it to pay (``N * (n_u + 8000) >= 24e6``: UDDS case 2
of the paper's formulation no, case 4 yes); once numba is loaded every problem uses it,
and the discrete-state solver always does (it gains 1.5-4 s on every route).

The two paths take the same decisions (which states are answered by the hull, which by
brute force) and, state by state, the same floating-point operations in the same order, so
the values and controls are identical to the bit wherever both hulls have the same
vertices. The hulls are built differently (numpy: vectorised quickhull levels, then a
monotone chain on the sorted survivors; kernel: recursive quickhull with the same strict
test): for a point that lies on an edge to round-off one may keep it as a vertex and the
other not, and a state whose minimum is attained there then differs by round-off in value
(well below 1e-12 relative) and may take the other of the tied controls.
"""

from __future__ import annotations

import os
import sys
import time
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ['BACKENDS', 'backend', 'set_backend', 'enabled', 'consider', 'jit_seconds',
           'KernelGroups']

BACKENDS = ('auto', 'numba', 'numpy')

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_requested: str = 'auto'
_deferred = False  # 'auto', and the last problem was too small to load numba for
_module: ModuleType | None = None
#: ``auto``: load numba for a problem of at least this many (step, control + 8000) pairs
AUTO_MIN_WORK = 24e6
#: per step, the numpy path's fixed cost in the unit of one control (about 0.2 ms per step
#: against 0.025 us per control on the development machine)
AUTO_STEP_CONTROLS = 8000
_import_error: str | None = None
_jit_s: float = 0.0
#: hull vertices kept per group for the next call (a bigger hull is rebuilt at each use)
HULL_CAP = 64
#: counters filled by the kernel: groups, hulls, hull points, hull queries, direct queries,
#: brute-force states (dp_core._Stats's fields)
STATS = ('groups', 'hulls', 'hull_points', 'hull_queries', 'direct_queries', 'brute_states')


def _plain(a: Any, dtype: Any = np.float64) -> Any:
    """``a`` as the kernel was compiled for (C-contiguous, writeable, ``dtype``), copied only
    when it is not: a read-only or strided input would make numba compile another version."""
    if (isinstance(a, np.ndarray) and a.dtype == dtype and a.flags.c_contiguous
            and a.flags.writeable):
        return a
    return np.array(a, dtype=dtype, order='C')


def _check(name: str) -> str:
    if name not in BACKENDS:
        raise ValueError(f'HEV_DP_KERNEL = {name!r}: use one of {", ".join(BACKENDS)}')
    return name


def set_backend(name: str) -> None:
    """Choose the path for the rest of the process: ``'auto'``, ``'numba'`` or ``'numpy'``.

    Raises:
        ValueError: an unknown name.
        ImportError: ``'numba'`` when numba cannot be imported.
    """
    global _requested, _deferred
    _requested = _check(name)
    _deferred = False
    if name == 'numba':
        _load(required=True)


def _load(required: bool) -> ModuleType | None:
    """The compiled module, imported (and its functions compiled or loaded from the disk
    cache) on first use; None when numba is missing and not required."""
    global _module, _import_error, _jit_s
    if _module is not None:
        return _module
    if _import_error is not None and not required:
        return None
    t0 = time.perf_counter()
    # numba looks for a BLAS by importing scipy.linalg when it first types a function
    # (0.15-0.3 s and 13 MiB of a process that has not imported scipy); the kernel uses no
    # linear algebra, so that import is made to fail while the kernel loads (numba then
    # only marks np.dot and np.linalg unsupported). A scipy imported before is left alone.
    # Likewise coverage.py, which numba imports (40-70 ms) only to report the lines it
    # compiles while a coverage measurement runs: with none running (coverage not imported)
    # there is nothing to report.
    blocked = [name for name in ('scipy', 'coverage') if name not in sys.modules]
    for name in blocked:
        sys.modules[name] = None  # type: ignore[assignment]
    try:
        try:
            from hev_dp_planner.solver import dp_kernel_numba as mod
        except ImportError as exc:  # numba not installed
            _import_error = f'{type(exc).__name__}: {exc}'
            if required:
                raise ImportError(f'HEV_DP_KERNEL = numba, but numba cannot be imported '
                                  f'({_import_error}); install it (requirements.txt) or use '
                                  'HEV_DP_KERNEL=numpy') from exc
            return None
        _warm(mod)
    finally:
        for name in blocked:
            if sys.modules.get(name, 0) is None:
                del sys.modules[name]
    _module = mod
    _jit_s = time.perf_counter() - t0
    return mod


def _warm(mod: ModuleType) -> None:
    """Compile (first process) or load from the cache (later ones) every entry point once
    on a tiny problem, so that the time is paid here and counted by :func:`jit_seconds`."""
    u = np.array([0.25, 0.5, 1.25, 1.75, 2.0])
    c = np.array([1.0, 0.5, 0.75, 0.2, 0.1])
    P = np.array([0.5, 1.0, 2.0, 3.0, 3.5])
    W = np.array([0.0, 1.0, 0.5, 2.0, np.inf])
    kg = _groups_from(mod, u, c, 0, 3)
    best = np.empty(4)
    arg = np.empty(4, dtype=np.int64)
    st = np.zeros(len(STATS), dtype=np.int64)
    J = np.arange(u.size, dtype=np.int64)
    mod.apply_groups(kg.F, kg.C, kg.LJ, kg.gstart, kg.gn, kg.gfmin, kg.gfmax, kg.gifmin,
                     kg.G, kg.HI, kg.HS, kg.hoff, kg.hlen, J, P, W, 1, 4, best, arg, st)
    mod.apply_flat(c, u, J, P, W, 1, 4, best, arg)
    cost = np.array([1.0, np.inf, 0.5, 0.75, 0.2, 0.1, 0.3, 0.4, 0.6, 0.7])
    dx = np.linspace(-0.02, 0.03, cost.size)
    for groups in (True, False):
        mod.prepare_1d(cost, dx, 0.01, groups, 2, 64, 1.6e-8, HULL_CAP)
    sel = np.arange(0, cost.size, 2, dtype=np.int64)
    slot = np.zeros(cost.size, dtype=np.int64)
    mod.prepare_1d_gathered(cost, dx, sel, slot, c[:1], c[:1], True, 0.01, True, 2, 64, 1.6e-8,
                            HULL_CAP)
    mod.bellman_1d(c, u, J, J, False, P, W, 1, 0.75)
    mod.bellman_1d(c, u, J, J[:3], True, P, W, 1, 0.75)
    f = np.linspace(0.0, 0.99, 64)
    HI = np.empty(64, dtype=np.int64)
    HS = np.empty(64)
    mod.lower_hull(f, (f - 0.5) ** 2, 0, 64, HI, HS)
    z1 = np.zeros(1)
    i2 = np.zeros(2, dtype=np.int64)
    idx_all = np.arange(cost.size, dtype=np.int64)
    ioff = np.array([0, 4, cost.size], dtype=np.int64)
    of = np.repeat(np.arange(2, dtype=np.int64), np.diff(ioff))
    packed = mod.prepare_stage_packed(cost, dx, idx_all, ioff, of, 0.01, 2, 64, 1.6e-8,
                                      HULL_CAP)
    mod.step_shifted_packed(*packed, i2, idx_all, ioff, np.zeros((1, 4)), z1, z1, z1, z1, i2,
                            np.zeros((1, 1)), np.zeros((1, 1)), 0.01, 4, np.zeros((1, 4)),
                            np.zeros((1, 4), dtype=np.int64), z1.copy(), z1.copy(), z1.copy(),
                            z1.copy(), np.zeros(len(STATS), dtype=np.int64))
    for pen in (False, True):
        mod.lookup_shifted(c, u, J, np.array([0, 1, 0, 1, 1], dtype=np.int64), c, u * 0.01,
                           1.5, 0.01, np.array([0.5, 1.0]), np.array([0.0, 1.0]),
                           np.array([3.0, 2.5]), np.array([1.0, 0.0]),
                           np.array([[0.0, 1.0, 0.5, 2.0], [np.inf, 0.5, 1.0, 0.25]]), pen, 1.0)
    Wg = np.array([[0.0, 1.0, 0.5, np.inf], [2.0, 1.0, 0.0, 0.5]])
    shifted_combine(Wg, np.zeros((2, 4), dtype=np.int64), np.array([0.0, 0.5]),
                    np.array([2.5, 3.0]), np.array([0.0, 1.5]), np.array([0.25, 0.5]),
                    np.array([0, 1], dtype=np.int64), np.array([[0.0, 1.0], [np.inf, 0.5]]),
                    np.array([[0.0, 0.015], [0.0, -0.01]]), 0.01, 4, mod)


def backend() -> str:
    """The path in use now: ``'numba'`` or ``'numpy'`` (imports numba on first call with
    ``auto``)."""
    return 'numba' if enabled() else 'numpy'


def enabled() -> bool:
    """Whether the compiled kernel runs (imports and compiles it on first call)."""
    if _requested == 'numpy':
        return False
    if _requested == 'auto' and _module is None and _deferred:
        return False
    return _load(required=_requested == 'numba') is not None


def consider(n_steps: int, n_controls: int) -> bool:
    """With ``auto``: whether a problem of ``n_steps`` steps of ``n_controls`` controls
    pays for loading numba (always True once it is loaded); a False makes :func:`enabled`
    False until a bigger problem comes. Other modes: :func:`enabled`."""
    global _deferred
    if _requested == 'auto' and _module is None:
        _deferred = n_steps * (n_controls + AUTO_STEP_CONTROLS) < AUTO_MIN_WORK
    return enabled()


def jit_seconds() -> float:
    """Seconds this process spent importing numba and compiling / loading the kernel."""
    return _jit_s


class KernelGroups:
    """A prepared table's offset groups as the kernel's flat layout (see
    ``dp_kernel_numba.prepare_groups``), with the hulls built on first use."""

    __slots__ = ('F', 'C', 'LJ', 'gstart', 'gn', 'gfmin', 'gfmax', 'gifmin', 'G', 'HI', 'HS',
                 'hoff', 'hlen')

    def __init__(self, m: int, n_slots: int) -> None:
        self.F: FloatArray = np.empty(m)
        self.C: FloatArray = np.empty(m)
        self.LJ: IntArray = np.empty(m, dtype=np.int64)
        self.gstart: IntArray = np.empty(n_slots + 1, dtype=np.int64)
        self.gn: IntArray = np.empty(n_slots, dtype=np.int64)
        self.gfmin: FloatArray = np.empty(n_slots)
        self.gfmax: FloatArray = np.empty(n_slots)
        self.gifmin: IntArray = np.empty(n_slots, dtype=np.int64)
        self.G = 0
        self.HI: IntArray = np.empty(0, dtype=np.int64)
        self.HS: FloatArray = np.empty(0)
        self.hoff: IntArray = np.empty(0, dtype=np.int64)
        self.hlen: IntArray = np.empty(0, dtype=np.int64)

    def _hull_room(self, cap: int) -> None:
        """Room for ``min(group size, cap)`` hull vertices per group (the hulls of the HEV
        tables have 10-60), so that the layout holds no more numbers than dp_core's groups."""
        room = np.minimum(np.diff(self.gstart[:self.G + 1]), cap)
        self.hoff = np.zeros(self.G + 1, dtype=np.int64)
        np.cumsum(room, out=self.hoff[1:])
        n = int(self.hoff[-1])
        self.HI = np.empty(n, dtype=np.int64)
        self.HS = np.empty(n)
        self.hlen = np.full(self.G, -1, dtype=np.int64)


def _groups_from(mod: ModuleType, u: FloatArray, c: FloatArray, gmin: int, gmax: int
                 ) -> KernelGroups:
    n_slots = gmax - gmin + 1
    kg = KernelGroups(int(u.size), n_slots)
    kg.G = int(mod.prepare_groups(u, gmin, n_slots, kg.F, kg.C, kg.LJ, kg.gstart, kg.gn,
                                  kg.gfmin, kg.gfmax, kg.gifmin, c))
    kg._hull_room(HULL_CAP)
    return kg


def prepare_groups(u: FloatArray, c: FloatArray, gmin: int, gmax: int) -> KernelGroups:
    """The offset groups ``gmin..gmax`` of the feasible controls (position changes ``u``,
    costs ``c``): what ``dp_core._prepare`` builds as ``_Group`` objects."""
    mod = _load(required=True)
    assert mod is not None
    return _groups_from(mod, u, c, gmin, gmax)


def prepare_1d(cost: FloatArray, dx: FloatArray, h: float, groups: bool, flat_max: int,
               max_groups: int, tol_b: float
               ) -> tuple[int, IntArray, FloatArray, FloatArray, float, float, IntArray,
                          IntArray, KernelGroups | None]:
    """``dp_core._prepare`` of a state-independent table in one compiled call: (kind: 0
    no feasible control, 1 flat, 2 groups; feasible indices J, their costs, position
    changes, min and max of these, top and bottom boundary candidates, the groups)."""
    mod = _load(required=True)
    assert mod is not None
    r = mod.prepare_1d(_plain(cost), _plain(dx), float(h),
                       bool(groups), int(flat_max), int(max_groups), float(tol_b), HULL_CAP)
    return _prepared(r)


def prepare_1d_gathered(base_cost: FloatArray, base_dx: FloatArray, idx: IntArray,
                        slot: IntArray | None, extra_cost: FloatArray | None,
                        extra_dx: FloatArray | None, h: float, groups: bool, flat_max: int,
                        max_groups: int, tol_b: float
                        ) -> tuple[int, IntArray, FloatArray, FloatArray, float, float,
                                   IntArray, IntArray, KernelGroups | None]:
    """:func:`prepare_1d` of ``base[idx]`` (plus ``extra_cost[slot[idx]]``,
    ``extra_dx[slot[idx]]`` when given) without building the sub-table first."""
    mod = _load(required=True)
    assert mod is not None
    use = extra_cost is not None
    e_i = np.zeros(1, dtype=np.int64)
    e_f = np.zeros(1)
    r = mod.prepare_1d_gathered(
        _plain(base_cost), _plain(base_dx), _plain(idx, np.int64),
        _plain(slot, np.int64) if use and slot is not None else e_i,
        _plain(extra_cost) if use else e_f,
        _plain(extra_dx) if use and extra_dx is not None else e_f, use, float(h),
        bool(groups), int(flat_max), int(max_groups), float(tol_b), HULL_CAP)
    return _prepared(r)


def _prepared(r: Any) -> tuple[int, IntArray, FloatArray, FloatArray, float, float, IntArray,
                               IntArray, KernelGroups | None]:
    kind = int(r[0])
    kg = None
    if kind == 2:
        kg = object.__new__(KernelGroups)
        (kg.F, kg.C, kg.LJ, kg.gstart, kg.gn, kg.gfmin, kg.gfmax, kg.gifmin) = r[8:16]
        kg.G = int(r[16])
        kg.hoff, kg.HI, kg.HS, kg.hlen = r[17:21]
    return kind, r[1], r[2], r[3], float(r[4]), float(r[5]), r[6], r[7], kg


def apply_groups(kg: KernelGroups, J: IntArray, P: FloatArray, W: FloatArray, i_lo: int,
                 n_x: int, stats: Any) -> tuple[FloatArray, IntArray]:
    """``dp_core._apply_groups`` in one compiled call: (best value, table index) per grid
    state; ``stats`` (a ``dp_core._Stats``) gets the counters."""
    mod = _load(required=True)
    assert mod is not None
    best = np.empty(n_x)
    arg = np.empty(n_x, dtype=np.int64)
    st = np.zeros(len(STATS), dtype=np.int64)
    mod.apply_groups(kg.F, kg.C, kg.LJ, kg.gstart, kg.gn, kg.gfmin, kg.gfmax, kg.gifmin,
                     kg.G, kg.HI, kg.HS, kg.hoff, kg.hlen, J, P, W, i_lo, n_x, best, arg, st)
    for name, v in zip(STATS, st.tolist()):
        setattr(stats, name, getattr(stats, name) + int(v))
    return best, arg


def bellman_1d(c: FloatArray, u: FloatArray, J: IntArray, subset: IntArray | None,
               P: FloatArray, W: FloatArray, i_lo: int, q0: float) -> tuple[int, float]:
    """``dp_core._bellman_at`` of a state-independent table in one compiled call."""
    mod = _load(required=True)
    assert mod is not None
    c, u, J = _plain(c), _plain(u), _plain(J, np.int64)
    sub = J if subset is None else _plain(subset, np.int64)
    j, v = mod.bellman_1d(c, u, J, sub, subset is not None, P, W, i_lo, float(q0))
    return int(j), float(v)


def apply_flat(c: FloatArray, u: FloatArray, J: IntArray, P: FloatArray, W: FloatArray,
               i_lo: int, n_x: int) -> tuple[FloatArray, IntArray]:
    """``dp_core._apply_flat`` in one compiled call."""
    mod = _load(required=True)
    assert mod is not None
    best = np.empty(n_x)
    arg = np.empty(n_x, dtype=np.int64)
    mod.apply_flat(_plain(c), _plain(u), _plain(J, np.int64), P, W, i_lo, n_x, best, arg)
    return best, arg


def shifted_combine(W: FloatArray, J: IntArray, glo: FloatArray, ghi: FloatArray,
                    gvlo: FloatArray, gvhi: FloatArray, gslot: IntArray, extra_cost: FloatArray,
                    extra_dx: FloatArray, h: float, n_x: int, mod: ModuleType | None = None
                    ) -> tuple[FloatArray, IntArray, FloatArray, FloatArray, FloatArray,
                               FloatArray]:
    """The combination of ``dp_shifted.step_shifted`` (after its groups' 1-D updates) in
    one compiled call: ``(V, policy, node_lo, node_hi, value_lo, value_high)``."""
    if mod is None:
        mod = _load(required=True)
    assert mod is not None
    D = int(extra_cost.shape[0])
    V = np.empty((D, n_x))
    pol = np.empty((D, n_x), dtype=np.int64)
    out = [np.empty(D) for _ in range(4)]
    mod.shifted_combine(_plain(W), _plain(J, np.int64), _plain(glo), _plain(ghi), _plain(gvlo),
                        _plain(gvhi), _plain(gslot, np.int64), _plain(extra_cost),
                        _plain(extra_dx), float(h), int(n_x), V, pol, *out)
    return V, pol, out[0], out[1], out[2], out[3]


def prepare_stage(base_cost: FloatArray, base_dx: FloatArray, idx_all: IntArray,
                  ioff: IntArray, of: IntArray, h: float) -> tuple[Any, ...]:
    """Every group of a shifted stage prepared in one compiled call, packed
    (``dp_kernel_numba.prepare_stage_packed``: ``(ints, floats, int_offsets,
    float_offsets)``; ``of``: the group of every control; the arguments of
    :func:`prepare_1d_gathered` are dp_core's)."""
    from hev_dp_planner.solver.dp_core._base import (_BOUNDARY_CANDIDATE_TOL, _FLAT_MAX_CONTROLS,
                                                     _MAX_GROUPS)
    mod = _load(required=True)
    assert mod is not None
    return tuple(mod.prepare_stage_packed(
        _plain(base_cost), _plain(base_dx), _plain(idx_all, np.int64), _plain(ioff, np.int64),
        _plain(of, np.int64), float(h), _FLAT_MAX_CONTROLS, _MAX_GROUPS,
        _BOUNDARY_CANDIDATE_TOL, HULL_CAP))


def step_shifted_all(layout: tuple[Any, ...], V_next: FloatArray, lo_next: FloatArray,
                     hi_next: FloatArray, vlo_next: FloatArray, vhi_next: FloatArray,
                     gslot: IntArray, extra_cost: FloatArray, extra_dx: FloatArray, h: float,
                     n_x: int, stats: Any) -> tuple[FloatArray, IntArray, FloatArray,
                                                    FloatArray, FloatArray, FloatArray]:
    """``dp_shifted.step_shifted`` in one compiled call (``layout``: the arrays of
    ``dp_shifted._Layout``, the packed preparation and the groups' to-states and controls);
    ``stats`` (a ``dp_core._Stats`` or None) gets the counters."""
    mod = _load(required=True)
    assert mod is not None
    D = int(extra_cost.shape[0])
    V = np.empty((D, n_x))              # (the kernel writes every output)
    pol = np.empty((D, n_x), dtype=np.int64)
    ends = np.empty((4, D))
    st = np.zeros(len(STATS), dtype=np.int64)
    mod.step_shifted_packed(*layout, _plain(V_next), _plain(lo_next), _plain(hi_next),
                            _plain(vlo_next), _plain(vhi_next), _plain(gslot, np.int64),
                            _plain(extra_cost), _plain(extra_dx), float(h), int(n_x), V, pol,
                            ends[0], ends[1], ends[2], ends[3], st)
    if stats is not None and st.any():
        for name, v in zip(STATS, st.tolist()):
            if v:
                setattr(stats, name, getattr(stats, name) + v)
    return V, pol, ends[0], ends[1], ends[2], ends[3]


def lookup_shifted(cost: FloatArray, dx: FloatArray, slot: IntArray, to_state: IntArray,
                   xc: FloatArray, xd: FloatArray, q0: float, h: float, lo: FloatArray,
                   vlo: FloatArray, hi: FloatArray, vhi: FloatArray, W: FloatArray,
                   outside_penalty: float | None) -> tuple[int, float]:
    """``dp_shifted.lookup_shifted`` from one from-state (its rows of the prices) in one
    compiled call."""
    mod = _load(required=True)
    assert mod is not None
    j, v = mod.lookup_shifted(
        _plain(cost), _plain(dx), _plain(slot, np.int64), _plain(to_state, np.int64),
        _plain(xc), _plain(xd), float(q0), float(h), _plain(lo), _plain(vlo), _plain(hi),
        _plain(vhi), _plain(W), outside_penalty is not None,
        0.0 if outside_penalty is None else float(outside_penalty))
    return int(j), float(v)


_requested = _check(os.environ.get('HEV_DP_KERNEL', 'auto').strip().lower() or 'auto')
