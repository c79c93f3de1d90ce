"""Types and constants shared by the rooms of the 1-D DP.

Part of :mod:`hev_dp_planner.solver.dp_core`, whose docstring explains the method.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

SNAP_TOL: float = 1e-9
"""Snap tolerance in grid-position units (a fraction of the grid spacing)."""

Method = Literal['boundary_line', 'naive']

_MAX_GRID_POINTS = 1_000_000
_DIRECT_MAX_STATES = 16  # up to this many states a direct minimum beats the hull
_HULL_MIN_POINTS = 48  # groups smaller than this are minimised directly
_MAX_GROUPS = 64  # more offset groups than this: flat brute force
_CHUNK_ELEMENTS = 1 << 16  # elements per brute-force block (cache-sized; 2x faster than 1M)
_BOUNDARY_CANDIDATE_TOL = 16.0 * SNAP_TOL
_SMALL_HULL = 48  # at most this many points: the hull is built by sorting
_PY_CHAIN_MAX = 192  # up to this many sorted points a Python monotone chain is fastest
_SMALL_SUBSET = 8  # boundary values over this few controls are evaluated in Python
_PREPARED_MAX_ELEMENTS = 24_000_000  # prepared tables kept for steps that share one
_FLAT_MAX_CONTROLS = 8  # this few feasible controls: one interpolation for every state
