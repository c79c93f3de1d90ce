"""Operating modes and clutch pairs: :class:`Mode`, :func:`mode_from_clutches`,
:func:`clutches_of`."""

from __future__ import annotations

import numbers
from enum import IntEnum
from types import MappingProxyType
from typing import Mapping

import numpy as np

from ..errors import BadValue

__all__ = ['Mode', 'CLUTCHES_OF_MODE', 'mode_from_clutches', 'clutches_of']


class Mode(IntEnum):
    """Operating mode of the two-PG powertrain, set by the clutch pair (u_c1, u_c2)."""

    EV = 0
    """Electric only: (u_c1, u_c2) = (0, 0)."""
    PARALLEL = 1
    """Parallel: (1, 1)."""
    SPLIT = 2
    """Power-split: (0, 1)."""


CLUTCHES_OF_MODE: Mapping[Mode, tuple[int, int]] = MappingProxyType(
    {Mode.EV: (0, 0), Mode.PARALLEL: (1, 1), Mode.SPLIT: (0, 1)}
)
"""Clutch pair (u_c1, u_c2) of each mode; (1, 0) is no mode."""

_MODE_OF_CLUTCHES: Mapping[tuple[int, int], Mode] = MappingProxyType(
    {pair: mode for mode, pair in CLUTCHES_OF_MODE.items()}
)

_CLUTCH_FIX = 'is not a mode; use (0, 0) EV, (1, 1) parallel or (0, 1) power-split'


def _flag(value: object, name: str, where: str) -> int:
    """``value`` as a clutch flag 0/1, or :class:`BadValue` naming ``name``."""
    if isinstance(value, (numbers.Real, np.bool_)):
        x = float(value)
        if x in (0.0, 1.0):
            return int(x)
    raise BadValue(where, name, value, 'must be 0 (open) or 1 (engaged)')


def mode_from_clutches(u_c1: object, u_c2: object) -> Mode:
    """Mode of the clutch pair (u_c1, u_c2) (each 0 open / 1 engaged).

    Raises:
        BadValue: a flag is not 0/1, or the pair is (1, 0), which is no mode.
    """
    c1 = _flag(u_c1, 'u_c1', 'mode_from_clutches')
    c2 = _flag(u_c2, 'u_c2', 'mode_from_clutches')
    try:
        return _MODE_OF_CLUTCHES[(c1, c2)]
    except KeyError:
        raise BadValue('mode_from_clutches', 'u_c1,u_c2', (c1, c2), _CLUTCH_FIX) from None


def clutches_of(mode: object) -> tuple[int, int]:
    """Clutch pair (u_c1, u_c2) of ``mode`` (a :class:`Mode` or its integer 0/1/2).

    Raises:
        BadValue: ``mode`` is not 0, 1 or 2.
    """
    if isinstance(mode, numbers.Real) and float(mode) in (0.0, 1.0, 2.0):
        return CLUTCHES_OF_MODE[Mode(int(float(mode)))]
    raise BadValue('clutches_of', 'mode', mode, 'must be 0 (EV), 1 (PARALLEL) or 2 (SPLIT)')
