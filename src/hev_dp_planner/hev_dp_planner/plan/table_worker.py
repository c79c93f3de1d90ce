"""Stage tables built by a second process while the backward pass runs.

The backward pass needs the distinct tables of a route in a known order (step N-1 first).
Building one table is a few milliseconds of numpy work on ~17 000 controls; the DP update of
a step with 10 SoC points is a fraction of a millisecond of Python. On two cores the two can
run at once: a forked worker builds tables from the *end* of the order (the steps the
backward pass reaches last) while the main process builds from the front as it needs them
and runs the DP in between. They meet in the middle; each table is built once, by
whichever process claims it first (a shared pair of counters under a lock), except a run the
worker claimed and has not sent in time: this process then builds it too, and drops the
worker's copy. The worker runs at the lowest priority (:data:`WORKER_NICE`), so that it takes
only the cycles no other process wants, and a worker that is still building when the pass is
done is killed rather than waited for. With
``build_many`` both claim runs of ``chunk`` consecutive entries (a chunk is built as one
batch, cheaper per table), each at most half of what is left unclaimed, so that the runs get
shorter where the two meet and neither builds what the other has claimed.

The worker sends from a thread of its own: a pipe holds about one table, and a worker that
waited on it while this process is busy elsewhere (numba's load, a chunk of its own, a long
DP step) would build about half the tables it could. The tables queued there are bounded
(:data:`QUEUE_BYTES`). With ``slot_bytes`` the arrays of a table do not go through the pipe
at all: the worker writes them into entry i's slot of a shared anonymous mapping made before
the fork, and this process takes them from there as arrays on that memory, without a copy
(only a small message goes through the pipe); the worker then drops its pages of the slot
(``MADV_DONTNEED``), so that they count in this process's memory only, as a copy did.

Threads do not help here (the table code and the DP hold the GIL most of the time; measured
in session one). The worker is forked, so it starts in milliseconds with the problem already
in memory; it touches nothing but numpy and its pipe, and leaves with ``os._exit`` (no
atexit handlers of the parent, e.g. rclpy's, run in it). Where ``fork`` is unavailable, or
with ``HEV_DP_WORKERS=0``, tables are built in the main process as before.
"""

from __future__ import annotations

import gc
import mmap
import multiprocessing as mp
import os
import threading
import time
from collections import deque
from typing import Any, Callable, Hashable, Sequence

import numpy as np

from hev_dp_planner.solver.dp_core import StageTable

__all__ = ['TableWorker', 'WORKERS_ENV', 'workers_wanted', 'spare_cores', 'slot_bytes']

WORKERS_ENV = 'HEV_DP_WORKERS'

_JOIN_TIMEOUT_S = 10.0


def workers_wanted(when_busy: bool = False) -> int:
    """0 or 1: the background table worker is used on 2 or more cores, unless
    ``HEV_DP_WORKERS=0``; ``HEV_DP_WORKERS=1`` forces it. Without ``when_busy`` only when a
    core beside this process's is free now (:func:`spare_cores`): for tables that cost
    little beside the backward pass (the engine-speed state's), a worker on a machine whose
    other cores are taken only adds work (the fork, tables it gets no core for);
    ``when_busy`` for tables that are most of the solve (the paper's formulation: beside a
    busy core the worker still gives a share of it, synthetic 1800 case 4 1.47-2.04 s
    without against 1.41-1.50 s with it).

    Raises:
        ValueError: the variable is neither 0 nor 1.
    """
    raw = os.environ.get(WORKERS_ENV, '').strip()
    if raw == '':
        if _cores() < 2 or 'fork' not in mp.get_all_start_methods():
            return 0
        if when_busy:
            return 1
        spare = spare_cores()
        return 1 if spare is None or spare >= 1 else 0
    if raw not in ('0', '1'):
        raise ValueError(f'{WORKERS_ENV} = {raw!r}: use 0 (no background table worker) or 1')
    return int(raw)


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _running_tasks() -> int:
    """The tasks running or ready to run now, this process among them (Linux's
    ``/proc/loadavg``, its fourth field).

    Raises:
        OSError, ValueError, IndexError: not readable there.
    """
    with open('/proc/loadavg', encoding='ascii') as f:
        return int(f.read().split()[3].split('/')[0])


