"""Bad input to the node executables: exit code 2, one error line naming the field and the
value, nothing written (domain 87, localhost; the nodes stop before any topic is used)."""

from __future__ import annotations

import json
import subprocess

import pytest
import yaml

from faultkit import env_for, executable

from hev_sim_node.model.components import default_fits_path
from hev_sim_node.model.params import default_vehicle_path


def _route(tmp, name, text):
    path = tmp / name
    path.write_text(text)
    return str(path)


def _vehicle(tmp, mutate, fits_mutate=None):
    data = yaml.safe_load(default_vehicle_path().read_text())
    mutate(data)
    if fits_mutate is not None:
        fits = json.loads(default_fits_path().read_text())
        fits_mutate(fits)
        (tmp / 'fits.json').write_text(json.dumps(fits))
        data['fits_file'] = 'fits.json'
    else:
        data['fits_file'] = str(default_fits_path())
    path = tmp / 'car.yaml'
    path.write_text(yaml.safe_dump(data))
    return str(path)


def _dip(fits):
    fits['engine']['max_torque']['coefficients'][4] -= 200.0


def _route_arg(text):
    return lambda t: ['-p', 'route:=' + _route(t, 'r.csv', text)]


def _vehicle_arg(mutate, fits_mutate=None):
    return lambda t: ['-p', 'vehicle_file:=' + _vehicle(t, mutate, fits_mutate)]


CASES = {
    'route-nan': (_route_arg('time_s,speed_kmh\n0,0\n1,nan\n'),
                  ["column 'speed_kmh'", "value 'nan'", 'not finite']),
    'route-longer-than-24h': (_route_arg('time_s,speed_kmh\n0,0\n90000,0\n'),
                              ["value '90000'", 'longer than 24 h']),
    'route-unit-missing': (_route_arg('time_s,speed\n0,0\n1,1\n'),
                           ["column 'speed'", 'no unit']),
    'vehicle-negative-mass': (_vehicle_arg(lambda d: d['vehicle'].update(mass_kg=-1.0)),
                              ['vehicle.mass_kg', '-1.0', 'positive']),
    'vehicle-typo': (_vehicle_arg(lambda d: d['engine'].update(max_torq_nm=1)),
                     ['engine.max_torq_nm', 'unknown key']),
    'torque-curve-below-zero': (_vehicle_arg(lambda d: None, _dip),
                                ['fits.json', 'engine.max_torque', 'below zero', ' rpm']),
    'wrongly-typed-parameter': (lambda t: ['-p', 'soc0:=abc'], ["'soc0'", "'abc'", 'DOUBLE']),
}
PLANT_ONLY = {
    'lookahead-zero': (lambda t: ['-p', 'max_lookahead_steps:=0'],
                       ['max_lookahead_steps = 0', 'integer >= 1']),
    'pacing-unknown': (lambda t: ['-p', 'pacing:=fast'], ["pacing = 'fast'", 'lockstep']),
    'start-timeout-negative': (lambda t: ['-p', 'lockstep_start_timeout_s:=-1.0'],
                               ['lockstep_start_timeout_s = -1.0', '>= 0']),
}
PLANNER_ONLY = {
    'soc0-outside': (lambda t: ['-p', 'soc0:=1.5'], ['soc0 = 1.5', 'outside the SoC bounds']),
    'case-unknown': (lambda t: ['-p', 'case:=9'], ['case = 9', 'cases 1-4']),
    'min-subscribers-zero': (lambda t: ['-p', 'min_subscribers:=0'],
                             ['min_subscribers = 0', 'at least 1']),
}
ECMS_ONLY = {
    'gain-negative': (lambda t: ['-p', 'kp_g_per_kj:=-1.0'],
                      ['kp_g_per_kj = -1.0', '>= 0']),
    'integral-gain-negative': (lambda t: ['-p', 'ki_g_per_kj_s:=-0.01'],
                               ['ki_g_per_kj_s = -0.01', '>= 0']),
    'soc-target-outside': (lambda t: ['-p', 'soc_target:=1.5'],
                           ['soc_target = 1.5', 'inside the SoC bounds']),
}


@pytest.mark.parametrize('node, case', [('plant', c) for c in {**CASES, **PLANT_ONLY}]
                         + [('planner', c) for c in {**CASES, **PLANNER_ONLY}]
                         + [('ecms', c) for c in {**CASES, **PLANNER_ONLY, **ECMS_ONLY}])
def test_bad_input_exits_2_with_one_line(tmp_path, node, case):
    args_of, fragments = {**CASES, **PLANT_ONLY, **PLANNER_ONLY, **ECMS_ONLY}[case]
    inputs = tmp_path / 'in'
    inputs.mkdir()
    args = args_of(inputs)
    summary = tmp_path / 'out' / 'summary.json'
    pkg = 'hev_sim_node' if node == 'plant' else 'hev_dp_planner'
    env = env_for(87, ROS_LOG_DIR=str(tmp_path / 'ros_log'))
    proc = subprocess.run([str(executable(pkg, node)), '--ros-args', '-p', 'route:=japan_10_15',
                           *args, '-p', f'summary_file:={summary}'],
                          env=env, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    errors = [x for x in proc.stderr.splitlines() if x.strip() and not x.startswith('[')]
    assert len(errors) == 1, proc.stderr                 # one line (log lines aside)
    line = errors[0]
    assert line.startswith(f'{node}: error: '), line
    for fragment in fragments:
        assert fragment in line, (fragment, line)
    assert not (tmp_path / 'out').exists()               # nothing half-written
