"""The plan message: :class:`PlanPoint` rows in a :class:`PlannedTrajectory`, and what its
header means (:data:`PLAN_MODEL_CODES`, :data:`PLAN_TERMINAL_HALF_WIDTH`).

These constants belong to the message: the planner writes them, the analysis
(``hev_sim_node.analysis.compare``) reads them, neither defines them.
"""

from __future__ import annotations

from dataclasses import field as _dc_field
from typing import Sequence, cast

import numpy as np
import numpy.typing as npt

from ..errors import WrongLayout, WrongLength
from .description import FloatArray, Schema, _short
from .modes import Mode
from .records import Record, _init_fields, _record, spec
from .validation import _check_rows

__all__ = ['PlanPoint', 'PlannedTrajectory', 'PLAN_POINT', 'PLAN_COLUMNS', 'PLAN_MODEL_CODES',
           'PLAN_TERMINAL_HALF_WIDTH', 'PLANNED_TRAJECTORY']


@_record('PlanPoint', 1, description='one step (row) of the planned trajectory')
class PlanPoint(Record):
    """Step k of the planned trajectory (``hev_msgs_py/PlanPoint@1``, a row of the plan)."""

    time_s: float = spec('s', 'start of step k (= k * dt_s)', minimum=0.0)
    mode: Mode = spec('-', 'planned mode over step k: 0 EV, 1 parallel, 2 power-split', enum=Mode)
    tau_e_nm: float = spec('N*m', 'engine torque over step k')
    omega_e_rad_s: float = spec('rad/s', 'engine speed over step k')
    tau_m_nm: float = spec('N*m', 'motor (MG2) torque over step k; > 0 motoring')
    tau_g_nm: float = spec('N*m', 'generator (MG1) torque over step k; > 0 motoring')
    tau_b_nm: float = spec(
        'N*m', 'friction brake torque at the wheels; a magnitude, >= 0', minimum=0.0
    )
    soc: float = spec(
        '1', 'state of charge at the end of step k; a fraction in [0, 1]', minimum=0.0, maximum=1.0
    )
    cost_g: float = spec('g', 'stage cost of step k, fuel-equivalent grams')
    v_m_s: float = spec('m/s', 'vehicle speed at the start of step k (from the route)')


PLAN_POINT: Schema[PlanPoint] = PlanPoint.SCHEMA
PLAN_COLUMNS: tuple[str, ...] = PLAN_POINT.field_names
"""Column names of :attr:`PlannedTrajectory.points`, in order."""

PLAN_MODEL_CODES: dict[str, int] = {'exact': 0, 'baseline': 1, 'ecms': 2}
"""``PlannedTrajectory.model_code``: the powertrain model the planner used, by name
('ecms': the ECMS node's open-loop forecast, not a DP plan)."""

PLAN_TERMINAL_HALF_WIDTH = 0.005
"""The terminal window of every plan, |SoC(N) - SoC(0)| <= this (problem (38)); a report
measures how far a run ends outside it."""