def spare_cores() -> int | None:
    """Cores that no task but this process wants now: the cores this process may use less
    the tasks running or ready (the median of three reads 1 ms apart, this process's own
    thread among them); None where that cannot be read (then the worker is used)."""
    counts = []
    try:
        for i in range(3):
            counts.append(_running_tasks())
            if i < 2:
                time.sleep(0.001)
    except (OSError, ValueError, IndexError):
        return None
    return _cores() - sorted(counts)[1]


#: the tables the worker holds built but not yet sent, at most (bytes of their arrays)
QUEUE_BYTES = 96 * 2**20

#: the worker's niceness: it takes the cycles no other process wants (on a busy machine it
#: gets about 1.5 % of a core beside a process of normal priority, so it does not slow the
#: backward pass down; this process then builds what the worker has not sent in time)
WORKER_NICE = 19

#: the least this process waits for a table the worker has claimed before building it
#: itself (see :meth:`TableWorker.get`)
STEAL_AFTER_MIN_S = 0.02


class _InSlot:
    """An array written into an entry's shared slot: its offset there, shape and dtype."""

    __slots__ = ('offset', 'shape', 'dtype')

    def __init__(self, offset: int, shape: tuple[int, ...], dtype: str) -> None:
        self.offset = offset
        self.shape = shape
        self.dtype = dtype

    def __getstate__(self) -> tuple[int, tuple[int, ...], str]:
        return self.offset, self.shape, self.dtype

    def __setstate__(self, state: tuple[int, tuple[int, ...], str]) -> None:
        self.offset, self.shape, self.dtype = state


class _TableInSlot:
    """A :class:`StageTable` whose arrays are :class:`_InSlot`."""

    __slots__ = ('cost', 'dx')

    def __init__(self, cost: Any, dx: Any) -> None:
        self.cost = cost
        self.dx = dx

    def __getstate__(self) -> tuple[Any, Any]:
        return self.cost, self.dx

    def __setstate__(self, state: tuple[Any, Any]) -> None:
        self.cost, self.dx = state


def _align(n: int) -> int:
    return (n + 63) & ~63


