"""Exceptions of the powertrain model package.

Every exception subclasses :class:`HevModelError` and a standard exception
(``ValueError`` mostly), so callers can catch either. Messages name the field
and the offending value and say what to fix.
"""

from __future__ import annotations

__all__ = [
    'HevModelError',
    'ParameterError',
    'CycleError',
    'BatteryPowerError',
    'ModeError',
    'FitDataError',
    'CompareError',
]


class HevModelError(Exception):
    """Base class of every error raised by :mod:`hev_sim_node`."""


class ParameterError(HevModelError, ValueError):
    """A vehicle parameter file or value is invalid.

    Attributes:
        key: dotted path of the offending key (``'battery.capacity_ah'``), or ``''``.
        value: the offending value, when there is one.
    """

    def __init__(self, key: str, value: object, reason: str, source: str = '') -> None:
        where = f'{source}: ' if source else ''
        shown = f' = {value!r}' if value is not _NO_VALUE else ''
        super().__init__(f'{where}{key}{shown}: {reason}')
        self.key = key
        self.value = value
        self.source = source


class CycleError(HevModelError, ValueError):
    """A drive-cycle (route) file or table is invalid."""


class BatteryPowerError(HevModelError, ValueError):
    """The requested battery power exceeds what the battery can deliver, U_o^2 / (4 R_b)."""


class ModeError(HevModelError, ValueError):
    """A clutch pair that is not one of the three modes, or a state off the mode's constraints."""


class FitDataError(HevModelError, ValueError):
    """A component-map file or a fitted-coefficient file is invalid."""


class CompareError(HevModelError, ValueError):
    """Bags or options that ``hev-compare`` cannot report on (a plan without steps, too few
    states, a route that does not cover the run, an output path that is a file, ...)."""


class _NoValue:
    def __repr__(self) -> str:  # pragma: no cover - never shown
        return '<no value>'


_NO_VALUE = _NoValue()
NO_VALUE = _NO_VALUE


class CycleFileError(CycleError):
    """A drive-cycle CSV file cannot be read or holds an invalid value.

    Attributes:
        path: the file, as given.
        line: 1-based line number in the file, or ``None`` when the error is not on one line.
        column: the column (header name) concerned, or ``''``.
        value: the offending cell or value, or :data:`NO_VALUE`.
    """

    def __init__(self, message: str, path: str, line: int | None = None, column: str = '',
                 value: object = _NO_VALUE) -> None:
        super().__init__(message)
        self.path = path
        self.line = line
        self.column = column
        self.value = value


__all__ += ['CycleFileError']
