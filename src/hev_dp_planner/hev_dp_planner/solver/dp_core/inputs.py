"""Inputs of the 1-D DP: the grid, the terminal window, the stage tables.

Part of :mod:`hev_dp_planner.solver.dp_core`, whose docstring explains the method.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, Union, runtime_checkable

import numpy as np

from hev_dp_planner.errors import GridError, TableError
from ._base import _MAX_GRID_POINTS, FloatArray


@dataclass(frozen=True, eq=False)
class StageTable:
    """Cost and state change of every candidate control at one step.

    Parameters
    ----------
    cost : ndarray, shape (n_u,) or (n_x, n_u)
        Stage cost of each control (any unit, e.g. g); ``+inf`` marks an infeasible control.
        NaN and ``-inf`` are rejected. A 2-D table gives the cost at every grid state.
    dx : ndarray, same shape as ``cost``
        State change over the step (e.g. SoC(k+1) - SoC(k)). Must be finite where ``cost``
        is finite; ignored where ``cost`` is ``+inf``.

    Raises
    ------
    TableError
        On a shape mismatch, no controls, NaN / ``-inf`` cost or non-finite ``dx`` of a
        feasible control.

    Notes
    -----
    The arrays are converted to ``float64`` without copying when possible and must be
    treated as read-only afterwards.
    """

    cost: FloatArray
    dx: FloatArray

    def __post_init__(self) -> None:
        cost = np.asarray(self.cost, dtype=np.float64)
        dx = np.asarray(self.dx, dtype=np.float64)
        if cost.ndim not in (1, 2):
            raise TableError(
                'cost', f'shape {cost.shape}: expected (n_u,) for a state-independent table '
                'or (n_x, n_u) for a state-dependent one')
        if dx.shape != cost.shape:
            raise TableError(
                'dx', f'shape {dx.shape} differs from cost shape {cost.shape}; give one state '
                'change per cost entry')
        if cost.shape[-1] == 0:
            raise TableError(
                'cost', 'no controls (n_u = 0); give at least one control (an infeasible one '
                'has cost +inf)')
        if not bool((cost > -np.inf).all()):  # NaN or -inf
            flat = int(np.flatnonzero(~(cost.ravel() > -np.inf))[0])
            where = _format_index(np.unravel_index(flat, cost.shape))
            raise TableError(
                'cost', f'cost{where} = {float(cost.ravel()[flat])!r}; costs must be finite '
                'or +inf (mark an infeasible control with +inf)')
        finite = np.isfinite(cost)
        bad = finite & ~np.isfinite(dx)
        if bool(bad.any()):
            flat = int(np.flatnonzero(bad.ravel())[0])
            where = _format_index(np.unravel_index(flat, cost.shape))
            raise TableError(
                'dx', f'dx{where} = {float(dx.ravel()[flat])!r} for a control of finite cost '
                f'{float(cost.ravel()[flat])!r}; give a finite state change or set its cost '
                'to +inf')
        object.__setattr__(self, 'cost', cost)
        object.__setattr__(self, 'dx', dx)

    @classmethod
    def _trusted(cls, cost: FloatArray, dx: FloatArray) -> StageTable:
        """A table from float64 arrays a producer already guarantees valid (finite or
        ``+inf`` cost, finite ``dx`` where the cost is finite): no checks, no copies (the
        HEV problem's batch builder, whose tests compare it with the checked path)."""
        t = object.__new__(cls)
        object.__setattr__(t, 'cost', cost)
        object.__setattr__(t, 'dx', dx)
        return t

    @property
    def n_controls(self) -> int:
        """Number of candidate controls ``n_u`` (feasible or not)."""
        return int(self.cost.shape[-1])

    @property
    def state_dependent(self) -> bool:
        """True for a ``(n_x, n_u)`` table given at the grid states."""
        return self.cost.ndim == 2


def _format_index(idx: tuple[Any, ...]) -> str:
    return '[' + ', '.join(str(int(i)) for i in idx) + ']'


@runtime_checkable
class StageProvider(Protocol):
    """Lazy source of stage tables: ``n_steps`` and ``stage(k)`` for ``k = 0..n_steps-1``.

    :func:`solve` calls ``stage(k)`` exactly once per step, in the order ``N-1, ..., 0``,
    possibly from one background thread (``prefetch=True``), never concurrently.
    """

    @property
    def n_steps(self) -> int:
        """Number of steps ``N``."""
        ...

    def stage(self, k: int) -> StageTable:
        """The table of step ``k``."""
        ...


Stages = Union[Sequence[StageTable], StageProvider]
"""A sequence of :class:`StageTable` or a :class:`StageProvider`."""


def _finite_fields(obj: object, names: tuple[str, ...]) -> None:
    """Coerce the fields ``names`` of a frozen dataclass to finite floats, else GridError."""
    for name in names:
        raw = getattr(obj, name)
        try:
            value = float(raw)
        except (TypeError, ValueError):
            raise GridError(name, raw, 'must be a real number') from None
        if not math.isfinite(value):
            raise GridError(name, raw, 'must be finite')
        object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class DPGrid:
    """Uniform state grid ``x_min + i * dx`` for every ``i`` with the point ``<= x_max + 1e-12``.

    Parameters
    ----------
    x_min, x_max : float
        Range of the state (e.g. SoC 0.01 and 0.99).
    dx : float
        Grid spacing, ``0 < dx <= x_max - x_min`` (e.g. 0.1 or 0.01).

    Raises
    ------
    GridError
        Naming the field and its value, for non-finite values, ``dx <= 0``,
        ``x_max <= x_min``, ``dx > x_max - x_min`` or more than 1e6 grid points.

    Notes
    -----
    The state is constrained to ``[x_min, x_last]``, ``x_last`` the last grid point (0.91 for
    ``DPGrid(0.01, 0.99, 0.1)``, as the paper's ``[0.01:0.1:0.99]``).
    """

    x_min: float
    x_max: float
    dx: float
    n: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _finite_fields(self, ('x_min', 'x_max', 'dx'))
        if self.dx <= 0.0:
            raise GridError('dx', self.dx, 'the grid spacing must be > 0')
        span = self.x_max - self.x_min
        if span <= 0.0:
            raise GridError('x_max', self.x_max, f'must be greater than x_min = {self.x_min!r}')
        if self.dx > span + 1e-12:
            raise GridError(
                'dx', self.dx, f'is larger than the range x_max - x_min = {span!r}; the grid '
                f'needs at least two points: use dx <= {span!r}')
        n = int(math.floor((span + 1e-12) / self.dx)) + 1
        while n > 2 and self.x_min + (n - 1) * self.dx > self.x_max + 1e-12:
            n -= 1
        while self.x_min + n * self.dx <= self.x_max + 1e-12:
            n += 1
        if n > _MAX_GRID_POINTS:
            raise GridError(
                'dx', self.dx, f'gives {n} grid points (more than {_MAX_GRID_POINTS}); use a '
                'larger spacing')
        object.__setattr__(self, 'n', max(n, 2))

    @property
    def points(self) -> FloatArray:
        """Grid states ``x_min + i dx``, shape ``(n,)``."""
        return self.x_min + np.arange(self.n, dtype=np.float64) * self.dx

    @property
    def x_last(self) -> float:
        """Last grid point (upper state bound)."""
        return self.x_min + (self.n - 1) * self.dx

    def position(self, x: float) -> float:
        """Grid position ``(x - x_min) / dx`` of a state."""
        return (x - self.x_min) / self.dx


@dataclass(frozen=True)
class TerminalWindow:
    """Terminal constraint ``lo <= x(N) <= hi``.

    Parameters
    ----------
    lo, hi : float
        Bounds of the final state; ``|SoC(N) - SoC(0)| <= 0.005`` is
        ``TerminalWindow.around(soc0, 0.005)``.

    Raises
    ------
    GridError
        For non-finite bounds or ``lo > hi``.
    """

    lo: float
    hi: float

    def __post_init__(self) -> None:
        _finite_fields(self, ('lo', 'hi'))
        if self.lo > self.hi:
            raise GridError('hi', self.hi, f'must be >= lo = {self.lo!r}')

    @classmethod
    def around(cls, x0: float, half_width: float) -> TerminalWindow:
        """Window ``[x0 - half_width, x0 + half_width]``."""
        if not (math.isfinite(half_width) and half_width >= 0.0):
            raise GridError('half_width', half_width, 'must be finite and >= 0')
        return cls(x0 - half_width, x0 + half_width)

    def contains(self, x: float, tol: float = 0.0) -> bool:
        """True if ``lo - tol <= x <= hi + tol``."""
        return self.lo - tol <= x <= self.hi + tol