def slot_bytes(packed: Any) -> int:
    """The bytes a packed table's arrays take in a shared slot (each 64-byte aligned),
    rounded up to whole pages."""
    def size(obj: Any) -> int:
        if isinstance(obj, np.ndarray):
            return _align(int(obj.nbytes))
        if isinstance(obj, (tuple, list)):
            return sum(size(o) for o in obj)
        if isinstance(obj, StageTable):
            return size(obj.cost) + size(obj.dx)
        return 0
    n = size(packed)
    return -(-n // mmap.PAGESIZE) * mmap.PAGESIZE


def _into_slot(obj: Any, slot: np.ndarray, pos: list[int]) -> Any:
    """``obj`` with its numeric arrays copied into ``slot`` (uint8, from ``pos[0]`` on, as
    long as they fit) and replaced by :class:`_InSlot`."""
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind not in 'biuf' or obj.dtype.hasobject:
            return obj
        off = _align(pos[0])
        if off + obj.nbytes > slot.size:
            return obj
        np.ndarray(obj.shape, obj.dtype, buffer=slot, offset=off)[...] = obj
        pos[0] = off + obj.nbytes
        return _InSlot(off, tuple(obj.shape), obj.dtype.str)
    if isinstance(obj, tuple):
        return tuple(_into_slot(o, slot, pos) for o in obj)
    if isinstance(obj, list):
        return [_into_slot(o, slot, pos) for o in obj]
    if isinstance(obj, StageTable):
        return _TableInSlot(_into_slot(obj.cost, slot, pos), _into_slot(obj.dx, slot, pos))
    return obj


def _from_slot(obj: Any, shared: np.ndarray, base: int) -> Any:
    """:func:`_into_slot` undone: arrays on the shared memory itself (no copy)."""
    if isinstance(obj, _InSlot):
        return np.ndarray(obj.shape, np.dtype(obj.dtype), buffer=shared,
                          offset=base + obj.offset)
    if isinstance(obj, tuple):
        return tuple(_from_slot(o, shared, base) for o in obj)
    if isinstance(obj, list):
        return [_from_slot(o, shared, base) for o in obj]
    if isinstance(obj, _TableInSlot):
        return StageTable._trusted(_from_slot(obj.cost, shared, base),
                                   _from_slot(obj.dx, shared, base))
    return obj


def _nbytes(obj: Any) -> int:
    """The bytes of the numpy arrays in ``obj`` (a table, or the tuple a pack makes)."""
    if isinstance(obj, np.ndarray):
        return int(obj.nbytes)
    if isinstance(obj, (tuple, list)):
        return sum(_nbytes(o) for o in obj)
    if isinstance(obj, StageTable):
        return int(obj.cost.nbytes + obj.dx.nbytes)
    return 0


class _Sender:
    """The worker's sending thread: :meth:`put` queues a message (waiting while more than
    ``limit`` bytes are queued), the thread sends them in order; :meth:`close` sends what is
    left and waits for the thread."""

    def __init__(self, conn: Any, limit: int = QUEUE_BYTES) -> None:
        self._conn = conn
        self._limit = limit
        self._q: deque[tuple[Any, int]] = deque()
        self._bytes = 0
        self._cv = threading.Condition()
        self._closing = False
        self._failed: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name='hev-dp-tables-send',
                                        daemon=True)
        self._thread.start()

    def put(self, item: Any, nbytes: int) -> None:
        with self._cv:
            while (self._bytes > 0 and self._bytes + nbytes > self._limit
                   and self._failed is None):
                self._cv.wait()
            if self._failed is not None:
                raise self._failed
            self._q.append((item, nbytes))
            self._bytes += nbytes
            self._cv.notify_all()

    def _run(self) -> None:
        try:
            while True:
                with self._cv:
                    while not self._q and not self._closing:
                        self._cv.wait()
                    if not self._q:
                        return
                    item, nbytes = self._q[0]
                self._conn.send(item)
                with self._cv:
                    self._q.popleft()
                    self._bytes -= nbytes
                    self._cv.notify_all()
        except BaseException as exc:  # noqa: BLE001 - the parent has gone: stop building
            with self._cv:
                self._failed = exc
                self._q.clear()
                self._cv.notify_all()

    def close(self) -> None:
        with self._cv:
            self._closing = True
            self._cv.notify_all()
        self._thread.join()


