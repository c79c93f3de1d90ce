"""Where the benchmarks find the third-party driving cycles: the shared data folder
(``HEV_SHARED_DATA``, else ``../shared/data`` beside the repository), never a copy in it."""

from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED_CYCLES = ('udds', 'hwfet')
"""Routes the benchmarks read from the shared data folder (``cycles/cycle_<name>.csv``)."""


def shared_data_dir() -> Path:
    return Path(os.environ.get('HEV_SHARED_DATA', ROOT.parent / 'shared' / 'data'))


def route_arg(name: str) -> str:
    """What ``get_cycle`` or ``--route`` takes for ``name``: the shared CSV's path for
    :data:`SHARED_CYCLES`, the name itself for the built-in routes (nedc, japan_10_15)."""
    if name in SHARED_CYCLES:
        return str(shared_data_dir() / 'cycles' / f'cycle_{name}.csv')
    return name