@_record(
    'PlannedTrajectory',
    1,
    description='the planned trajectory, published once (transient-local); rows are PlanPoint',
    row_schema=PLAN_POINT,
    eq=False,
)
class PlannedTrajectory(Record):
    """The DP plan (``hev_msgs_py/PlannedTrajectory@1``): a header and ``n_steps`` rows.

    ``points`` is a read-only float64 array of shape (n_steps, 10) whose columns are
    :data:`PLAN_COLUMNS` (the :class:`PlanPoint` fields; ``mode`` as 0./1./2.).
    """

    n_steps: int = spec('count', 'number of steps (rows)', integer=True, minimum=1.0)
    dt_s: float = spec('s', 'step length', exclusive_minimum=0.0)
    case_code: int = spec(
        '-', 'route (drive-cycle) case code, as defined by the planner', integer=True, minimum=0.0
    )
    model_code: int = spec(
        '-', 'code of the powertrain model the plan was computed with', integer=True, minimum=0.0
    )
    soc0: float = spec(
        '1', 'state of charge at the start of step 0; a fraction in [0, 1]',
        minimum=0.0, maximum=1.0,
    )
    total_cost_g: float = spec('g', 'total cost of the plan, fuel-equivalent grams')
    points: FloatArray = _dc_field(repr=False)

    def __post_init__(self) -> None:
        _init_fields(self)
        label = self.SCHEMA.label
        raw = self.points
        try:
            arr = np.array(raw, copy=True)
        except (ValueError, TypeError, OverflowError) as exc:
            raise WrongLayout(
                label, 'points', _short(raw), f'must be a numeric array (n_steps, 10) ({exc})'
            ) from None
        if arr.dtype.kind not in 'fiub':
            raise WrongLayout(
                label, 'points', _short(raw), 'must be a numeric array (n_steps, 10)'
            )
        arr = arr.astype(np.float64)
        ncol = PLAN_POINT.n_fields
        if arr.shape != (self.n_steps, ncol):
            raise WrongLength(
                label,
                'points',
                f'shape {arr.shape}',
                f'must have shape (n_steps, {ncol}) = ({self.n_steps}, {ncol}); columns '
                f'{", ".join(PLAN_COLUMNS)}',
            )
        _check_rows(PLAN_POINT, arr, label=label, rows=True)
        arr.setflags(write=False)
        object.__setattr__(self, 'points', arr)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PlannedTrajectory):
            return NotImplemented
        same_points = bool(np.array_equal(self.points, other.points))
        return self.as_dict() == other.as_dict() and same_points

    __hash__ = None  # type: ignore[assignment]

    def __len__(self) -> int:
        return self.n_steps

    def values(self) -> tuple[float, ...]:
        """Header then rows, row-major: the ``data`` of the message."""
        return tuple(self.flat().tolist())

    def flat(self) -> FloatArray:
        """Header then rows, row-major, as one float64 array (length 6 + 10 * n_steps)."""
        head = np.asarray(Record.values(self), dtype=np.float64)
        return np.concatenate([head, self.points.ravel()])

    def column(self, name: str) -> FloatArray:
        """Column ``name`` (a :data:`PLAN_COLUMNS` entry) as a read-only view, length n_steps."""
        return self.points[:, PLAN_POINT.index(name)]

    @property
    def modes(self) -> npt.NDArray[np.int64]:
        """Planned mode of each step as integers (compare with :class:`Mode`)."""
        return self.column('mode').astype(np.int64)

    def point(self, k: int) -> PlanPoint:
        """Row ``k`` as a :class:`PlanPoint` record."""
        return PlanPoint(**dict(zip(PLAN_COLUMNS, self.points[k].tolist())))

    @classmethod
    def from_points(
        cls,
        points: npt.ArrayLike | Sequence[PlanPoint],
        *,
        dt_s: float,
        case_code: int,
        model_code: int,
        soc0: float,
        total_cost_g: float,
    ) -> PlannedTrajectory:
        """Plan from rows (an (n, 10) array in :data:`PLAN_COLUMNS` order, or PlanPoints)."""
        if isinstance(points, Sequence) and points and isinstance(points[0], PlanPoint):
            rows = [p.values() for p in cast(Sequence[PlanPoint], points)]
            arr = np.asarray(rows, dtype=np.float64)
        else:
            arr = np.asarray(points)
        n = int(arr.shape[0]) if arr.ndim >= 1 else 0
        return cls(
            n_steps=n,
            dt_s=dt_s,
            case_code=case_code,
            model_code=model_code,
            soc0=soc0,
            total_cost_g=total_cost_g,
            points=arr,
        )

    @classmethod
    def from_columns(
        cls,
        *,
        dt_s: float,
        case_code: int,
        model_code: int,
        soc0: float,
        total_cost_g: float,
        **columns: npt.ArrayLike,
    ) -> PlannedTrajectory:
        """Plan from one 1-D array per :data:`PLAN_COLUMNS` entry (all of them, same length)."""
        label = cls.SCHEMA.label
        missing = [c for c in PLAN_COLUMNS if c not in columns]
        extra = [c for c in columns if c not in PLAN_COLUMNS]
        if missing or extra:
            raise WrongLayout(
                label, 'columns', sorted(columns), f'missing {missing}, unknown {extra}; '
                f'give exactly {", ".join(PLAN_COLUMNS)}'
            )
        try:
            arr = np.column_stack([np.asarray(columns[c], dtype=np.float64) for c in PLAN_COLUMNS])
        except (ValueError, TypeError) as exc:
            raise WrongLayout(
                label, 'columns', sorted(columns),
                f'need 1-D numeric arrays of one length ({exc})',
            ) from None
        return cls.from_points(
            arr, dt_s=dt_s, case_code=case_code, model_code=model_code, soc0=soc0,
            total_cost_g=total_cost_g,
        )


PLANNED_TRAJECTORY: Schema[PlannedTrajectory] = PlannedTrajectory.SCHEMA
