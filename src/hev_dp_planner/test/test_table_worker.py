"""The forked table worker: same tables and the same plan as building them in one process."""

from __future__ import annotations

import numpy as np
import pytest

from hev_sim_node.model.cycles import get_cycle
from hev_sim_node.model.params import load_vehicle_params

from hev_dp_planner.solver.dp_core import StageTable
from hev_dp_planner.errors import TableError
from hev_dp_planner.plan.planning import plan_route
from hev_dp_planner.plan.table_worker import (WORKERS_ENV, TableWorker, slot_bytes,
                                              workers_wanted)


def test_plan_with_worker_equals_plan_without():
    params, cycle = load_vehicle_params(), get_cycle('japan_10_15')
    a = plan_route(params, cycle, 2, workers=1)
    b = plan_route(params, cycle, 2, workers=0)
    w = a._stages.worker
    assert w is not None and b._stages.worker is None
    # every table came from one of the processes (the worker, at the lowest priority,
    # builds none on a busy machine: this process then builds what it claimed), and this
    # process keeps one table per distinct key
    n_order = len(w._order)
    assert 0 < n_order <= len({a.problem._key(k) for k in range(a.n_steps)})
    assert (w.built_here + w.built_by_worker + w.from_elsewhere + w.built_for_worker
            >= n_order)
    assert w.built_here + w.from_elsewhere <= n_order
    keys = {a.problem._key(k) for k in range(a.n_steps)}
    assert len({id(a._stages.stage(k)) for k in range(a.n_steps)}) == len(keys)
    assert all(a.problem._tables[key] is a._stages.stage(k)
               for k in range(a.n_steps) for key in [a.problem._key(k)])
    np.testing.assert_array_equal(a.solution.value, b.solution.value)
    np.testing.assert_array_equal(a.solution.policy, b.solution.policy)
    assert a.total_cost_g == b.total_cost_g
    np.testing.assert_array_equal(a.soc, b.soc)
    assert a.lookup(100, 0.57) == b.lookup(100, 0.57)


def _build(k: int) -> StageTable:
    if k == 3:
        return StageTable(cost=np.array([np.nan]), dx=np.array([0.0]))   # raises TableError
    return StageTable(cost=np.array([float(k), k + 0.5]), dx=np.array([0.0, -0.01]))


def test_every_key_once_in_need_order_and_errors_reach_the_caller():
    order = [((k, k), k) for k in range(40)]
    with TableWorker(_build, order) as worker:
        got = []
        for key, k in order:
            if k == 3:
                with pytest.raises(TableError, match='nan'):
                    worker.get(key)
                continue
            got.append(float(worker.get(key).cost[0]))
    assert got == [float(k) for k in range(40) if k != 3]
    assert worker.built_here + worker.built_by_worker >= 39


def test_worker_hooks_run_in_the_worker_and_forget_claims():
    """``start`` runs once in the worker, ``sent`` after each table it sends; a key this
    process has from elsewhere (:meth:`TableWorker.forget`) is claimed, not built there."""
    import multiprocessing as mp
    import os
    # (no lock: close() kills a worker still running, which may hold it)
    calls = mp.get_context('fork').Array('l', [0, 0, 0], lock=False)
    parent = os.getpid()

    def start() -> None:
        calls[0] += 1
        calls[2] = int(os.getpid() != parent)

    def sent(k: int) -> None:
        calls[1] += 1

    order = [((k, k), k) for k in range(30) if k != 3]
    import time
    with TableWorker(_build, order, start=start, sent=sent, nice=0) as worker:
        t_end = time.monotonic() + 20.0
        while calls[0] == 0 and time.monotonic() < t_end:
            time.sleep(0.005)                   # until the worker has started
        worker.forget(order[0][0])
        got = [float(worker.get(key).cost[0]) for key, _ in order[1:]]
    assert got == [float(k) for _, k in order[1:]]
    assert calls[0] == 1 and calls[2] == 1
    assert calls[1] >= worker.built_by_worker       # (a table built here meanwhile: dropped)
    # (0 when the worker, racing ahead, had sent the forgotten key already: dropped here)
    assert worker.from_elsewhere in (0, 1)
    assert worker.built_here + worker.built_by_worker + worker.from_elsewhere == len(order)


def _build_many(steps: list[int]) -> list[StageTable]:
    return [_build(k) for k in steps]


