"""Stage tables built by a second process while the backward pass runs.

The backward pass needs the distinct tables of a route in a known order (step N-1 first).
Building one table is a few milliseconds of numpy work on ~17 000 controls; the DP update of
a step with 10 SoC points is a fraction of a millisecond of Python. On two cores the two can
run at once: a forked worker builds tables from the *end* of the order (the steps the
backward pass reaches last) while the main process builds from the front as it needs them
and runs the DP in between. They meet in the middle; each table is built exactly once, by
whichever process claims it first (a shared pair of counters under a lock).

Threads do not help here (the table code and the DP hold the GIL most of the time; measured
in session one). The worker is forked, so it starts in milliseconds with the problem already
in memory; it touches nothing but numpy and its pipe, and leaves with ``os._exit`` (no
atexit handlers of the parent, e.g. rclpy's, run in it). Where ``fork`` is unavailable, or
with ``HEV_DP_WORKERS=0``, tables are built in the main process as before.
"""

from __future__ import annotations

import gc
import multiprocessing as mp
import os
from typing import Any, Callable, Hashable

from hev_dp_planner.solver.dp_core import StageTable

__all__ = ['TableWorker', 'WORKERS_ENV', 'workers_wanted']

WORKERS_ENV = 'HEV_DP_WORKERS'

_JOIN_TIMEOUT_S = 10.0


def workers_wanted() -> int:
    """0 or 1: the background table worker is used on machines with 2 or more cores, unless
    ``HEV_DP_WORKERS=0``; ``HEV_DP_WORKERS=1`` forces it.

    Raises:
        ValueError: the variable is neither 0 nor 1.
    """
    raw = os.environ.get(WORKERS_ENV, '').strip()
    if raw == '':
        return 1 if (os.cpu_count() or 1) >= 2 and 'fork' in mp.get_all_start_methods() else 0
    if raw not in ('0', '1'):
        raise ValueError(f'{WORKERS_ENV} = {raw!r}: use 0 (no background table worker) or 1')
    return int(raw)


def _work(build: Callable[[int], StageTable], order: list[tuple[Hashable, int]],
          ends: Any, conn: Any, pack: Callable[[Any], Any] | None = None,
          start: Callable[[], None] | None = None,
          sent: Callable[[int], None] | None = None) -> None:
    """Worker: claim the last unclaimed entry of ``order``, build it, send it; repeat."""
    try:
        if start is not None:
            start()
        while True:
            with ends.get_lock():
                i = ends[1]
                if i < ends[0]:
                    break
                ends[1] = i - 1
            try:
                table = build(order[i][1])
            except Exception as exc:  # noqa: BLE001 - the parent rebuilds it and raises
                conn.send((i, None, f'{type(exc).__name__}: {exc}'))
                continue
            conn.send((i, table if pack is None else pack(table), ''))
            del table
            if sent is not None:
                sent(order[i][1])
    finally:
        conn.send(None)
        conn.close()


def _trim_heap() -> None:
    """Give the C heap's free pages back to the system (glibc's ``malloc_trim``; nothing
    elsewhere), so that the forked worker does not start with them in its memory."""
    try:
        import ctypes
        ctypes.CDLL(None).malloc_trim(0)
    except (OSError, AttributeError):   # not glibc
        pass


class TableWorker:
    """Tables of ``order`` (key, representative step) built by this process and a worker.

    Args:
        build: builds the table of a step (``HevDpProblem.stage``); must be deterministic.
        order: distinct keys with a step each, in the order the backward pass needs them.

    Use :meth:`get` in that order; :meth:`close` (or the context manager) ends the worker.
    ``pack`` (run in the worker) and ``unpack`` (here) turn a table into what goes through
    the pipe and back, e.g. to leave out arrays both processes already share (a compact
    modal stage's control classes). ``start()`` runs in the worker before it builds and
    ``sent(step)`` after it has sent the table of ``step``: there the worker can let go of
    what it holds and will not need (memoised tables; its memory is counted beside this
    process's). :meth:`forget` drops a table this process has from elsewhere.
    """

    def __init__(self, build: Callable[[int], StageTable],
                 order: list[tuple[Hashable, int]],
                 pack: Callable[[Any], Any] | None = None,
                 unpack: Callable[[Any], Any] | None = None,
                 start: Callable[[], None] | None = None,
                 sent: Callable[[int], None] | None = None) -> None:
        self._build = build
        self._unpack = unpack
        self._order = order
        self._index = {key: i for i, (key, _) in enumerate(order)}
        self._tables: dict[int, StageTable] = {}
        self._done: set[int] = set()      # built here or had from elsewhere
        #: tables of ``order`` built here through :meth:`get`, received from the worker, and
        #: had from elsewhere (:meth:`forget`)
        self.built_here = 0
        self.built_by_worker = 0
        self.from_elsewhere = 0
        ctx = mp.get_context('fork')
        self._ends = ctx.Array('l', [0, len(order) - 1])
        self._recv, send = ctx.Pipe(duplex=False)
        gc.collect()
        _trim_heap()            # the worker's memory starts as a copy of this process's
        self._proc = ctx.Process(target=_work,
                                 args=(build, order, self._ends, send, pack, start, sent),
                                 name='hev-dp-tables', daemon=True)
        self._proc.start()
        send.close()
        self._worker_done = False

    def __enter__(self) -> TableWorker:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def get(self, key: Hashable) -> StageTable:
        """The table of ``key``: already received, built here now, or waited for."""
        i = self._index[key]
        self._drain()
        table = self._tables.get(i)
        if table is not None:
            return table
        with self._ends.get_lock():
            mine = i <= self._ends[1]
            if mine:
                self._ends[0] = max(self._ends[0], i + 1)
        if mine:
            table = self._build(self._order[i][1])
            self.built_here += 1
            self._tables[i] = table
            self._done.add(i)
            return table
        while i not in self._tables:
            if not self._receive():
                break
        table = self._tables.get(i)
        if table is None:       # the worker failed on it or died: build it here (and raise)
            table = self._build(self._order[i][1])
            self.built_here += 1
            self._tables[i] = table
        return table

    def forget(self, key: Hashable) -> None:
        """Drop the table of ``key`` (this process has it from elsewhere), now or when it
        comes from the worker."""
        self._drain()
        i = self._index.get(key)
        if i is not None and i not in self._done:
            with self._ends.get_lock():   # claimed, so that the worker does not build it
                if i <= self._ends[1]:
                    self._ends[0] = max(self._ends[0], i + 1)
            self._tables.pop(i, None)
            self._done.add(i)
            self.from_elsewhere += 1

    def _drain(self) -> None:
        """Take what the worker has sent (its pipe must not fill up: it would block there)."""
        while not self._worker_done and self._recv.poll(0):
            self._receive()

    def _receive(self) -> bool:
        """Take one message from the worker; False once it has finished."""
        if self._worker_done:
            return False
        try:
            item = self._recv.recv()
        except EOFError:
            item = None
        if item is None:
            self._worker_done = True
            return False
        i, table, _error = item
        if table is not None:
            self.built_by_worker += 1
            if i not in self._done:
                self._tables[i] = table if self._unpack is None else self._unpack(table)
        return True

    def close(self) -> None:
        """Stop claiming, collect what the worker sent, and end it (bounded waits)."""
        with self._ends.get_lock():
            self._ends[0] = len(self._order)
        while self._receive():
            pass
        self._proc.join(_JOIN_TIMEOUT_S)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(_JOIN_TIMEOUT_S)
        self._recv.close()
