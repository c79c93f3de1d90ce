"""Drive cycles (routes): a validated speed trace, a CSV loader and built-in modal cycles.

A :class:`DriveCycle` is a speed trace ``v(t)`` in m/s on a strictly increasing time grid in s
that starts at 0. Between samples the speed is linear in time (that is what
:meth:`DriveCycle.at`, :meth:`DriveCycle.resampled` and :attr:`DriveCycle.distance_m` assume);
the DP planner instead holds the acceleration constant over a step, which for a linear
speed ramp is the same thing (see :meth:`DriveCycle.acceleration_m_s2`).

Sources of cycles:

* :func:`load_cycle_csv` reads a CSV file whose header names carry the units
  (``time_s`` and one of ``speed_mps``, ``speed_m_s``, ``speed_kmh``, ``speed_km_h``,
  ``speed_mph``) and reports every problem as one line naming the file, line, column and value.
* :func:`nedc` and :func:`japan_10_15` build the two regulatory cycles from their *modal*
  definitions (the operation tables of the regulations, written out below as
  :class:`ModalOperation` rows), interpolated linearly to 1 Hz. No third-party speed trace
  is shipped; the 1 Hz reference traces in ``shared/data/cycles`` are read by the tests only.
* :func:`builtin_cycle` and :func:`get_cycle` select one of those by name (or a CSV path).
"""

from __future__ import annotations

import csv
import math
import os
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Final, Literal, NamedTuple, Sequence, Union, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import CycleError, CycleFileError

__all__ = [
    'DriveCycle',
    'ModalOperation',
    'OperationKind',
    'modal_cycle',
    'load_cycle_csv',
    'parse_cycle_csv',
    'nedc',
    'ece15_urban',
    'eudc',
    'japan_10_15',
    'japan_10_mode',
    'japan_15_mode',
    'builtin_cycle',
    'get_cycle',
    'BUILTIN_CYCLES',
    'CYCLE_ALIASES',
    'ECE15_OPERATIONS',
    'EUDC_OPERATIONS',
    'JAPAN_10_MODE_OPERATIONS',
    'JAPAN_15_MODE_OPERATIONS',
    'JAPAN_10_15_LEAD_IN_IDLE_S',
    'TIME_COLUMN',
    'SPEED_COLUMNS',
    'KMH_TO_M_S',
    'MPH_TO_M_S',
    'MAX_DURATION_S',
    'MAX_SPEED_M_S',
    'MIN_TIME_STEP_S',
    'MAX_SAMPLES',
]

StrPath = Union[str, 'os.PathLike[str]']
FloatArray = NDArray[np.float64]

KMH_TO_M_S: Final[float] = 1.0 / 3.6
"""1 km/h in m/s."""
MPH_TO_M_S: Final[float] = 0.44704
"""1 mph in m/s (exact: 1 mile = 1609.344 m)."""

MAX_DURATION_S: Final[float] = 24.0 * 3600.0
"""Longest accepted route, s (24 h). Longer traces are almost surely a unit mistake (ms)."""
MAX_SPEED_M_S: Final[float] = 100.0
"""Highest accepted speed, m/s (360 km/h): above it the header's unit is surely wrong."""
MIN_TIME_STEP_S: Final[float] = 1e-3
"""Smallest accepted time step, s (1 ms); also the smallest ``dt_s`` of a resampling."""
MAX_SAMPLES: Final[int] = 10_000_000
"""Most samples a resampling may produce (memory guard)."""

TIME_COLUMN: Final[str] = 'time_s'
"""The one accepted name of the time column of a cycle CSV (seconds)."""
SPEED_COLUMNS: Final[dict[str, float]] = {
    'speed_mps': 1.0,
    'speed_m_s': 1.0,
    'speed_kmh': KMH_TO_M_S,
    'speed_km_h': KMH_TO_M_S,
    'speed_mph': MPH_TO_M_S,
}
"""Accepted speed columns and their factor to m/s, in order of preference (m/s, km/h, mph)."""

_STEP_TOLERANCE: Final[float] = 1e-9  # relative slack on MIN_TIME_STEP_S and on grid ends
_TIME_WORDS: Final[frozenset[str]] = frozenset({'time', 't', 'times', 'sec', 'seconds'})
_SPEED_WORDS: Final[frozenset[str]] = frozenset({'speed', 'v', 'velocity', 'spd', 'vel'})
_HEADER_NAME = re.compile(r'^(?P<base>[^\s_\[\(]+)(?:\s*[_\[\(]\s*(?P<unit>.*?)\s*[\]\)]?)?$')
_LINE_BREAK = re.compile(r'\r\n|\r|\n')
_LINE_BREAK_BYTES = re.compile(rb'\r\n|\r|\n')


def _accepted_speed_columns() -> str:
    return 'speed_mps or speed_m_s (m/s), speed_kmh or speed_km_h (km/h), speed_mph (mph)'


def _one_line(text: object) -> str:
    """``str(text)`` with line breaks escaped, so that an error message stays on one line."""
    return str(text).replace('\r', '\\r').replace('\n', '\\n')


# --------------------------------------------------------------------------------------------
# DriveCycle
# --------------------------------------------------------------------------------------------


def _as_vector(values: object, field: str, name: str) -> FloatArray:
    try:
        arr = np.array(values, dtype=np.float64, copy=True)
    except (TypeError, ValueError, OverflowError) as exc:
        raise CycleError(
            f'cycle {name!r}: {field} is not an array of numbers ({_one_line(exc)}); '
            f'pass a 1-D sequence of floats') from exc
    if arr.ndim != 1:
        raise CycleError(
            f'cycle {name!r}: {field} has shape {arr.shape}; pass a 1-D array '
            f'(one value per sample)')
    return arr


def _first(mask: NDArray[np.bool_]) -> int:
    return int(np.flatnonzero(mask)[0])


