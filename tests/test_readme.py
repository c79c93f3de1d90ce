"""The README as a newcomer reads it: short, its links resolve, its commands are the real ones,
and the 20-line controller it shows drives a real plant (domain 39, localhost)."""

from __future__ import annotations

import re
import subprocess
import sys

from conftest import ROOT
from faultkit import env_for, executable

README = ROOT / 'README.md'
MAX_CHARS = 12_500


def _text() -> str:
    return README.read_text(encoding='utf-8')


def test_readme_is_short_and_names_the_test_command():
    text = _text()
    assert len(text) <= MAX_CHARS, f'README.md is {len(text)} characters (at most {MAX_CHARS})'
    assert 'bash scripts/run_tests.sh' in text           # .ci/run calls this command
    assert 'bash scripts/run_tests.sh' in (ROOT / '.ci' / 'run').read_text()
    assert '../shared' not in text                       # a user's clone has no shared/


def test_readme_links_resolve():
    for target in re.findall(r'\]\(([^)#]+)(?:#[^)]*)?\)', _text()):
        if '://' in target:
            continue
        assert (ROOT / target).exists(), f'README links to {target}, which does not exist'


def _controller() -> str:
    text = _text()
    section = text[text.index('## Hooking up your own controller'):]
    start = section.index('```python\n') + len('```python\n')
    return section[start:section.index('\n```', start)]


def test_readme_controller_is_about_20_lines_and_drives_a_plant(tmp_path):
    code = _controller()
    assert 'create_publisher' in code
    assert len(code.strip().splitlines()) <= 24, code
    script = tmp_path / 'my_controller.py'
    script.write_text(code)
    env = env_for(39)
    plant = subprocess.Popen(
        [str(executable('hev_sim_node', 'plant')), '--ros-args', '-r', '__ns:=/readme',
         '-p', 'route:=japan_10_15', '-p', 'min_subscribers:=1'],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        ctl = subprocess.run([sys.executable, str(script), '/readme', '24'], env=env,
                             capture_output=True, text=True, timeout=120)
    finally:
        plant.terminate()
        plant.wait(timeout=30)
    assert ctl.returncode == 0, ctl.stderr
    line = ctl.stdout.strip().splitlines()[-1]
    assert line.startswith('steps 24 '), line
    assert '0' in line.split('modes')[1] and '2' in line.split('modes')[1], line   # EV, split
