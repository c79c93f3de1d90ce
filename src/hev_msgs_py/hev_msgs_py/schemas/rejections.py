"""Rejection reasons of a command, keyed to the PlantState counters."""

from __future__ import annotations

from ..errors import BadValue, NonFinite, SchemaError
from .messages import PLANT_STATE

__all__ = ['REJECTION_COUNTERS', 'rejection_counter']

REJECTION_COUNTERS: tuple[str, ...] = tuple(
    n for n in PLANT_STATE.field_names if n.startswith('rejected_') and n != 'rejected_commands'
)
"""PlantState per-reason rejection counters; they add up to ``rejected_commands``."""


def rejection_counter(error: SchemaError) -> str:
    """The PlantState counter a command that failed to decode with ``error`` counts in.

    ``rejected_nonfinite`` for :class:`NonFinite`; ``rejected_bad_clutch`` for a BadValue on
    ``u_c1``/``u_c2``; ``rejected_bad_schema`` for every other SchemaError. The plant's own
    checks count in ``rejected_torque_limit`` and ``rejected_stale_step``.
    """
    if isinstance(error, NonFinite):
        return 'rejected_nonfinite'
    if isinstance(error, BadValue) and set(error.field.split(',')) & {'u_c1', 'u_c2'}:
        return 'rejected_bad_clutch'
    return 'rejected_bad_schema'
