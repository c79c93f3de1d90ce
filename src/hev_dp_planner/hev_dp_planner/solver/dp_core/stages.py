"""Stage sources: sequences, lazy providers and the prefetch thread.

Part of :mod:`hev_dp_planner.solver.dp_core`, whose docstring explains the method.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterator, Sequence

import numpy as np

from hev_dp_planner.errors import TableError
from .inputs import StageProvider, Stages, StageTable
from .prepare import _coerce_table, _Prep


def _stage_source(stages: Stages) -> tuple[int, Callable[[int], StageTable]]:
    if isinstance(stages, Sequence):
        seq = stages
        return len(seq), lambda k: _coerce_table(seq[k], k)
    if isinstance(stages, StageProvider):
        prov = stages
        n = prov.n_steps
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise TableError('stages', f'n_steps = {n!r}: must be a non-negative integer')
        return int(n), lambda k: _coerce_table(prov.stage(k), k)
    raise TableError(
        'stages', f'got {type(stages).__name__}; expected a sequence of StageTable or an '
        'object with n_steps and stage(k)')


class _Prefetcher:
    """Runs ``make(k)`` for ``k = N-1..0`` in one background thread, one step ahead."""

    def __init__(self, n: int, make: Callable[[int], _Prep], depth: int = 2) -> None:
        self._q: queue.Queue[tuple[int, _Prep | None, BaseException | None]] = queue.Queue(depth)
        self._stop = threading.Event()
        self._n = n
        self._make = make
        self._thread = threading.Thread(target=self._run, name='dp-stage-prefetch', daemon=True)
        self._thread.start()

    def _put(self, item: tuple[int, _Prep | None, BaseException | None]) -> bool:
        while not self._stop.is_set():
            try:
                self._q.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def _run(self) -> None:
        for k in range(self._n - 1, -1, -1):
            if self._stop.is_set():
                return
            try:
                item: tuple[int, _Prep | None, BaseException | None] = (k, self._make(k), None)
            except BaseException as exc:  # forwarded to the consumer
                self._put((k, None, exc))
                return
            if not self._put(item):
                return

    def __iter__(self) -> Iterator[_Prep]:
        for _ in range(self._n):
            _, prep, exc = self._q.get()
            if exc is not None:
                raise exc
            if prep is None:  # pragma: no cover - internal invariant
                raise RuntimeError('prefetch thread returned no table')
            yield prep

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
