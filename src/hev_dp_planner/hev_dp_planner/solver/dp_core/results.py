"""Results of the 1-D DP: the solution and the forward trajectory.

Part of :mod:`hev_dp_planner.solver.dp_core`, whose docstring explains the method.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hev_dp_planner.errors import DPError, InfeasibleError
from ._base import FloatArray, IntArray, Method
from .inputs import DPGrid, TerminalWindow
from .nodes import _interp, _Nodes


class SolutionStatus:
    """What a solution says about feasibility (shared by :class:`DPSolution` and the
    discrete-state solver's :class:`~hev_dp_planner.solver.dp_modal.ModalSolution`)."""

    policy: NDArray[np.int32]
    infeasible_from: int | None

    @property
    def n_steps(self) -> int:
        """Number of steps ``N``."""
        return int(self.policy.shape[0])

    @property
    def feasible(self) -> bool:
        """True when some state at step 0 can reach the terminal window."""
        return self.infeasible_from is None

    @property
    def infeasible_steps(self) -> tuple[int, ...]:
        """Steps at which no state is feasible: ``0..infeasible_from`` (empty if feasible)."""
        if self.infeasible_from is None:
            return ()
        return tuple(range(self.infeasible_from + 1))


@dataclass(frozen=True, eq=False)
class DPSolution(SolutionStatus):
    """Result of :func:`solve`.

    Attributes
    ----------
    grid, terminal, method
        The problem definition.
    value : ndarray, shape (N+1, n_x)
        Cost-to-go ``V_k`` at the grid states (``+inf`` where infeasible).
    policy : ndarray of int32, shape (N, n_x)
        Index of the optimal control of step ``k`` at grid state ``i`` in the step's table,
        ``-1`` where no control is feasible.
    x_low, x_high : ndarray, shape (N+1,)
        Feasible-state interval per step (state units). For ``'boundary_line'`` the boundary
        lines; for ``'naive'`` the span of the grid states with finite cost-to-go. NaN where
        empty.
    node_low, node_high, value_low, value_high : ndarray, shape (N+1,)
        Grid positions and values of the two end nodes of the interpolant of ``V_k`` (the
        boundary nodes; the grid ends for ``'naive'``). NaN where empty.
    no_control_steps : tuple of int
        Steps whose table has no feasible control (every cost ``+inf``).
    infeasible_from : int or None
        The last step at which no state has a finite cost-to-go, i.e. the problem is
        infeasible from this step back to step 0 (``N`` if the window misses the grid).
        None when feasible.
    message : str
        ``'optimal'`` or what makes the problem infeasible and from which step.
    solve_seconds : float
        Wall time of :func:`solve`.
    n_controls : ndarray of int64, shape (N,)
        Table width (feasible or not) per step.
    stats : dict
        Counters of the fast path (groups, hull sizes, brute-force states).
    """

    grid: DPGrid
    terminal: TerminalWindow
    method: Method
    value: FloatArray
    policy: NDArray[np.int32]
    x_low: FloatArray
    x_high: FloatArray
    node_low: FloatArray
    node_high: FloatArray
    value_low: FloatArray
    value_high: FloatArray
    no_control_steps: tuple[int, ...]
    infeasible_from: int | None
    message: str
    solve_seconds: float
    n_controls: IntArray
    stats: dict[str, float] = field(default_factory=dict)

    def feasible_interval(self, k: int) -> tuple[float, float] | None:
        """Feasible-state interval of step ``k`` (see ``x_low``), None if empty."""
        lo, hi = float(self.x_low[k]), float(self.x_high[k])
        if math.isnan(lo) or math.isnan(hi):
            return None
        return lo, hi

    def value_at(self, k: int, x: float) -> float:
        """Cost-to-go ``V_k`` interpolated at an (off-grid) state with the method's nodes."""
        if not 0 <= k <= self.n_steps:
            raise DPError(f'k = {k}: must be in 0..{self.n_steps}')
        nodes = self._nodes(k)
        q = np.array([(x - self.grid.x_min) / self.grid.dx])
        return float(_interp(nodes, q)[0])

    def raise_for_status(self) -> None:
        """Raise :class:`InfeasibleError` (with ``message``) if the problem is infeasible."""
        if self.infeasible_from is not None:
            raise InfeasibleError(self.message, step=self.infeasible_from, solution=self)

    def _nodes(self, k: int) -> _Nodes:
        return _Nodes(float(self.node_low[k]), float(self.value_low[k]),
                      float(self.node_high[k]), float(self.value_high[k]), self.value[k])


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Closed-loop simulation of the policy with continuous state (:func:`forward`).

    Attributes
    ----------
    x : ndarray, shape (N+1,)
        Realised states.
    control : ndarray of int32, shape (N,)
        Control index applied at each step.
    stage_cost : ndarray, shape (N,)
        Realised stage cost of each step.
    cost_to_go : ndarray, shape (N,)
        Expected cost-to-go from ``x[k]`` returned by :func:`lookup`.
    total_cost : float
        Sum of ``stage_cost``.
    expected_cost : float
        ``V_0`` interpolated at ``x0`` (:meth:`DPSolution.value_at`).
    in_window : bool
        ``x[N]`` inside the terminal window (to ``SNAP_TOL`` grid spacings).
    """

    x: FloatArray
    control: NDArray[np.int32]
    stage_cost: FloatArray
    cost_to_go: FloatArray
    total_cost: float
    expected_cost: float
    in_window: bool