def test_runs_build_every_key_once_and_errors_reach_the_caller():
    """With ``build_many`` both processes claim runs; no key is built twice, and a run that
    fails is built one by one where its bad key raises."""
    import time
    order = [((k, k), k) for k in range(200)]
    with TableWorker(_build, order, build_many=_build_many, chunk=16, nice=0) as worker:
        got = [float(worker.get(order[0][0]).cost[0])]
        t_end = time.monotonic() + 20.0       # (until the worker has sent its first run)
        while not worker._recv.poll(0.01) and time.monotonic() < t_end:
            pass
        for key, k in order[1:]:
            if k == 3:
                with pytest.raises(TableError, match='nan'):
                    worker.get(key)
                continue
            got.append(float(worker.get(key).cost[0]))
    assert got == [float(k) for k in range(200) if k != 3]
    assert worker.built_here > 0 and worker.built_by_worker > 0
    # (on a busy machine this process may build runs the worker claimed, once each here)
    assert (worker.built_here + worker.built_for_worker + worker.built_by_worker
            == len(order) - 1)


def _big(k: int) -> StageTable:
    return StageTable(cost=np.full(20_000, float(k)), dx=np.zeros(20_000))


def test_worker_keeps_building_while_this_process_is_busy():
    """A pipe holds about one table: the worker sends from a thread of its own, so that it
    builds on while this process does not read (numba's load, a DP step)."""
    import time
    order = [((k, k), k) for k in range(120)]            # 120 tables of 320 kB
    with TableWorker(_big, order, build_many=lambda ks: [_big(k) for k in ks],
                     chunk=8, nice=0) as worker:
        assert float(worker.get(order[0][0]).cost[0]) == 0.0
        t_end = time.monotonic() + 20.0
        while worker._ends[1] >= worker._ends[0] and time.monotonic() < t_end:
            time.sleep(0.01)              # not reading the pipe
        assert worker._ends[1] < worker._ends[0]      # every entry claimed meanwhile
        got = [float(worker.get(key).cost[0]) for key, _ in order]
    assert got == [float(k) for k in range(120)]
    assert worker.built_by_worker > 100


def _packed(k: int) -> tuple:
    n = 3000 if k % 7 else 5000          # every 7th too big for its slot: through the pipe
    return ('packed', np.arange(n, dtype=float) + k, np.full((3, 4), k, dtype=np.int64),
            bool(k % 2), {'k': k}, StageTable(np.full(5, float(k)), np.zeros(5)))


def test_shared_slots_carry_the_arrays():
    """With ``slot_bytes`` the worker's arrays come back equal, as arrays on the shared
    memory (no copy); what does not fit its slot goes through the pipe."""
    import time
    order = [((k, k), k) for k in range(60)]
    size = slot_bytes(_packed(1))
    assert size % 4096 == 0 and size >= 3000 * 8 + 12 * 8 + 2 * 5 * 8
    with TableWorker(_packed, order, build_many=lambda ks: [_packed(k) for k in ks],
                     chunk=4, slot_bytes=size, nice=0) as worker:
        first = worker.get(order[0][0])
        t_end = time.monotonic() + 20.0
        while worker._ends[1] >= worker._ends[0] and time.monotonic() < t_end:
            time.sleep(0.01)
        got = [worker.get(key) for key, _ in order]
    assert got[0] is first
    shared = 0
    for k, g in enumerate(got):
        want = _packed(k)
        assert g[0] == 'packed' and g[3] == want[3] and g[4] == want[4]
        np.testing.assert_array_equal(g[1], want[1])
        np.testing.assert_array_equal(g[2], want[2])
        assert g[2].dtype == np.int64
        assert isinstance(g[5], StageTable)
        np.testing.assert_array_equal(g[5].cost, want[5].cost)
        if k >= worker.built_here and k % 7:   # the worker's, in its slot
            shared += 1
            assert not g[1].flags.owndata and g[1].base is not None
            assert g[1].flags.writeable and g[1].flags.c_contiguous
    assert worker.built_by_worker > 0 and shared > 0


def test_workers_env(monkeypatch):
    monkeypatch.setenv(WORKERS_ENV, '0')
    assert workers_wanted() == 0
    monkeypatch.setenv(WORKERS_ENV, '1')
    assert workers_wanted() == 1
    monkeypatch.setenv(WORKERS_ENV, 'many')
    with pytest.raises(ValueError, match="HEV_DP_WORKERS = 'many': use 0"):
        workers_wanted()