@dataclass(frozen=True, eq=False)
class DriveCycle:
    """A route: vehicle speed against time, validated on construction.

    The arrays are copied to ``float64`` and made read-only. Between samples the speed is
    taken as linear in time.

    Attributes:
        name: a label (``'nedc'``, a file stem, ...).
        time_s: sample times, s; 1-D, finite, strictly increasing, ``time_s[0] == 0``, steps of
            at least :data:`MIN_TIME_STEP_S`, last time at most :data:`MAX_DURATION_S`.
        speed_m_s: vehicle speed at each sample, m/s; finite, ``0 <= v <= MAX_SPEED_M_S``.

    Raises:
        CycleError: when any of the conditions above fails; the message names the field, the
            index and the value.
    """

    name: str
    time_s: FloatArray
    speed_m_s: FloatArray

    def __post_init__(self) -> None:
        name = self.name
        if not isinstance(name, str):
            raise CycleError(f'cycle name {name!r} is a {type(name).__name__}; pass a str')
        t = _as_vector(self.time_s, 'time_s', name)
        v = _as_vector(self.speed_m_s, 'speed_m_s', name)
        if t.size != v.size:
            raise CycleError(
                f'cycle {name!r}: time_s has {t.size} samples but speed_m_s has {v.size}; '
                f'give one speed per time')
        if t.size < 2:
            raise CycleError(
                f'cycle {name!r}: {t.size} sample(s); a cycle needs at least 2 samples')
        bad = ~np.isfinite(t)
        if bad.any():
            k = _first(bad)
            raise CycleError(f'cycle {name!r}: time_s[{k}] = {float(t[k])!r} is not finite')
        if t[0] != 0.0:
            raise CycleError(
                f'cycle {name!r}: time_s[0] = {float(t[0])!r}; a cycle starts at t = 0 s '
                f'(subtract the first time; load_cycle_csv does)')
        back = t[1:] <= t[:-1]
        if back.any():
            k = _first(back) + 1
            raise CycleError(
                f'cycle {name!r}: time_s[{k}] = {float(t[k])!r} is not after time_s[{k - 1}] = '
                f'{float(t[k - 1])!r}; times must be strictly increasing')
        if t[-1] > MAX_DURATION_S:
            raise CycleError(
                f'cycle {name!r}: duration time_s[-1] = {float(t[-1])!r} s exceeds 24 h '
                f'({MAX_DURATION_S:g} s); check that the times are in seconds')
        small = np.diff(t) < MIN_TIME_STEP_S * (1.0 - _STEP_TOLERANCE)
        if small.any():
            k = _first(small) + 1
            raise CycleError(
                f'cycle {name!r}: time step time_s[{k}] - time_s[{k - 1}] = '
                f'{float(t[k] - t[k - 1])!r} s is below {MIN_TIME_STEP_S:g} s; '
                f'check the time unit')
        bad = ~np.isfinite(v)
        if bad.any():
            k = _first(bad)
            raise CycleError(f'cycle {name!r}: speed_m_s[{k}] = {float(v[k])!r} is not finite')
        bad = v < 0.0
        if bad.any():
            k = _first(bad)
            raise CycleError(
                f'cycle {name!r}: speed_m_s[{k}] = {float(v[k])!r} is negative; '
                f'a speed is >= 0 m/s')
        bad = v > MAX_SPEED_M_S
        if bad.any():
            k = _first(bad)
            raise CycleError(
                f'cycle {name!r}: speed_m_s[{k}] = {float(v[k])!r} m/s exceeds '
                f'{MAX_SPEED_M_S:g} m/s '
                f'({MAX_SPEED_M_S * 3.6:g} km/h); check the speed unit')
        v = v + 0.0  # -0.0 -> 0.0
        t.flags.writeable = False
        v.flags.writeable = False
        object.__setattr__(self, 'time_s', t)
        object.__setattr__(self, 'speed_m_s', v)

    # -- identity ---------------------------------------------------------------------------

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DriveCycle):
            return NotImplemented
        return (self.name == other.name and np.array_equal(self.time_s, other.time_s)
                and np.array_equal(self.speed_m_s, other.speed_m_s))

    def __hash__(self) -> int:
        return hash((self.name, self.time_s.tobytes(), self.speed_m_s.tobytes()))

    def __repr__(self) -> str:
        return (f'DriveCycle(name={self.name!r}, n_samples={self.n_samples}, '
                f'duration_s={self.duration_s:g}, distance_m={self.distance_m:.1f})')

    # -- summary ----------------------------------------------------------------------------

    @property
    def n_samples(self) -> int:
        """Number of samples (steps + 1)."""
        return int(self.time_s.size)

    @property
    def duration_s(self) -> float:
        """Duration of the route, s (the last sample time, since the first is 0)."""
        return float(self.time_s[-1])

    @property
    def distance_m(self) -> float:
        """Distance driven, m: trapezoidal integral of the speed (exact for linear segments)."""
        t, v = self.time_s, self.speed_m_s
        return float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(t)))

    @property
    def max_speed_m_s(self) -> float:
        """Highest sampled speed, m/s."""
        return float(np.max(self.speed_m_s))

    @property
    def speed_km_h(self) -> FloatArray:
        """Speed at each sample, km/h (a new array)."""
        return self.speed_m_s * 3.6

    @property
    def is_uniform(self) -> bool:
        """``True`` when all time steps are equal (to 1e-9 relative)."""
        steps = np.diff(self.time_s)
        return bool(np.allclose(steps, steps[0], rtol=1e-9, atol=0.0))

    # -- operations -------------------------------------------------------------------------

    def acceleration_m_s2(self, include_last: bool = False) -> FloatArray:
        """Forward-difference acceleration, one value per step, m/s^2.

        ``a[k] = (v[k+1] - v[k]) / (t[k+1] - t[k])`` for ``k = 0 .. N-1``, with
        ``N = n_samples - 1`` steps. This is the acceleration a zero-order-hold DP step uses: over
        step ``k`` the vehicle starts at ``v[k]``, accelerates at the constant ``a[k]`` and reaches
        ``v[k+1]`` exactly, so the step's distance equals the trapezoid of
        :attr:`distance_m`.

        Args:
            include_last: when ``True``, append ``a[N] = 0`` so that the result has one value per
                *sample* (the vehicle holds its speed after the end of the route).

        Returns:
            ``float64`` array of length ``N`` (or ``N + 1`` with ``include_last``), m/s^2.
        """
        a = np.diff(self.speed_m_s) / np.diff(self.time_s)
        if include_last:
            a = np.append(a, 0.0)
        return a

    @overload
    def at(self, t_s: float) -> float: ...

    @overload
    def at(self, t_s: ArrayLike) -> float | FloatArray: ...

    def at(self, t_s: ArrayLike) -> float | FloatArray:
        """Speed at time(s) ``t_s``, m/s, by linear interpolation between samples.

        Args:
            t_s: a time or an array of times, s, within ``[0, duration_s]`` (a rounding slack of
                1e-9 relative is allowed at both ends).

        Returns:
            A float for a scalar ``t_s``, else an array of the same shape, m/s.

        Raises:
            CycleError: a time is not finite or outside the route.
        """
        try:
            tq = np.asarray(t_s, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise CycleError(f'cycle {self.name!r}: at(t_s={t_s!r}): t_s is not a number') from exc
        slack = _STEP_TOLERANCE * max(1.0, self.duration_s)
        bad = ~np.isfinite(tq) | (tq < -slack) | (tq > self.duration_s + slack)
        if bad.any():
            first = tq.reshape(-1)[_first(bad.reshape(-1))]
            raise CycleError(
                f'cycle {self.name!r}: at(t_s = {float(first)!r} s) is outside the route '
                f'[0, {self.duration_s:g}] s')
        v = np.interp(tq, self.time_s, self.speed_m_s)
        if np.ndim(v) == 0:
            return float(v)
        return np.asarray(v, dtype=np.float64)

    def resampled(self, dt_s: float) -> DriveCycle:
        """The same route on the uniform grid ``0, dt_s, 2 dt_s, ...``, by linear interpolation.

        The grid runs up to the duration: when ``duration_s`` is not a multiple of ``dt_s`` (to
        1e-9 relative) the last partial step is dropped, and with it its share of the distance.
        A grid finer than, or a multiple of, the original keeps the distance exactly; a coarser
        grid that misses breakpoints cuts corners and changes it.

        Args:
            dt_s: time step, s; finite and at least :data:`MIN_TIME_STEP_S`.

        Returns:
            A new :class:`DriveCycle` with the same name.

        Raises:
            CycleError: ``dt_s`` is not a finite number >= 1 ms, exceeds the duration, or would
                give more than :data:`MAX_SAMPLES` samples.
        """
        dt = _check_dt(dt_s, self.name)
        n_steps = math.floor(self.duration_s / dt * (1.0 + _STEP_TOLERANCE))
        if n_steps < 1:
            raise CycleError(
                f'cycle {self.name!r}: dt_s = {dt_s!r} s exceeds the duration '
                f'{self.duration_s:g} s; choose a smaller step')
        if n_steps + 1 > MAX_SAMPLES:
            raise CycleError(
                f'cycle {self.name!r}: dt_s = {dt_s!r} s gives {n_steps + 1} samples, more than '
                f'{MAX_SAMPLES}; choose a larger step')
        grid = np.minimum(np.arange(n_steps + 1, dtype=np.float64) * dt, self.duration_s)
        return DriveCycle(self.name, grid, np.interp(grid, self.time_s, self.speed_m_s))


def _check_dt(dt_s: object, name: str) -> float:
    try:
        dt = float(dt_s)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise CycleError(
            f'cycle {name!r}: dt_s = {dt_s!r} is not a number; give the time step in s') from exc
    if isinstance(dt_s, bool) or not math.isfinite(dt) or dt < MIN_TIME_STEP_S:
        raise CycleError(
            f'cycle {name!r}: dt_s = {dt_s!r}; the time step must be a finite number of seconds '
            f'>= {MIN_TIME_STEP_S:g}')
    return dt


# --------------------------------------------------------------------------------------------
# CSV loader
# --------------------------------------------------------------------------------------------


def _fail(source: str, message: str, line: int | None = None, column: str = '',
          value: object = None, has_value: bool = False) -> CycleFileError:
    where = source if line is None else f'{source}: line {line}'
    if column:
        where += f', column {column!r}'
    text = f'{where}: {message}' if not has_value else f'{where}: value {value!r} {message}'
    if has_value:
        return CycleFileError(_one_line(text), source, line, column, value)
    return CycleFileError(_one_line(text), source, line, column)


def load_cycle_csv(path: StrPath, dt_s: float | None = None,
                   name: str | None = None) -> DriveCycle:
    """Read a drive cycle from a CSV file whose header names declare the units.

    Format: any number of comment lines (first non-blank character ``#``) and blank lines,
    which are skipped wherever they are; then a header row; then one data row per sample.
    The file is UTF-8 (a byte-order mark is allowed); fields are comma-separated (``csv``
    module quoting). Header names are matched after stripping blanks and lower-casing.

    * Time: column ``time_s`` (seconds). Times must be finite and strictly increasing, with
      steps of at least :data:`MIN_TIME_STEP_S`. The first time need not be 0: **the trace is
      shifted so that it starts at 0** (a file cut out of a longer log loads as is).
    * Speed: one of ``speed_mps``, ``speed_m_s`` (m/s), ``speed_kmh``, ``speed_km_h`` (km/h),
      ``speed_mph`` (mph). With several, the first in that order is used (m/s, then km/h,
      then mph) and the others are ignored. Speeds must be finite, >= 0 and at most
      :data:`MAX_SPEED_M_S`.
    * Other columns are ignored. A data row needs as many fields as the header (extra fields
      are allowed only when blank).
    * The route spans at most 24 h and has at least 2 samples.

    Args:
        path: the CSV file.
        dt_s: when given, the cycle is resampled onto ``0, dt_s, 2 dt_s, ...`` (see
            :meth:`DriveCycle.resampled`), s.
        name: the cycle's name; the file stem by default.

    Returns:
        The validated :class:`DriveCycle` (speeds in m/s).

    Raises:
        CycleFileError: (a :class:`CycleError`) with a one-line message naming the file, the line,
            the column and the offending value, and what to fix: file missing or unreadable,
            not UTF-8, empty, no header / no data rows, missing ``time_s`` or speed column, a
            column without unit (``time``, ``speed``) or with an unknown unit (``speed_kph``),
            a non-numeric, empty, NaN or infinite cell, a negative or implausible speed, a time
            not strictly increasing, a route over 24 h, fewer than 2 samples.
        CycleError: a bad ``dt_s``.
    """
    source = _one_line(os.fspath(path)) if isinstance(path, (str, os.PathLike)) else repr(path)
    try:
        file = Path(path)
        raw = file.read_bytes()
    except FileNotFoundError as exc:
        raise _fail(source, 'drive-cycle file not found; check the path') from exc
    except IsADirectoryError as exc:
        raise _fail(source, 'is a directory; give the path of a CSV file') from exc
    except PermissionError as exc:
        raise _fail(source, 'cannot read the file: permission denied') from exc
    except (OSError, TypeError, ValueError) as exc:
        reason = getattr(exc, 'strerror', None) or exc
        raise _fail(source, f'cannot read the file ({_one_line(reason)}); check the path') from exc
    try:
        text = raw.decode('utf-8-sig')
    except UnicodeDecodeError as exc:
        line = len(_LINE_BREAK_BYTES.findall(raw, 0, exc.start)) + 1
        bad = raw[exc.start:exc.start + 1]
        raise _fail(source, f'is not UTF-8 text (byte 0x{bad.hex()} at offset {exc.start}); '
                    f'save the file as UTF-8', line=line) from exc
    return parse_cycle_csv(text, source=source, name=file.stem if name is None else name,
                           dt_s=dt_s)


def _split_row(line: str, lineno: int, source: str) -> list[str]:
    try:
        rows = list(csv.reader([line], strict=True))
    except csv.Error as exc:
        raise _fail(source, f'malformed CSV ({_one_line(exc)}); fix the quoting',
                    line=lineno) from exc
    return rows[0] if rows else []


def _looks_numeric(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _find_columns(names: list[str], raw_names: list[str], lineno: int,
                  source: str) -> tuple[int, int, float]:
    """Indices of the time and speed columns and the speed factor to m/s."""
    if names and all(_looks_numeric(n) for n in names if n):
        raise _fail(source, f'the header {",".join(raw_names)!r} looks like data; the first '
                    f'non-comment line must be a header such as "time_s,speed_kmh"', line=lineno)
    shown = ', '.join(repr(n) for n in raw_names)

    def parts(i: int) -> tuple[str, str | None]:
        m = _HEADER_NAME.match(names[i])
        if m is None:
            return names[i], None
        return m.group('base'), m.group('unit')

    # time
    hits = [i for i, n in enumerate(names) if n == TIME_COLUMN]
    if len(hits) > 1:
        raise _fail(source, f'duplicate time column {TIME_COLUMN!r} (fields {hits[0] + 1} and '
                    f'{hits[1] + 1}); keep one', line=lineno, column=TIME_COLUMN)
    if not hits:
        for i in range(len(names)):
            base, unit = parts(i)
            if base in _TIME_WORDS:
                col = raw_names[i]
                if unit is None or unit == '':
                    raise _fail(source, f'time column {col!r} has no unit; name it '
                                f'{TIME_COLUMN!r} (seconds)', line=lineno, column=col)
                raise _fail(source, f'unknown time unit {unit!r} in column {col!r}; the time '
                            f'column must be {TIME_COLUMN!r} (seconds)', line=lineno, column=col)
        raise _fail(source, f'no time column: the header ({shown}) needs {TIME_COLUMN!r} '
                    f'(seconds)', line=lineno)
    i_time = hits[0]

    # speed, in order of preference
    for col, factor in SPEED_COLUMNS.items():
        hits = [i for i, n in enumerate(names) if n == col]
        if len(hits) > 1:
            raise _fail(source, f'duplicate speed column {col!r} (fields {hits[0] + 1} and '
                        f'{hits[1] + 1}); keep one', line=lineno, column=col)
        if hits:
            return i_time, hits[0], factor
    for i in range(len(names)):
        base, unit = parts(i)
        if base in _SPEED_WORDS:
            col = raw_names[i]
            if unit is None or unit == '':
                raise _fail(source, f'speed column {col!r} has no unit; name it one of '
                            f'{_accepted_speed_columns()}', line=lineno, column=col)
            raise _fail(source, f'unknown speed unit {unit!r} in column {col!r}; accepted: '
                        f'{_accepted_speed_columns()}', line=lineno, column=col)
    raise _fail(source, f'no speed column: the header ({shown}) needs one of '
                f'{_accepted_speed_columns()}', line=lineno)


def _number(cell: str, lineno: int, column: str, source: str) -> float:
    text = cell.strip()
    if not text:
        raise _fail(source, 'is empty; every row needs a number here', line=lineno,
                    column=column, value=cell, has_value=True)
    try:
        x = float(text)
    except ValueError as exc:
        raise _fail(source, 'is not a number', line=lineno, column=column, value=cell,
                    has_value=True) from exc
    if not math.isfinite(x):
        raise _fail(source, 'is not finite (NaN or infinity); give a finite number',
                    line=lineno, column=column, value=cell, has_value=True)
    return x


def parse_cycle_csv(text: str, source: str = '<text>', name: str = 'cycle',
                    dt_s: float | None = None) -> DriveCycle:
    """Parse the text of a cycle CSV; the rules and errors are those of :func:`load_cycle_csv`.

    Args:
        text: the whole file content.
        source: how to name the text in error messages (the file path).
        name: the cycle's name.
        dt_s: optional resampling step, s.

    Returns:
        The validated :class:`DriveCycle`.

    Raises:
        CycleFileError: see :func:`load_cycle_csv`.
    """
    if not isinstance(text, str):
        raise _fail(source, f'expected the CSV text as str, got {type(text).__name__}')
    if text.startswith('\ufeff'):
        text = text[1:]
    entries = [(i + 1, line) for i, line in enumerate(_LINE_BREAK.split(text))
               if line.strip() and not line.lstrip().startswith('#')]
    if not entries:
        raise _fail(source, 'is empty (no header, no data; only blank or # comment lines); '
                    'write a header "time_s,speed_kmh" and one row per sample')
    header_line, header_text = entries[0]
    raw_names = [c.strip() for c in _split_row(header_text, header_line, source)]
    names = [c.lower() for c in raw_names]
    i_time, i_speed, factor = _find_columns(names, raw_names, header_line, source)
    time_col, speed_col = raw_names[i_time], raw_names[i_speed]
    if len(entries) < 2:
        raise _fail(source, f'no data rows after the header (line {header_line}); add one row '
                    f'per sample')

    times: list[float] = []
    speeds: list[float] = []
    first_line = prev_line = header_line
    for lineno, line in entries[1:]:
        fields = _split_row(line, lineno, source)
        if len(fields) < len(names) or any(f.strip() for f in fields[len(names):]):
            raise _fail(source, f'{len(fields)} field(s) but the header (line {header_line}) has '
                        f'{len(names)}; give every row the header\'s columns', line=lineno)
        t = _number(fields[i_time], lineno, time_col, source)
        v_raw = _number(fields[i_speed], lineno, speed_col, source)
        if v_raw < 0.0:
            raise _fail(source, 'is a negative speed; speeds are >= 0', line=lineno,
                        column=speed_col, value=fields[i_speed], has_value=True)
        v = v_raw * factor + 0.0
        if v > MAX_SPEED_M_S:
            raise _fail(source, f'is above {MAX_SPEED_M_S:g} m/s ({MAX_SPEED_M_S * 3.6:g} km/h); '
                        f'check the unit in the header', line=lineno, column=speed_col,
                        value=fields[i_speed], has_value=True)
        if times:
            if not t > times[-1]:
                raise _fail(source, f'is not after the previous time {times[-1]!r} s (line '
                            f'{prev_line}); times must be strictly increasing', line=lineno,
                            column=time_col, value=fields[i_time], has_value=True)
            if t - times[-1] < MIN_TIME_STEP_S * (1.0 - _STEP_TOLERANCE):
                raise _fail(source, f'is less than {MIN_TIME_STEP_S:g} s after the previous time '
                            f'{times[-1]!r} s (line {prev_line}); check the time unit',
                            line=lineno, column=time_col, value=fields[i_time], has_value=True)
            if t - times[0] > MAX_DURATION_S:
                raise _fail(source, f'is {t - times[0]:.6g} s after the first time (line '
                            f'{first_line}): the route is longer than 24 h; check the time unit',
                            line=lineno, column=time_col, value=fields[i_time], has_value=True)
        else:
            first_line = lineno
        times.append(t)
        speeds.append(v)
        prev_line = lineno

    if len(times) < 2:
        raise _fail(source, f'only one data row (line {first_line}); a cycle needs at least 2 '
                    f'samples', line=first_line)
    t_arr = np.asarray(times, dtype=np.float64)
    t_arr = t_arr - t_arr[0]  # documented: the trace is shifted to start at 0 s
    try:
        cycle = DriveCycle(name, t_arr, np.asarray(speeds, dtype=np.float64))
    except CycleFileError:
        raise
    except CycleError as exc:  # only reachable through rounding of the shift
        raise _fail(source, f'invalid after shifting the time to start at 0: {exc}') from exc
    if dt_s is not None:
        cycle = cycle.resampled(dt_s)
    return cycle


# --------------------------------------------------------------------------------------------
# Modal (regulatory) cycles
# --------------------------------------------------------------------------------------------

OperationKind = Literal['idle', 'accelerate', 'steady', 'decelerate', 'gear_change']


class ModalOperation(NamedTuple):
    """One row of a regulation's operation table: a linear speed ramp over a duration.

    Attributes:
        kind: ``'idle'``, ``'accelerate'``, ``'steady'``, ``'decelerate'`` or ``'gear_change'``.
        duration_s: duration of the operation, s (> 0).
        v_from_kmh: speed at its start, km/h.
        v_to_kmh: speed at its end, km/h.
        accel_m_s2: the acceleration the regulation lists for the row, m/s^2 (rounded there to
            0.01), or ``None``; kept as a transcription check, not used to build the trace.
    """

    kind: OperationKind
    duration_s: float
    v_from_kmh: float
    v_to_kmh: float
    accel_m_s2: float | None = None


def _op(kind: OperationKind, duration_s: float, v_from_kmh: float, v_to_kmh: float | None = None,
        accel_m_s2: float | None = None) -> ModalOperation:
    return ModalOperation(kind, duration_s, v_from_kmh,
                          v_from_kmh if v_to_kmh is None else v_to_kmh, accel_m_s2)


# UNECE Regulation No. 83, type I test, elementary urban cycle (ECE-15), operations 1-25 (195 s).
# A gear change keeps the speed of the operations around it; operation 22 lies between a
# 35 km/h cruise and a deceleration that starts at 32 km/h, so its speed ramps 35 -> 32 km/h.
ECE15_OPERATIONS: Final[tuple[ModalOperation, ...]] = (
    _op('idle', 11, 0.0),                      # 1   0-11 s
    _op('accelerate', 4, 0.0, 15.0, 1.04),     # 2   -15
    _op('steady', 8, 15.0),                    # 3   -23
    _op('decelerate', 2, 15.0, 10.0, -0.69),   # 4   -25
    _op('decelerate', 3, 10.0, 0.0, -0.92),    # 5   -28  clutch disengaged
    _op('idle', 21, 0.0),                      # 6   -49
    _op('accelerate', 5, 0.0, 15.0, 0.83),     # 7   -54
    _op('gear_change', 2, 15.0),               # 8   -56
    _op('accelerate', 5, 15.0, 32.0, 0.94),    # 9   -61
    _op('steady', 24, 32.0),                   # 10  -85
    _op('decelerate', 8, 32.0, 10.0, -0.75),   # 11  -93
    _op('decelerate', 3, 10.0, 0.0, -0.92),    # 12  -96  clutch disengaged
    _op('idle', 21, 0.0),                      # 13  -117
    _op('accelerate', 5, 0.0, 15.0, 0.83),     # 14  -122
    _op('gear_change', 2, 15.0),               # 15  -124
    _op('accelerate', 9, 15.0, 35.0, 0.62),    # 16  -133
    _op('gear_change', 2, 35.0),               # 17  -135
    _op('accelerate', 8, 35.0, 50.0, 0.52),    # 18  -143
    _op('steady', 12, 50.0),                   # 19  -155
    _op('decelerate', 8, 50.0, 35.0, -0.52),   # 20  -163
    _op('steady', 13, 35.0),                   # 21  -176
    _op('gear_change', 2, 35.0, 32.0),         # 22  -178
    _op('decelerate', 7, 32.0, 10.0, -0.86),   # 23  -185
    _op('decelerate', 3, 10.0, 0.0, -0.92),    # 24  -188 clutch disengaged
    _op('idle', 7, 0.0),                       # 25  -195
)

# UNECE Regulation No. 83, type I test, extra-urban cycle (EUDC), operations 1-21 (400 s).
EUDC_OPERATIONS: Final[tuple[ModalOperation, ...]] = (
    _op('idle', 20, 0.0),                        # 1   0-20 s
    _op('accelerate', 5, 0.0, 15.0, 0.83),       # 2   -25
    _op('gear_change', 2, 15.0),                 # 3   -27
    _op('accelerate', 9, 15.0, 35.0, 0.62),      # 4   -36
    _op('gear_change', 2, 35.0),                 # 5   -38
    _op('accelerate', 8, 35.0, 50.0, 0.52),      # 6   -46
    _op('gear_change', 2, 50.0),                 # 7   -48
    _op('accelerate', 13, 50.0, 70.0, 0.43),     # 8   -61
    _op('steady', 50, 70.0),                     # 9   -111
    _op('decelerate', 8, 70.0, 50.0, -0.69),     # 10  -119
    _op('steady', 69, 50.0),                     # 11  -188
    _op('accelerate', 13, 50.0, 70.0, 0.43),     # 12  -201
    _op('steady', 50, 70.0),                     # 13  -251
    _op('accelerate', 35, 70.0, 100.0, 0.24),    # 14  -286
    _op('steady', 30, 100.0),                    # 15  -316
    _op('accelerate', 20, 100.0, 120.0, 0.28),   # 16  -336
    _op('steady', 10, 120.0),                    # 17  -346
    _op('decelerate', 16, 120.0, 80.0, -0.69),   # 18  -362
    _op('decelerate', 8, 80.0, 50.0, -1.04),     # 19  -370
    _op('decelerate', 10, 50.0, 0.0, -1.39),     # 20  -380 clutch disengaged
    _op('idle', 20, 0.0),                        # 21  -400
)

# Japanese 10 mode (urban, 135 s, 0.664 km): three hills to 20, 40 and 40 km/h.
JAPAN_10_MODE_OPERATIONS: Final[tuple[ModalOperation, ...]] = (
    _op('idle', 20, 0.0),                   # 0-20 s
    _op('accelerate', 7, 0.0, 20.0),        # -27
    _op('steady', 15, 20.0),                # -42
    _op('decelerate', 7, 20.0, 0.0),        # -49
    _op('idle', 16, 0.0),                   # -65
    _op('accelerate', 14, 0.0, 40.0),       # -79
    _op('steady', 15, 40.0),                # -94
    _op('decelerate', 10, 40.0, 20.0),      # -104
    _op('steady', 2, 20.0),                 # -106
    _op('accelerate', 12, 20.0, 40.0),      # -118
    _op('decelerate', 10, 40.0, 20.0),      # -128
    _op('decelerate', 7, 20.0, 0.0),        # -135
)

# Japanese 15 mode (suburban, 231 s): plateaus 50, 40, 60, 70, 50, 70 km/h.
JAPAN_15_MODE_OPERATIONS: Final[tuple[ModalOperation, ...]] = (
    _op('idle', 65, 0.0),                   # 0-65 s
    _op('accelerate', 18, 0.0, 50.0),       # -83
    _op('steady', 12, 50.0),                # -95
    _op('decelerate', 4, 50.0, 40.0),       # -99
    _op('steady', 4, 40.0),                 # -103
    _op('accelerate', 16, 40.0, 60.0),      # -119
    _op('steady', 10, 60.0),                # -129
    _op('accelerate', 11, 60.0, 70.0),      # -140
    _op('steady', 10, 70.0),                # -150
    _op('decelerate', 10, 70.0, 50.0),      # -160
    _op('steady', 4, 50.0),                 # -164
    _op('accelerate', 22, 50.0, 70.0),      # -186
    _op('steady', 5, 70.0),                 # -191
    _op('decelerate', 20, 70.0, 30.0),      # -211
    _op('decelerate', 10, 30.0, 0.0),       # -221
    _op('idle', 10, 0.0),                   # -231
)

JAPAN_10_15_LEAD_IN_IDLE_S: Final[float] = 24.0
"""Idle before the first 10 mode of the 10-15 sequence, s: 24 + 3 x 135 + 231 = 660 s."""


def _check_operations(name: str, operations: Sequence[ModalOperation]) -> None:
    previous = 0.0
    for i, op in enumerate(operations):
        where = f'modal cycle {name!r}, operation {i + 1} ({op.kind})'
        if not all(isinstance(x, (int, float)) and math.isfinite(x)
                   for x in (op.duration_s, op.v_from_kmh, op.v_to_kmh)):
            raise CycleError(f'{where}: duration and speeds must be finite numbers, got {op!r}')
        if op.duration_s <= 0:
            raise CycleError(f'{where}: duration_s = {op.duration_s!r}; give a duration > 0 s')
        if op.v_from_kmh < 0 or op.v_to_kmh < 0:
            raise CycleError(f'{where}: speeds {op.v_from_kmh!r} -> {op.v_to_kmh!r} km/h; '
                             f'speeds are >= 0')
        if op.v_from_kmh != previous:
            raise CycleError(f'{where}: starts at {op.v_from_kmh!r} km/h but the previous '
                             f'operation ends at {previous!r} km/h; the trace must be continuous')
        dv = op.v_to_kmh - op.v_from_kmh
        ok = {
            'idle': op.v_from_kmh == 0.0 and dv == 0.0,
            'steady': dv == 0.0,
            'accelerate': dv > 0.0,
            'decelerate': dv < 0.0,
            'gear_change': True,
        }.get(op.kind)
        if ok is None:
            raise CycleError(f'{where}: unknown kind {op.kind!r}; use idle, accelerate, steady, '
                             f'decelerate or gear_change')
        if not ok:
            raise CycleError(f'{where}: {op.v_from_kmh!r} -> {op.v_to_kmh!r} km/h does not fit '
                             f'the kind {op.kind!r}')
        previous = op.v_to_kmh


def modal_cycle(name: str, operations: Sequence[ModalOperation],
                dt_s: float | None = 1.0) -> DriveCycle:
    """Build a cycle from a table of modal operations (linear ramps), sampled every ``dt_s``.

    The breakpoints are the operation boundaries; the speed is linear between them, so sampling
    at 1 Hz a table of whole-second durations is exact (distance included).

    Args:
        name: the cycle's name.
        operations: the rows, in order; the first starts at 0 s. Each starts at the speed the
            previous one ends with (from 0 km/h).
        dt_s: sampling step, s; ``None`` keeps just the breakpoints.

    Returns:
        The :class:`DriveCycle` (speeds converted to m/s).

    Raises:
        CycleError: an empty table, a duration <= 0, a negative speed, a discontinuity, or a row
            whose speeds contradict its kind (e.g. a ``'steady'`` row changing speed).
    """
    if not operations:
        raise CycleError(f'modal cycle {name!r}: no operations; give at least one')
    _check_operations(name, operations)
    t = np.concatenate(([0.0], np.cumsum([float(op.duration_s) for op in operations])))
    v = np.array([0.0] + [op.v_to_kmh for op in operations], dtype=np.float64) * KMH_TO_M_S
    cycle = DriveCycle(name, t, v)
    return cycle if dt_s is None else cycle.resampled(dt_s)


def _chain(name: str, parts: Sequence[Sequence[ModalOperation]]) -> DriveCycle:
    return modal_cycle(name, [op for part in parts for op in part])


@lru_cache(maxsize=None)
def ece15_urban() -> DriveCycle:
    """ECE-15 elementary urban cycle: 195 s, about 1.013 km, 50 km/h top, at 1 Hz.

    UNECE Regulation No. 83 (type I test), operation table of the elementary urban cycle
    (operations 1-25: :data:`ECE15_OPERATIONS`); the same cycle as EEC Directive 90/C81/01.
    """
    return modal_cycle('ece15', ECE15_OPERATIONS)


@lru_cache(maxsize=None)
def eudc() -> DriveCycle:
    """EUDC extra-urban cycle: 400 s, about 6.955 km, 120 km/h top, at 1 Hz.

    UNECE Regulation No. 83 (type I test), operation table of the extra-urban cycle
    (operations 1-21: :data:`EUDC_OPERATIONS`); the same cycle as EEC Directive 90/C81/01.
    """
    return modal_cycle('eudc', EUDC_OPERATIONS)


@lru_cache(maxsize=None)
def nedc() -> DriveCycle:
    """New European Driving Cycle: 4 x ECE-15 urban + EUDC, 1180 s (1181 samples at 1 Hz).

    Built from the modal operation tables of UNECE Regulation No. 83 (type I test: part one,
    four elementary urban cycles of 195 s, :data:`ECE15_OPERATIONS`; part two, the extra-urban
    cycle of 400 s, :data:`EUDC_OPERATIONS`), the cycle of EEC Directive 90/C81/01. Each
    operation is a linear ramp; gear changes keep the speed (operation 22 of the urban cycle
    ramps 35 -> 32 km/h, the speeds of its neighbours).

    Distance 11.013 km (4 x 1.0146 km + 6.955 km). Note: traces that drop the urban cycle's
    gear-change plateaus and clutch-disengaged breakpoints (ADVISOR's CYC_ECE, hence
    ``shared/data/cycles/cycle_nedc.csv``, 10.931 km) are 0.75 % shorter; the EUDC parts agree.

    Returns:
        The :class:`DriveCycle` named ``'nedc'``, speeds in m/s, top speed 120 km/h.
    """
    return _chain('nedc', [ECE15_OPERATIONS] * 4 + [EUDC_OPERATIONS])


@lru_cache(maxsize=None)
def japan_10_mode() -> DriveCycle:
    """Japanese 10 mode (one segment): 135 s, 0.664 km, 40 km/h top, at 1 Hz."""
    return modal_cycle('japan_10_mode', JAPAN_10_MODE_OPERATIONS)


@lru_cache(maxsize=None)
def japan_15_mode() -> DriveCycle:
    """Japanese 15 mode (one segment): 231 s, 2.174 km, 70 km/h top, at 1 Hz."""
    return modal_cycle('japan_15_mode', JAPAN_15_MODE_OPERATIONS)


@lru_cache(maxsize=None)
def japan_10_15() -> DriveCycle:
    """Japanese 10-15 mode: 3 x 10 mode + 15 mode, 660 s (661 samples at 1 Hz), 4.165 km.

    The hot-start test cycle of the Japanese type-approval emission and fuel-economy test
    (Safety Regulations for Road Vehicles, Ministry of Transport, now MLIT; in use 1991-2011,
    replaced by JC08), built from the modal operations of the 10 mode
    (:data:`JAPAN_10_MODE_OPERATIONS`: 135 s, 0.664 km, plateaus 20 and 40 km/h) and the 15
    mode (:data:`JAPAN_15_MODE_OPERATIONS`: 231 s, plateaus 40, 50, 60 and 70 km/h). The
    published sequence lasts 660 s (4.16 km, 22.7 km/h mean); the 24 s that the segments do not
    fill (:data:`JAPAN_10_15_LEAD_IN_IDLE_S`) are idle before the first 10 mode, where the usual
    1 Hz traces (e.g. ADVISOR's CYC_1015) have them.

    Returns:
        The :class:`DriveCycle` named ``'japan_10_15'``, speeds in m/s, top speed 70 km/h.
    """
    lead_in = (_op('idle', JAPAN_10_15_LEAD_IN_IDLE_S, 0.0),)
    return _chain('japan_10_15', [lead_in] + [JAPAN_10_MODE_OPERATIONS] * 3
                  + [JAPAN_15_MODE_OPERATIONS])


_BUILDERS = {'nedc': nedc, 'japan_10_15': japan_10_15}

BUILTIN_CYCLES: Final[tuple[str, ...]] = tuple(_BUILDERS)
"""Names of the built-in cycles: ``('nedc', 'japan_10_15')``."""

CYCLE_ALIASES: Final[dict[str, str]] = {
    'nedc': 'nedc',
    'japan_10_15': 'japan_10_15',
    '1015': 'japan_10_15',
    '10_15': 'japan_10_15',
    'jc10_15': 'japan_10_15',
    'japan1015': 'japan_10_15',
    'j10_15': 'japan_10_15',
}
"""Accepted names (after lower-casing and turning ``-``, ``.``, blanks into ``_``) -> cycle."""


def _normalise_name(name: str) -> str:
    return re.sub(r'[\s.\-]+', '_', name.strip().lower())


def builtin_cycle(name: str) -> DriveCycle:
    """A built-in cycle by name, at 1 Hz.

    Args:
        name: ``'nedc'`` or ``'japan_10_15'`` (aliases ``'1015'``, ``'10-15'``, ``'jc10_15'``,
            ...; see :data:`CYCLE_ALIASES`); case and ``-``/``_`` do not matter.

    Raises:
        CycleError: an unknown name; the message lists the built-in names.
    """
    key = _normalise_name(name) if isinstance(name, str) else None
    if key not in CYCLE_ALIASES:
        raise CycleError(f'unknown built-in drive cycle {name!r}; built-in cycles: '
                         f'{", ".join(BUILTIN_CYCLES)} (aliases: {", ".join(CYCLE_ALIASES)})')
    return _BUILDERS[CYCLE_ALIASES[key]]()


def get_cycle(name_or_path: StrPath, dt_s: float | None = 1.0) -> DriveCycle:
    """A built-in cycle by name, or a cycle CSV by path, optionally resampled.

    A ``str`` that is a built-in name or alias selects the built-in cycle (even if a file of
    that name exists); anything else is a path read with :func:`load_cycle_csv`.

    Args:
        name_or_path: a name of :data:`CYCLE_ALIASES` or the path of a CSV file.
        dt_s: time step of the result, s; ``None`` keeps the native samples (1 Hz for the
            built-ins, the file's own times for a CSV).

    Raises:
        CycleError: an unknown name that is not a file (the message lists the built-in names),
            or any error of :func:`load_cycle_csv` / :meth:`DriveCycle.resampled`.
    """
    if isinstance(name_or_path, str) and _normalise_name(name_or_path) in CYCLE_ALIASES:
        cycle = builtin_cycle(name_or_path)
        if dt_s is None or (not isinstance(dt_s, bool) and isinstance(dt_s, (int, float))
                            and float(dt_s) == 1.0):
            return cycle
        return cycle.resampled(dt_s)
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise CycleError(f'drive cycle {name_or_path!r}: give a built-in name '
                         f'({", ".join(BUILTIN_CYCLES)}) or the path of a CSV file')
    if not os.fspath(name_or_path).strip():
        raise CycleError(f'drive cycle {name_or_path!r} is empty; give a built-in name '
                         f'({", ".join(BUILTIN_CYCLES)}) or the path of a CSV file')
    path = Path(name_or_path)
    looks_like_path = (isinstance(name_or_path, os.PathLike) or path.suffix != ''
                       or os.sep in str(name_or_path) or '/' in str(name_or_path))
    if path.exists() or looks_like_path:
        return load_cycle_csv(path, dt_s=dt_s)
    raise CycleError(f'unknown drive cycle {_one_line(repr(name_or_path))}: neither a built-in '
                     f'cycle ({", ".join(BUILTIN_CYCLES)}; aliases: {", ".join(CYCLE_ALIASES)}) '
                     f'nor an existing file; give one of those names or the path of a CSV file')
