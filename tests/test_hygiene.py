"""A run writes only under its --out folder, and never replaces a bag without --overwrite.

The launcher runs as a user would start it (``python launch_scripts/run_graph.py``) from a
working folder of its own, with HOME and TMPDIR pointing at empty folders, on domain 88.
(The recorder's own refusal is tested in src/hev_sim_node/test/test_recorder.py,
``test_bad_configuration_exits_2``.)
"""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

from conftest import ROOT
from faultkit import env_for, write_route

RUN_GRAPH = ROOT / 'launch_scripts' / 'run_graph.py'


def _tree(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` with the hash of its content."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob('*')) if p.is_file()}


def _launch(work: Path, env: dict[str, str], *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(RUN_GRAPH), '--route', str(work.parent / 'in'
                                                                             / 'route.csv'),
                           '--out', 'out', '--namespace', '/hyg', '--timeout', '240', *extra],
                          cwd=work, env=env, capture_output=True, text=True, timeout=300)


def test_run_writes_only_under_out_and_never_overwrites(tmp_path):
    inputs, work, home, tmp = (tmp_path / n for n in ('in', 'work', 'home', 'tmp'))
    for d in (inputs, work, home, tmp):
        d.mkdir()
    write_route(inputs / 'route.csv', 40)
    env = env_for(88, HOME=str(home), TMPDIR=str(tmp))
    env.pop('ROS_LOG_DIR', None)
    env.pop('ROS_HOME', None)
    before = _tree(tmp_path)

    first = _launch(work, env)
    assert first.returncode == 0, first.stdout + first.stderr
    after = _tree(tmp_path)
    new = sorted(set(after) - set(before))
    outside = [p for p in new if not p.startswith('work/out/')]
    assert outside == [], outside                      # nothing in HOME, TMPDIR, the cwd
    assert {p.split('/')[2] for p in new} >= {'bag', 'ros_log', 'summary.json', 'plant.log'}
    assert any(p.startswith('work/out/bag/') and p.endswith('.mcap') for p in new)
    assert all(after[p] == before[p] for p in before)   # nothing changed that was there

    # again without --overwrite: refused before anything starts, the bag untouched
    again = _launch(work, env)
    assert again.returncode == 2, again.stdout + again.stderr
    lines = [x for x in again.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and 'exists already' in lines[0] and '--overwrite' in lines[0]
    assert _tree(tmp_path) == after

    # with --overwrite the bag is replaced by a new run's
    third = _launch(work, env, '--overwrite')
    assert third.returncode == 0, third.stdout + third.stderr
    final = _tree(tmp_path)
    assert [p for p in set(final) - set(after) if not p.startswith('work/out/')] == []
    bag_files = [p for p in after if p.startswith('work/out/bag/')]
    assert bag_files and all(p in final for p in bag_files)
    assert any(final[p] != after[p] for p in bag_files)