def test_the_worker_is_used_when_a_core_is_free(monkeypatch):
    """Without HEV_DP_WORKERS the worker is used when the tasks running or ready leave a
    core beside this process's free (the median of three reads), and where that cannot be
    read; the real count is a positive number on Linux."""
    from hev_dp_planner.plan import table_worker as tw
    monkeypatch.delenv(WORKERS_ENV, raising=False)
    monkeypatch.setattr(tw, '_cores', lambda: 2)
    for counts, want in (([1, 1, 1], 1), ([2, 2, 2], 0), ([1, 3, 2], 0), ([1, 1, 5], 1),
                         ([3, 3, 3], 0)):
        it = iter(counts)
        monkeypatch.setattr(tw, '_running_tasks', lambda: next(it))
        assert workers_wanted() == want, counts

    def unreadable() -> int:
        raise OSError('no /proc/loadavg')
    monkeypatch.setattr(tw, '_running_tasks', unreadable)
    assert tw.spare_cores() is None and workers_wanted() == 1
    it = iter([3, 3, 3])
    monkeypatch.setattr(tw, '_running_tasks', lambda: next(it))
    assert workers_wanted(when_busy=True) == 1          # (not even asked)
    monkeypatch.setattr(tw, '_cores', lambda: 1)
    assert workers_wanted() == 0
    monkeypatch.undo()
    import os
    if os.path.exists('/proc/loadavg'):
        assert tw._running_tasks() >= 1


def test_objects_are_frozen_for_the_collector_while_the_worker_runs():
    """The fork shares this process's pages with the worker: while it runs, the objects are
    frozen for the garbage collector (no collection writes to them), and released after."""
    import gc
    before = gc.get_freeze_count()
    keep = [[i] for i in range(1000)]          # objects the collector tracks
    order = [((k, k), k) for k in range(12) if k != 3]
    with TableWorker(_build, order) as worker:
        assert gc.get_freeze_count() >= before + len(keep)
        assert [float(worker.get(key).cost[0]) for key, _ in order] == \
            [float(k) for _, k in order]
    assert gc.get_freeze_count() == before
    assert len(keep) == 1000


def test_a_worker_that_gets_no_core_does_not_hold_this_process_up():
    """The worker runs at the lowest priority: when it sends nothing for about twice the
    time this process takes for a run, this process builds what it claimed, and closing
    does not wait for the worker's run."""
    import os
    import time
    parent = os.getpid()

    def slow_in_worker(steps: list[int]) -> list[StageTable]:
        if os.getpid() != parent:
            time.sleep(30.0)                    # a worker that gets no core
        return [_build(k) for k in steps]

    order = [((k, k), k) for k in range(60) if k != 3]
    t0 = time.perf_counter()
    with TableWorker(_build, order, build_many=slow_in_worker, chunk=8, nice=0) as worker:
        t_end = time.monotonic() + 20.0
        while worker._ends[1] == len(order) - 1 and time.monotonic() < t_end:
            time.sleep(0.01)                    # until the worker has claimed its run
        got = [float(worker.get(key).cost[0]) for key, _ in order]
    assert time.perf_counter() - t0 < 25.0
    assert got == [float(k) for _, k in order]
    assert worker.built_by_worker == 0 and worker.built_for_worker > 0
    assert worker.built_here + worker.built_for_worker == len(order)
    worker._proc.join(10.0)                     # (killed, not waited for, by close)
    assert not worker._proc.is_alive()


def test_the_worker_runs_at_the_lowest_priority():
    import multiprocessing as mp
    import os
    from hev_dp_planner.plan.table_worker import WORKER_NICE
    seen = mp.get_context('fork').Array('l', [-100], lock=False)

    def start() -> None:
        seen[0] = os.nice(0)

    order = [((k, k), k) for k in range(10) if k != 3]
    import time
    with TableWorker(_build, order, start=start) as worker:
        assert [float(worker.get(key).cost[0]) for key, _ in order] == \
            [float(k) for _, k in order]
        t_end = time.monotonic() + 20.0
        while seen[0] == -100 and time.monotonic() < t_end:
            time.sleep(0.01)                    # until the worker has started
    assert seen[0] == min(os.nice(0) + WORKER_NICE, 19)
