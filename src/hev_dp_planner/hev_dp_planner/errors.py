"""Exceptions of the DP planner package.

Every exception subclasses :class:`DPError`, itself a :class:`ValueError`, so callers can
catch either. Messages name the field and the offending value and say what to fix.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    'DPError',
    'GridError',
    'TableError',
    'InfeasibleError',
]


class DPError(ValueError):
    """Base class of every error raised by :mod:`hev_dp_planner`."""


class GridError(DPError):
    """An option of the state grid (or of the terminal window) is invalid.

    Attributes:
        field (str):
            Name of the offending option (``'dx'``, ``'x_min'``, ...).
        value (object):
            The offending value.
    """

    def __init__(self, field: str, value: object, reason: str) -> None:
        super().__init__(f'{field} = {value!r}: {reason}')
        self.field = field
        self.value = value


class TableError(DPError):
    """A stage table (cost and state change of every control at one step) is invalid.

    Attributes:
        field (str):
            ``'cost'``, ``'dx'`` or ``'stages'``.
        step (int or None):
            Step index of the offending table, when known.
    """

    def __init__(self, field: str, reason: str, step: int | None = None) -> None:
        where = f'step {step}: ' if step is not None else ''
        super().__init__(f'{where}{field}: {reason}')
        self.field = field
        self.step = step
        self.reason = reason


class InfeasibleError(DPError):
    """No state of the grid can reach the terminal window (or no trajectory exists).

    Attributes:
        step (int or None):
            The step from which (going backwards, down to step 0) the problem is infeasible.
        solution (object or None):
            The (infeasible) :class:`~hev_dp_planner.solver.dp_core.DPSolution`, when one was built;
            it carries the per-step report (``no_control_steps``, ``infeasible_from``, ...).
    """

    def __init__(self, message: str, step: int | None = None, solution: Any = None) -> None:
        super().__init__(message)
        self.step = step
        self.solution = solution
