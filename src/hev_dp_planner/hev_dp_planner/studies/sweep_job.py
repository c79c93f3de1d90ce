"""One job of ``hev-sweep``, as a worker runs it: the DP, then the closed loop, one row.

:func:`run_job` never raises for what the job's inputs cause: an infeasible route, a grid
the DP refuses, a plant that fails, each gives a row with ``status = 'error'`` and the
one-line error; the sweep goes on.
"""

from __future__ import annotations

import json
import os
import socket
import time
from typing import Any

__all__ = ['run_job', 'flatten', 'job_row', 'STATUS_OK', 'STATUS_ERROR', 'STATUS_LOST']

STATUS_OK = 'ok'
STATUS_ERROR = 'error'
"""The job raised: its inputs fail (kept on --resume: running it again fails again)."""
STATUS_LOST = 'lost'
"""The engine lost the job (workers died under it, cancelled): run again on --resume."""


def flatten(summary: dict[str, Any], prefix: str = '') -> dict[str, Any]:
    """hev-dp JSON keys as table columns: nested mappings as ``mode_counts.ev``, lists as
    JSON text."""
    out: dict[str, Any] = {}
    for key, value in summary.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            out.update(flatten(value, f'{name}.'))
        elif isinstance(value, (list, tuple)):
            out[name] = json.dumps(list(value))
        else:
            out[name] = value
    return out


def job_row(job: Any, status: str, error: str = '') -> dict[str, Any]:
    """The first columns of a job's row: its key, its inputs, its status."""
    return {'job': job.key, **job.labels, 'status': status, 'error': error}


def run_job(job: Any) -> dict[str, Any]:
    """Solve the DP of ``job`` (a :class:`~hev_dp_planner.studies.sweep_spec.Job`) and drive it.

    The row holds the job's inputs, every key of ``hev-dp --json`` (flattened, see
    :func:`flatten`), the closed loop's figures prefixed ``loop_`` (fuel, fuel-equivalent
    cost, battery energy, final SoC, engine starts, deficit steps, drive time, ...), the
    worker, and the job's wall and CPU time (its thread's).
    """
    from hev_sim_node.model.params import default_vehicle_path, vehicle_params_from_dict

    from hev_dp_planner.control.closed_loop import run_closed_loop
    from hev_dp_planner.plan.planning import plan_route

    t0, cpu0 = time.perf_counter(), time.thread_time()
    row = job_row(job, STATUS_OK)
    row['worker'] = f'{socket.gethostname()}:{os.getpid()}'
    stage = 'vehicle'
    try:
        params = vehicle_params_from_dict(job.vehicle_data,
                                          source=job.vehicle_source or str(default_vehicle_path()))
        stage = 'dp'
        # workers=0: the sweep's parallelism is its jobs, no forked table worker per job
        plan = plan_route(params, job.cycle, workers=0, **job.plan_kwargs())
        row.update(flatten(plan.summary()))
        stage = 'closed loop'
        loop = run_closed_loop(plan, soc0=job.soc0, substeps=job.substeps)
        row.update({f'loop_{k}': v for k, v in loop.as_dict().items()})
    except Exception as exc:  # noqa: BLE001 - a failed job is a row, never the sweep's end
        row['status'] = STATUS_ERROR
        row['error'] = f'{stage}: {type(exc).__name__}: {exc}'.splitlines()[0]
    row['job_seconds'] = time.perf_counter() - t0
    row['job_cpu_seconds'] = time.thread_time() - cpu0
    return row
