"""``hev-sweep``: studies of many solve-and-drive jobs on a Dask cluster.

    hev-sweep SPEC.yaml [--out DIR] [--scheduler tcp://HOST:8786] [--workers N] [--resume]

The spec (:mod:`hev_dp_planner.studies.sweep_spec`) lists routes, vehicles and overrides, grids,
formulations, Gamma_e values, initial SoCs and planner models; their product (or the
explicit ``jobs:``) is the sweep. Each job runs the DP and then the closed loop in one
process without ROS (:func:`hev_dp_planner.studies.sweep_job.run_job`).

Engine: Dask distributed. Without ``--scheduler`` a ``LocalCluster`` of ``--workers`` worker
processes (default: the machine's cores, one thread each) on 127.0.0.1; with it, the jobs go
to a running cluster whose workers have the same venv and install. A worker that dies takes
its job to another worker (Dask's retry); a job the engine gives up on is a row with status
``lost``, a job that raises a row with status ``error``. The sweep never stops on a job.

Results in ``--out`` (default ``out/sweep/<spec name>``), written as the jobs finish:

- ``rows.jsonl``: one line per finished job, appended and flushed at once (the journal that
  ``--resume`` reads: jobs whose key has a row of status ``ok`` or ``error`` are skipped);
- ``results.parquet`` and ``results.csv``: the table, one row per job in spec order,
  rewritten from the journal every few seconds and at the end;
- at the end, the plots and ``summary.md`` (:mod:`hev_dp_planner.studies.sweep_report`).

Exit codes: 0 every job ok, 1 some job failed or was lost, 2 bad spec or options (one line
naming the key and the value), 130 interrupted (rerun with ``--resume``).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from hev_dp_planner.studies.sweep_job import STATUS_ERROR, STATUS_LOST, STATUS_OK, job_row, run_job
from hev_dp_planner.studies.sweep_spec import Job, SpecError, SweepSpec, load_spec

__all__ = ['main', 'build_parser', 'run_sweep', 'SweepOutcome', 'ResultStore', 'run_serial',
           'ROWS_FILE', 'TABLE_FILE', 'CSV_FILE']

ROWS_FILE = 'rows.jsonl'
TABLE_FILE = 'results.parquet'
CSV_FILE = 'results.csv'
_TABLE_PERIOD_S = 2.0
_STOP = threading.Event()
"""Set by hev-sweep's SIGINT/SIGTERM handler: run_sweep stops at its next poll."""


class ResultStore:
    """The rows of a sweep's folder: the journal ``rows.jsonl`` and the table files."""

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self.journal = self.out / ROWS_FILE
        self.rows: dict[str, dict[str, Any]] = {}
        self._last_table = 0.0

    def load(self) -> dict[str, dict[str, Any]]:
        """Rows already in the journal, the last per job key (a torn last line is left out)."""
        self.rows = {}
        if self.journal.is_file():
            for line in self.journal.read_text(encoding='utf-8').splitlines():
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if isinstance(row, dict) and 'job' in row:
                    self.rows[row['job']] = row
        return self.rows

    def done_keys(self) -> set[str]:
        """Keys whose result exists (ok, or an error of the job's own)."""
        return {k for k, r in self.rows.items() if r.get('status') in (STATUS_OK, STATUS_ERROR)}

    def append(self, row: dict[str, Any]) -> None:
        """Journal one row at once (flushed and synced: a kill loses no finished job).

        The row is kept in memory first: an interrupt that lands while the journal line is
        written then still finds it when the final tables are written (a row in the journal
        but not in ``results.parquet`` was seen under load)."""
        self.out.mkdir(parents=True, exist_ok=True)
        self.rows[row['job']] = row
        with open(self.journal, 'a', encoding='utf-8') as f:
            f.write(json.dumps(row, default=_jsonable) + '\n')
            f.flush()
            os.fsync(f.fileno())

    def write_tables(self, order: Sequence[str] | None = None, force: bool = True) -> bool:
        """results.parquet and results.csv, one row per job (``order``: the spec's keys);
        skipped when the last write is less than a few seconds old unless ``force``."""
        now = time.monotonic()
        if not force and now - self._last_table < _TABLE_PERIOD_S:
            return False
        self._last_table = now
        keys = [k for k in (order or self.rows) if k in self.rows]
        keys += [k for k in self.rows if k not in set(keys)] if order is None else []
        write_table([self.rows[k] for k in keys], self.out)
        return True


