"""Generic, exact and fast one-dimensional dynamic programming on stage tables.

The solver knows nothing about vehicles. A problem is a sequence of ``N`` stage tables,
one per step ``k = 0..N-1``: for every candidate control ``j`` of the step, the stage cost
``cost[j]`` (``+inf`` where the control is infeasible) and the state change ``dx[j]`` over
the step, so that ``x(k+1) = x(k) + dx[j]``. Tables of shape ``(n_u,)`` do not depend on the
state; tables of shape ``(n_x, n_u)`` are given at the grid states and are evaluated in
between by linear interpolation in ``x`` (an entry is infeasible between two grid states
unless it is feasible at both). The number of controls may differ from step to step.

Problem (the paper's (38)-(39) with ``x = SoC``)::

    V_N(x) = 0 if lo <= x <= hi else +inf                        (terminal window)
    V_k(x) = min_j  cost_k[j](x) + V_{k+1}(x + dx_k[j](x)),   k = N-1..0

on a uniform grid ``x_i = x_min + i h`` (:class:`DPGrid`); the state must stay in
``[x_min, x_last]`` with ``x_last`` the last grid point.

Interpolation of the cost-to-go, and the boundary-line method
--------------------------------------------------------------
``V_{k+1}`` is known at a set of *nodes* and interpolated linearly between them. With
``method='naive'`` the nodes are the grid points (the terminal cost is ``+inf`` at grid
points outside the window): when the window (width 0.01) is narrower than the spacing
(0.1) no grid point lies in it and every state is infeasible; on a finer grid the
interpolation between a finite node and a ``+inf`` node is ``+inf``, which shrinks the
feasible set by a cell at each step near the boundary and biases the solution. It is kept
to show that failure.

``method='boundary_line'`` (default) implements the boundary-line method of DPM
(Sundstrom, Ambuhl, Guzzella 2010, "On implementation of dynamic programming for optimal
control problems with final state constraints", Oil Gas Sci. Technol. 65(1)):

1. Backwards from ``x_low(N) = max(lo, x_min)``, ``x_high(N) = min(hi, x_last)``, compute the
   lowest and highest states from which the window can still be reached. For
   state-independent tables (extremes over the feasible controls of step k)::

       x_low(k)  = max(x_min,  x_low(k+1)  - max_j dx_j)
       x_high(k) = min(x_last, x_high(k+1) - min_j dx_j)

   For state-dependent tables ``x_low(k)`` is the lowest ``x`` with
   ``max_j x + dx_j(x) >= x_low(k+1)``; with tables linear in ``x`` between grid states it is
   found exactly, cell by cell, as the root of a linear equation (``x_high`` likewise).
   An empty interval (``x_low > x_high``) makes the problem infeasible from that step on.
2. The cost-to-go along the boundary lines, ``V_low(k) = V_k(x_low(k))`` and
   ``V_high(k) = V_k(x_high(k))``, is the same Bellman minimisation evaluated at that
   (off-grid) state.
3. Interpolating ``V_{k+1}`` at a target ``x + dx_j`` uses as nodes the two boundary nodes
   ``(x_low(k+1), V_low)``, ``(x_high(k+1), V_high)`` and the grid points strictly inside
   ``(x_low(k+1), x_high(k+1))``; outside the interval the cost is ``+inf``. At the last
   step the nodes carry the exact terminal condition ``V_N = 0`` inside the window.

Exact rules shared by every evaluation (fast path, off-grid look-up, reference solver),
in grid-position units ``p = (x - x_min) / h`` and with ``SNAP_TOL = 1e-9``:
a target farther than ``SNAP_TOL`` outside ``[p_low, p_high]`` costs ``+inf``; a target within
``SNAP_TOL`` of a node takes the node value (so trajectories that ride a boundary line, or
land on a grid point, are not lost to round-off); otherwise the value is linear between the
two neighbouring nodes and ``+inf`` if either node is ``+inf`` (no ``0 * inf``).
Ties between controls of equal total cost go to the lower control index.

Fast exact reduction (state-independent tables)
-----------------------------------------------
With uniform spacing, the target of grid state ``i`` under control ``j`` is the grid position
``i + n_j + f_j`` with ``n_j = floor(dx_j / h)`` and ``f_j in [0, 1)`` independent of ``i``.
Controls are grouped by ``n_j``. For a state whose targets in group ``n`` all fall in one
linear piece of the interpolant (always the case for a cell between two grid nodes, since
``f < 1``), the value is ``a_i + cost_j + f_j beta_i`` with ``beta_i`` the slope of that piece,
so ``min_j (cost_j + f_j beta_i)`` is attained on the lower convex hull of the points
``(f_j, cost_j)`` of the group. A group's hull is built once per step, when first needed:
a few vectorised quickhull levels drop every point above the chain of vertices found so
far, the survivors are sorted, reduced to Pareto records and closed by a monotone chain
(typically 10-30 points out of thousands). All states are then answered by a binary
search of ``-beta_i`` in the hull's edge slopes. The few states whose targets straddle a
boundary node are evaluated by brute force over their group. A group queried for at most
16 states (always on the coarse grid, and near the end of a route where the feasible
interval is narrow) is minimised directly instead, which is cheaper than building its hull
(about 0.3 ms for 8 500 points); both are exact. State-dependent tables use a vectorised
``(n_x, n_u)`` evaluation in cache-sized blocks.

The stage tables are requested lazily: ``stage(k)`` is called exactly once per step and
solve, from ``k = N-1`` down to 0 (with ``prefetch=True`` from one background thread, one
step ahead). Only the ``(N+1, n_x)`` cost-to-go and the ``(N, n_x)`` policy are stored.

Measured with ``benchmarks/bench_dp_core.py`` (2 cores, numpy 2.4, N = 1181 steps,
n_u = 17 000 controls per step, table building not counted): about 2 s for n_x = 99 and
1 s for n_x = 10; state-dependent tables about 50-70 ms per step at n_x = 99.

Closed loop: :func:`lookup` re-evaluates the Bellman minimisation at a measured, off-grid
state with the stored ``V_{k+1}`` (about a millisecond for 17 000 controls);
:func:`forward` simulates with continuous state by calling it at every step.
"""