def _run_length(chunk: int, left: int) -> int:
    """How many entries a claim takes: ``chunk``, at most half of the ``left`` unclaimed
    (rounded up), at least one."""
    return max(1, min(int(chunk), (left + 1) // 2))


def _work(build: Callable[[int], StageTable], order: list[tuple[Hashable, int]],
          ends: Any, conn: Any, pack: Callable[[Any], Any] | None = None,
          start: Callable[[], None] | None = None,
          sent: Callable[[int], None] | None = None,
          build_many: Callable[[list[int]], Sequence[Any]] | None = None,
          chunk: int = 1, shared: tuple[mmap.mmap, np.ndarray, int] | None = None,
          nice: int = WORKER_NICE) -> None:
    """Worker: claim the last unclaimed entry of ``order`` (a run of them with
    ``build_many``), build it, queue it for the sending thread (its arrays written into its
    shared slot first); repeat."""
    sender = _Sender(conn)
    try:
        if nice:
            try:
                os.nice(nice)
            except OSError:     # (not allowed here: it runs at this process's priority)
                pass
        if start is not None:
            start()
        while True:
            with ends.get_lock():
                hi = ends[1]
                if hi < ends[0]:
                    break
                n = _run_length(chunk, hi - ends[0] + 1) if build_many is not None else 1
                lo = hi - n + 1
                ends[1] = lo - 1
            steps = [order[i][1] for i in range(lo, hi + 1)]
            try:
                tables = (list(build_many(steps)) if build_many is not None
                          else [build(steps[0])])
            except Exception as exc:  # noqa: BLE001 - the parent rebuilds them and raises
                for i in range(lo, hi + 1):
                    sender.put((i, None, f'{type(exc).__name__}: {exc}'), 0)
                continue
            for i in range(lo, hi + 1):
                item = tables[i - lo] if pack is None else pack(tables[i - lo])
                tables[i - lo] = None
                if shared is not None:
                    mm, arr, size = shared
                    item = _into_slot(item, arr[i * size:(i + 1) * size], [0])
                    mm.madvise(mmap.MADV_DONTNEED, i * size, size)
                sender.put((i, item, ''), _nbytes(item))
                del item
                if sent is not None:
                    sent(order[i][1])
            del tables
    finally:
        try:
            sender.put(None, 0)
            sender.close()
        finally:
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
    ``sent(step)`` after it has queued the table of ``step`` for sending: there the worker
    can let go of what it holds and will not need (memoised tables; its memory is counted
    beside this process's). :meth:`forget` drops a table this process has from elsewhere.

    ``build_many(steps)`` (optional) builds the tables of several steps at once, in their
    order (for both processes); each process then claims runs of up to ``chunk`` entries
    (see the module's docstring). ``build`` stays the fallback for a run that failed.
    ``slot_bytes`` (optional, :func:`slot_bytes` of a packed table): the size of each
    entry's slot of shared memory; arrays that do not fit go through the pipe. ``nice``: the
    worker's niceness (default :data:`WORKER_NICE`, the lowest priority: it uses a core no
    other process wants, and this process builds the tables the worker claimed but has not
    sent in time; 0: this process's priority).
    """

    def __init__(self, build: Callable[[int], StageTable],
                 order: list[tuple[Hashable, int]],
                 pack: Callable[[Any], Any] | None = None,
                 unpack: Callable[[Any], Any] | None = None,
                 start: Callable[[], None] | None = None,
                 sent: Callable[[int], None] | None = None,
                 build_many: Callable[[list[int]], Sequence[Any]] | None = None,
                 chunk: int = 1, slot_bytes: int = 0, nice: int = WORKER_NICE) -> None:
        self._build = build
        self._build_many = build_many
        self._chunk = max(1, int(chunk))
        self._unpack = unpack
        self._order = order
        self._index = {key: i for i, (key, _) in enumerate(order)}
        self._tables: dict[int, StageTable] = {}
        self._done: set[int] = set()      # built here or had from elsewhere
        #: tables of ``order`` built here through :meth:`get`, received from the worker
        #: and used, and had from elsewhere (:meth:`forget`)
        self.built_here = 0
        self.built_by_worker = 0
        self.from_elsewhere = 0
        #: tables of the worker's claims this process built because they had not come in
        #: time (a busy machine; the worker's copies are dropped)
        self.built_for_worker = 0
        self._per_table_s: float | None = None    # this process's build time per table
        self._last_received = time.perf_counter()  # when the worker last sent a table
        ctx = mp.get_context('fork')
        self._ends = ctx.Array('l', [0, len(order) - 1])
        shared: tuple[mmap.mmap, np.ndarray, int] | None = None
        self._slot = -(-int(slot_bytes) // mmap.PAGESIZE) * mmap.PAGESIZE
        self._shared: np.ndarray | None = None
        if self._slot > 0 and order:
            mm = mmap.mmap(-1, self._slot * len(order))    # MAP_SHARED, kept by its views
            self._shared = np.frombuffer(mm, dtype=np.uint8)
            shared = (mm, self._shared, self._slot)
        self._recv, send = ctx.Pipe(duplex=False)
        # the worker's memory starts as a copy of this process's: the objects there are
        # frozen for the garbage collector (a collection in either process would otherwise
        # write to every object's header and copy its page), instead of collected first
        # (gc.collect() cost this process 0.04-0.07 s of its backward pass)
        gc.freeze()
        self._frozen = True
        _trim_heap()
        self._proc = ctx.Process(target=_work,
                                 args=(build, order, self._ends, send, pack, start, sent,
                                       build_many, self._chunk, shared, int(nice)),
                                 name='hev-dp-tables', daemon=True)
        try:
            self._proc.start()
        except BaseException:
            gc.unfreeze()
            self._frozen = False
            raise
        finally:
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
        run: list[int] = []
        with self._ends.get_lock():
            back = self._ends[1]
            mine = i <= back
            if mine:
                front = max(self._ends[0], i + 1)
                if self._build_many is not None:
                    # a run from i on: the unclaimed entries after it, within half of
                    # what is left
                    n = _run_length(self._chunk, back - i + 1)
                    run = [i] + list(range(front, min(back, i + n - 1) + 1))
                    front = max(front, run[-1] + 1)
                self._ends[0] = front
        if run and self._build_many is not None:
            self.built_here += self._build_run(run)
            table = self._tables.get(i)
            if table is not None:
                return table
        if mine:
            table = self._build(self._order[i][1])
            self.built_here += 1
            self._tables[i] = table
            self._done.add(i)
            return table
        # the worker's: wait for it while the worker keeps sending (something within about
        # twice what this process takes for a run of ``chunk``: it sends a run when it has
        # built all of it), else build here what it claimed from i on (it runs at the lowest
        # priority: on a busy machine it may get no core for a long time)
        deadline = self._last_received + self._steal_after_s()
        while i not in self._tables and not self._worker_done:
            # (what the worker has sent already is taken first)
            if self._recv.poll(max(deadline - time.perf_counter(), 0.0)):
                self._receive()
                deadline = self._last_received + self._steal_after_s()
                continue
            if self._build_many is not None:
                run = [j for j in range(i, min(i + self._chunk, len(self._order)))
                       if j not in self._done and j not in self._tables]
                self.built_for_worker += self._build_run(run)
            break
        table = self._tables.get(i)
        if table is None:       # the worker failed on it, died or is late: built here (a bad
            # entry raises)
            table = self._build(self._order[i][1])
            self.built_here += 1
            self._tables[i] = table
        return table

    def _build_run(self, run: list[int]) -> int:
        """Build the entries ``run`` here as one batch (timed); how many were built (none
        when the batch raised: the caller builds its entry alone, where it raises)."""
        assert self._build_many is not None
        t0 = time.perf_counter()
        try:
            tables = list(self._build_many([self._order[j][1] for j in run]))
        except Exception:  # noqa: BLE001 - built one by one by the caller, where it raises
            return 0
        for j, t in zip(run, tables):
            self._tables[j] = t
            self._done.add(j)
        if tables:
            per = (time.perf_counter() - t0) / len(tables)
            self._per_table_s = per if self._per_table_s is None else min(
                self._per_table_s, per)
        return len(tables)

    def _steal_after_s(self) -> float:
        """How long to wait for a table the worker claimed: twice what a run of ``chunk``
        tables takes here (the worker sends a run when it has built all of it), at least
        :data:`STEAL_AFTER_MIN_S`; 0.1 s before this process has built any."""
        if self._per_table_s is None:
            return 0.1
        return max(STEAL_AFTER_MIN_S, 2.0 * self._per_table_s * self._chunk)

    def forget(self, key: Hashable) -> None:
        """Drop the table of ``key`` (this process has it from elsewhere), now or when it
        comes from the worker."""
        self._drain()
        i = self._index.get(key)
        if i is not None and i not in self._done:
            with self._ends.get_lock():   # claimed, so that the worker does not build it
                if i <= self._ends[1]:
                    self._ends[0] = max(self._ends[0], i + 1)
            if self._tables.pop(i, None) is None:     # (not one received from the worker)
                self.from_elsewhere += 1
            self._done.add(i)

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
        self._last_received = time.perf_counter()
        if table is not None:
            if i not in self._done:     # (else built here meanwhile: dropped)
                self.built_by_worker += 1
                if self._shared is not None:
                    table = _from_slot(table, self._shared, i * self._slot)
                self._tables[i] = table if self._unpack is None else self._unpack(table)
        return True

    def close(self) -> None:
        """Take what the worker has sent and end it: when it has sent its end, join it
        (bounded); when it is still building (tables this process built for it on a busy
        machine, or an early close), kill it without waiting: at the lowest priority beside
        busy cores it may get no slice, even to exit, for a few tenths of a second."""
        while not self._worker_done and self._recv.poll(0.0):
            self._receive()
        if self._worker_done:
            self._proc.join(_JOIN_TIMEOUT_S)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(_JOIN_TIMEOUT_S)
        else:
            self._proc.kill()       # (reaped by multiprocessing later)
        self._recv.close()
        if self._frozen:
            gc.unfreeze()
            self._frozen = False