def _jsonable(x: object) -> object:
    if hasattr(x, 'item'):
        return x.item()  # numpy scalars
    return str(x)


def table_columns(rows: Iterable[dict[str, Any]]) -> list[str]:
    return list(dict.fromkeys(k for r in rows for k in r))


def write_table(rows: list[dict[str, Any]], out: Path) -> tuple[Path, Path]:
    """Write rows as results.parquet (pyarrow) and results.csv; each written to a temporary
    name and renamed, so a reader never sees half a file."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    cols = table_columns(rows)
    arrays = {}
    for c in cols:
        values = [r.get(c) for r in rows]
        try:
            arrays[c] = pa.array(values)
        except (pa.ArrowInvalid, pa.ArrowTypeError):
            arrays[c] = pa.array([None if v is None else str(v) for v in values])
    table = pa.table(arrays) if cols else pa.table({'job': pa.array([], pa.string())})
    out.mkdir(parents=True, exist_ok=True)
    parquet, csv = out / TABLE_FILE, out / CSV_FILE
    for path, write in ((parquet, lambda p: pq.write_table(table, p)),
                        (csv, lambda p: pacsv.write_csv(table, p))):
        tmp = path.with_name(path.name + '.tmp')
        write(tmp)
        os.replace(tmp, path)
    return parquet, csv


class _Progress:
    """One progress bar for the whole sweep on stderr (redrawn on a terminal, a line per
    tenth otherwise)."""

    def __init__(self, total: int, done: int, enabled: bool = True) -> None:
        self.total, self.done, self.failed = total, done, 0
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self.t0 = time.perf_counter()
        self.start_done = done
        self._last_tenth = -1
        self._last_done = -1

    def update(self, failed: bool) -> None:
        self.done += 1
        self.failed += int(failed)
        self.draw()

    def draw(self, final: bool = False) -> None:
        if not self.enabled:
            return
        n = max(self.total, 1)
        frac = self.done / n
        elapsed = time.perf_counter() - self.t0
        ran = self.done - self.start_done
        left = self.total - self.done
        eta = elapsed / ran * left if ran else float('nan')
        bar = '#' * int(30 * frac) + '.' * (30 - int(30 * frac))
        text = (f'[{bar}] {self.done}/{self.total} jobs, {self.failed} failed, '
                f'{elapsed:5.1f} s' + (f', about {eta:.0f} s left' if left and ran else ''))
        if self.tty:
            print('\r' + text, end='\n' if final else '', file=sys.stderr, flush=True)
        elif int(10 * frac) != self._last_tenth or (final and self.done != self._last_done):
            self._last_tenth = int(10 * frac)
            print(text, file=sys.stderr, flush=True)
        self._last_done = self.done


@dataclass
class SweepOutcome:
    """What a sweep did."""

    out: Path
    n_jobs: int
    skipped: int
    """Jobs whose result existed (--resume)."""
    ran: list[str] = field(default_factory=list)
    """Keys of the jobs run now, in the order they finished."""
    failed: int = 0
    wall_s: float = 0.0
    n_workers: int = 0
    interrupted: bool = False
    report: Path | None = None


def _lost_row(job: Job, error: BaseException | str) -> dict[str, Any]:
    text = error if isinstance(error, str) else f'{type(error).__name__}: {error}'
    return {**job_row(job, STATUS_LOST, f'engine: {text}'.splitlines()[0])}


def _client(scheduler: str | None, workers: int | None):
    """A distributed Client: to ``scheduler``, or to a new LocalCluster (also returned)."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler, timeout='20s'), None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           host='127.0.0.1', dashboard_address='127.0.0.1:0',
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def run_sweep(spec: SweepSpec, out: Path, scheduler: str | None = None,
              workers: int | None = None, resume: bool = False, progress: bool = True,
              on_row: Callable[[dict[str, Any], Any], None] | None = None,
              report: bool = True) -> SweepOutcome:
    """Run the jobs of ``spec`` not yet in ``out`` on a Dask cluster; rows as they finish.

    Args:
        spec: the loaded study.
        out: the results folder (holding rows of an earlier run only with ``resume``).
        scheduler: address of a running scheduler; None for a LocalCluster.
        workers: worker processes of the LocalCluster (default: the cores).
        resume: skip the jobs whose result is in ``out`` already.
        progress: draw the progress bar on stderr.
        on_row: called with each new row and the Client, in this process (for tests and
            callers that watch the sweep).
        report: write the plots and summary.md at the end.

    Raises:
        SpecError: ``out`` holds results and ``resume`` is false, or is a file.
        KeyboardInterrupt: interrupted; the rows so far are in ``out`` and the tables are
            written, the cluster closed.
    """
    from dask.distributed import as_completed

    _STOP.clear()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SpecError('--out', str(out), 'exists and is not a folder')
    store = ResultStore(out)
    store.load()
    if store.rows and not resume:
        raise SpecError('--out', str(out), f'holds {len(store.rows)} rows of an earlier sweep: '
                        'pass --resume to continue it, or choose another folder')
    order = [j.key for j in spec.jobs]
    done = store.done_keys() if resume else set()
    todo = [j for j in spec.jobs if j.key not in done]
    outcome = SweepOutcome(out=out, n_jobs=len(spec.jobs), skipped=len(spec.jobs) - len(todo))
    bar = _Progress(len(spec.jobs), outcome.skipped, progress)
    t0 = time.perf_counter()
    if todo:
        client, cluster = _client(scheduler, workers)
        futures = []
        try:
            outcome.n_workers = len(client.scheduler_info().get('workers', {}))
            if progress:
                where = f'cluster {scheduler}' if scheduler else 'local cluster'
                print(f'hev-sweep: {len(todo)} jobs to run ({outcome.skipped} done already) on '
                      f'{where}, {outcome.n_workers} workers ({os.cpu_count()} cores here)',
                      file=sys.stderr, flush=True)
            by_key = {}
            for job in todo:
                fut = client.submit(run_job, job, key=f'hev-sweep-{job.key}', pure=False,
                                    retries=0)
                by_key[fut.key] = job
                futures.append(fut)
            bar.draw()
            pending = as_completed(futures)
            while not pending.is_empty():
                # poll, so that a stop request is seen within 50 ms even when the signal's
                # KeyboardInterrupt landed where it is swallowed (a gc callback of distributed)
                if _STOP.is_set():
                    raise KeyboardInterrupt
                if not pending.has_ready():
                    time.sleep(0.05)
                    continue
                fut = next(pending)
                job = by_key[fut.key]
                if fut.status == 'finished':
                    try:
                        row = fut.result()
                    except Exception as exc:  # noqa: BLE001 - lost in transfer
                        row = _lost_row(job, exc)
                else:
                    try:
                        exc = fut.exception()
                    except Exception as e:  # noqa: BLE001 - cancelled futures raise here
                        exc = e
                    row = _lost_row(job, exc if exc is not None else fut.status)
                store.append(row)
                outcome.ran.append(job.key)
                failed = row.get('status') != STATUS_OK
                outcome.failed += int(failed)
                fut.release()
                bar.update(failed)
                store.write_tables(order, force=False)
                if on_row is not None:
                    on_row(row, client)
        except KeyboardInterrupt:
            outcome.interrupted = True
            for fut in futures:
                fut.cancel()
            raise
        finally:
            outcome.wall_s = time.perf_counter() - t0
            store.write_tables(order)
            client.close()
            if cluster is not None:
                cluster.close()
            if outcome.interrupted:
                bar.draw(final=True)
    else:
        store.write_tables(order)
    bar.draw(final=True)
    outcome.failed = sum(1 for k in order if store.rows.get(k, {}).get('status') != STATUS_OK)
    if report:
        from hev_dp_planner.studies.sweep_report import write_report
        outcome.report = write_report([store.rows[k] for k in order if k in store.rows],
                                      spec, out, wall_s=outcome.wall_s)
    return outcome


