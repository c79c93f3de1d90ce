"""Where the third-party reference data (component maps, drive cycles) lives.

The maps and cycles in ``shared/data`` are not the project's: they are read from there by
the fitting script, tests and benchmarks, never copied. The folder is found, in order, from
the ``HEV_SHARED_DATA`` environment variable, or as ``../shared/data`` beside the
workspace (the repository's parent folder).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ['find_shared_data', 'SharedDataMissing']


class SharedDataMissing(FileNotFoundError):
    """The reference data folder was not found."""


def find_shared_data(required: bool = True) -> Path | None:
    """Return the ``shared/data`` folder, or ``None`` (or raise) when it is not there."""
    env = os.environ.get('HEV_SHARED_DATA')
    candidates = [Path(env)] if env else []
    here = Path(__file__).resolve()
    for parent in here.parents:
        candidates.append(parent.parent / 'shared' / 'data')
        if (parent / '.git').exists() or (parent / 'colcon.meta').exists():
            break
    cwd = Path.cwd().resolve()
    candidates += [p.parent / 'shared' / 'data' for p in (cwd, *cwd.parents)]
    for path in candidates:
        if (path / 'components').is_dir() and (path / 'cycles').is_dir():
            return path
    if required:
        raise SharedDataMissing(
            'reference data not found: set HEV_SHARED_DATA to the shared/data folder '
            '(it holds components/ and cycles/)')
    return None