from __future__ import annotations

from hev_dp_planner.solver import dp_kernel as dp_kernel
from hev_dp_planner.errors import DPError as DPError
from hev_dp_planner.errors import GridError as GridError
from hev_dp_planner.errors import InfeasibleError as InfeasibleError
from hev_dp_planner.errors import TableError as TableError
from ._base import (_BOUNDARY_CANDIDATE_TOL as _BOUNDARY_CANDIDATE_TOL,
                    _CHUNK_ELEMENTS as _CHUNK_ELEMENTS, _DIRECT_MAX_STATES as _DIRECT_MAX_STATES,
                    _FLAT_MAX_CONTROLS as _FLAT_MAX_CONTROLS, _HULL_MIN_POINTS as _HULL_MIN_POINTS,
                    _MAX_GRID_POINTS as _MAX_GRID_POINTS, _MAX_GROUPS as _MAX_GROUPS,
                    _PREPARED_MAX_ELEMENTS as _PREPARED_MAX_ELEMENTS,
                    _PY_CHAIN_MAX as _PY_CHAIN_MAX, _SMALL_HULL as _SMALL_HULL,
                    _SMALL_SUBSET as _SMALL_SUBSET, SNAP_TOL as SNAP_TOL, FloatArray as FloatArray,
                    IntArray as IntArray, Method as Method)
from .bellman import (_bellman_at as _bellman_at, _boundaries_2d as _boundaries_2d, _row as _row,
                      _row_tables as _row_tables)
from .inputs import (DPGrid as DPGrid, StageProvider as StageProvider, Stages as Stages,
                     StageTable as StageTable, TerminalWindow as TerminalWindow,
                     _finite_fields as _finite_fields, _format_index as _format_index)
from .lookup import (_LOOKUP_CACHE as _LOOKUP_CACHE, _LOOKUP_CACHE_SIZE as _LOOKUP_CACHE_SIZE,
                     _check_step as _check_step, _realised as _realised, forward as forward,
                     lookup as lookup)
from .nodes import _interp as _interp, _interp_scalar as _interp_scalar, _Nodes as _Nodes
from .prepare import (_EMPTY_B2 as _EMPTY_B2, _EMPTY_F as _EMPTY_F, _EMPTY_F2 as _EMPTY_F2,
                      _EMPTY_I as _EMPTY_I, _coerce_table as _coerce_table, _Group as _Group,
                      _hull_sorted as _hull_sorted, _lower_hull as _lower_hull,
                      _monotone_chain as _monotone_chain, _Prep as _Prep, _prepare as _prepare,
                      _prepare_gathered as _prepare_gathered, _read_only as _read_only,
                      _snapped_floor as _snapped_floor, _sorted_quickhull as _sorted_quickhull)
from .results import (DPSolution as DPSolution, SolutionStatus as SolutionStatus,
                      Trajectory as Trajectory)
from .solve import (_boundary_value as _boundary_value,
                    _empty_interval_reason as _empty_interval_reason,
                    _report_intervals as _report_intervals, solve as solve)
from .stages import _Prefetcher as _Prefetcher, _stage_source as _stage_source
from .update import (_apply_2d as _apply_2d, _apply_flat as _apply_flat,
                     _apply_groups as _apply_groups, _map_local as _map_local,
                     _select_in_group as _select_in_group, _Stats as _Stats, _update as _update)

__all__ = [
    'SNAP_TOL',
    'Method',
    'StageTable',
    'StageProvider',
    'Stages',
    'DPGrid',
    'TerminalWindow',
    'DPSolution',
    'Trajectory',
    'solve',
    'lookup',
    'forward',
]