def run_serial(spec: SweepSpec) -> list[dict[str, Any]]:
    """Every job of ``spec`` one after the other in this process (no Dask): the reference
    of the benchmark and the tests."""
    return [run_job(j) for j in spec.jobs]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='hev-sweep', description='Run a study of DP solve-and-'
                                'drive jobs (routes x vehicles x grids x Gamma_e x SoC x '
                                'models) on a Dask cluster.')
    p.add_argument('spec', type=Path, help='the study file (YAML)')
    p.add_argument('--out', type=Path, default=None,
                   help='results folder (default out/sweep/<spec name>)')
    p.add_argument('--scheduler', default=None,
                   help='address of a running Dask scheduler, e.g. tcp://HOST:8786 '
                        '(default: a local cluster)')
    p.add_argument('--workers', type=int, default=None,
                   help='worker processes of the local cluster (default: the cores)')
    p.add_argument('--resume', action='store_true',
                   help='skip the jobs whose result is in --out already')
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    return p


def _fail(message: str) -> int:
    print(f'hev-sweep: error: {message}'.splitlines()[0], file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.workers is not None and args.workers < 1:
        return _fail(f'--workers = {args.workers}: must be at least 1')
    if args.workers is not None and args.scheduler:
        return _fail(f'--workers = {args.workers}: a running cluster (--scheduler) has its '
                     'own workers')
    if args.scheduler is not None and '://' not in args.scheduler:
        return _fail(f'--scheduler = {args.scheduler!r}: give an address like '
                     'tcp://HOST:8786')
    try:
        spec = load_spec(args.spec)
    except SpecError as exc:
        return _fail(f'{args.spec}: {exc}')
    out = args.out if args.out is not None else \
        Path('out/sweep') / (re.sub(r'[^A-Za-z0-9._-]+', '_', spec.name).strip('._') or 'sweep')

    def _stop(signum, frame):
        # Ctrl-C and SIGTERM: the rows so far stay, the tables are written. The flag is seen
        # by run_sweep's loop even if this KeyboardInterrupt is swallowed where it lands
        _STOP.set()
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, _stop)
    # installed also where SIGINT was ignored (a background job of a script)
    signal.signal(signal.SIGINT, _stop)
    try:
        r = run_sweep(spec, out, scheduler=args.scheduler, workers=args.workers,
                      resume=args.resume, progress=not args.quiet)
    except SpecError as exc:
        return _fail(str(exc))
    except KeyboardInterrupt:
        print(f'hev-sweep: interrupted; the rows so far are in {out / ROWS_FILE}: run again '
              'with --resume to finish', file=sys.stderr)
        return 130
    except OSError as exc:
        return _fail(f'cannot connect or write: {exc}')
    ok = r.n_jobs - r.failed
    print(f'hev-sweep: {r.n_jobs} jobs: {ok} ok, {r.failed} failed; ran {len(r.ran)} in '
          f'{r.wall_s:.1f} s ({r.skipped} skipped, done before)')
    print(f'  table   {out / TABLE_FILE} (and {CSV_FILE})')
    if r.report is not None:
        print(f'  summary {r.report}')
    return 0 if r.failed == 0 else 1


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
