"""Long routes without repetition, for benchmarks and studies: seeded and pure.

:func:`synthetic_route` cuts source cycles (NEDC, UDDS, HWFET, ...) into trips between
stops, then concatenates trips drawn at random, each with its speed scaled by a random
factor and followed by a stop of random length, until the route has ``n_steps`` steps. The
same sources, length and seed give the same route; the scaling makes almost every pair of
consecutive speeds distinct, which is what makes a route expensive for the DP (legislative
cycles repeat themselves: NEDC's 1180 steps have 179 distinct speed pairs).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hev_sim_node.model.cycles import DriveCycle

from hev_dp_planner.errors import GridError

__all__ = ['trips_of', 'synthetic_route']


def trips_of(cycle: DriveCycle) -> list[np.ndarray]:
    """The trips of a cycle: each run of samples from the last sample at rest before the
    vehicle moves to the first sample at rest after it (both ends at 0)."""
    v = np.asarray(cycle.speed_m_s, dtype=float)
    moving = v > 0.0
    trips = []
    k, n = 0, v.size
    while k < n:
        if not moving[k]:
            k += 1
            continue
        start = max(k - 1, 0)
        end = k
        while end < n and moving[end]:
            end += 1
        stop = min(end, n - 1)
        trip = v[start:stop + 1].copy()
        trip[0] = 0.0
        trip[-1] = 0.0
        if trip.size >= 3:
            trips.append(trip)
        k = end
    return trips


def synthetic_route(sources: Sequence[DriveCycle], n_steps: int, seed: int,
                    speed_scale: tuple[float, float] = (0.85, 1.1),
                    stop_s: tuple[int, int] = (2, 40), dt_s: float = 1.0,
                    name: str | None = None) -> DriveCycle:
    """A route of ``n_steps`` steps of ``dt_s`` from random trips of ``sources``.

    Args:
        sources: cycles sampled at ``dt_s`` (their trips are the material).
        n_steps: steps of the route (``n_steps + 1`` samples), >= 1.
        seed: the random generator's seed (``numpy.random.default_rng``).
        speed_scale: range of the factor each trip's speeds are multiplied by.
        stop_s: range (inclusive) of the stop after each trip, in steps.
        dt_s: the sample step.
        name: the route's name (default ``synthetic-<n_steps>-<seed>``).

    Raises:
        GridError: a bad argument (named), or sources without any trip.
    """
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise GridError('n_steps', n_steps, 'must be an integer >= 1')
    lo, hi = float(speed_scale[0]), float(speed_scale[1])
    if not (0.0 < lo <= hi and np.isfinite(hi)):
        raise GridError('speed_scale', speed_scale, 'must be (lo, hi) with 0 < lo <= hi')
    s_lo, s_hi = int(stop_s[0]), int(stop_s[1])
    if not 0 <= s_lo <= s_hi:
        raise GridError('stop_s', stop_s, 'must be (lo, hi) with 0 <= lo <= hi')
    trips: list[np.ndarray] = []
    for c in sources:
        dt = np.diff(c.time_s)
        if dt.size and not np.allclose(dt, dt_s, rtol=0.0, atol=1e-9):
            raise GridError('sources', c.name, f'must be sampled at dt_s = {dt_s} s')
        trips.extend(trips_of(c))
    if not trips:
        raise GridError('sources', [c.name for c in sources], 'hold no trip (no movement)')
    rng = np.random.default_rng(seed)
    parts: list[np.ndarray] = [np.zeros(1)]
    total = 1
    while total < n_steps + 1:
        trip = trips[int(rng.integers(len(trips)))]
        part = trip[1:] * rng.uniform(lo, hi)            # the trip starts where we stand
        part[-1] = 0.0
        stop = np.zeros(int(rng.integers(s_lo, s_hi + 1)))
        parts.extend((part, stop))
        total += part.size + stop.size
    v = np.concatenate(parts)[:n_steps + 1]
    t = np.arange(n_steps + 1, dtype=float) * dt_s
    return DriveCycle(name or f'synthetic-{n_steps}-{seed}', t, v)
