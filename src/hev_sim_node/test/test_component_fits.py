"""Fit quality against the ADVISOR maps in ../shared/data: a fresh re-fit and the shipped JSON.

Run with ``pytest -s`` to see the errors printed; they are also in each assertion message.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from hev_sim_node.model import fitting
from hev_sim_node.model.components import (component_fits_from_dict, default_fits_path,
                                     load_component_fits)
from hev_sim_node.model.reference_data import find_shared_data

DATA = find_shared_data(required=False)
pytestmark = pytest.mark.skipif(
    DATA is None, reason='shared reference data (../shared/data with components/) not found; '
                         'set HEV_SHARED_DATA to run the fit-quality tests')

FUEL_TOL = 0.05
LOSS_TOL = 0.10


def _check(errors: dict[str, dict[str, float]], label: str) -> None:
    text = f'{label}:\n{fitting.format_errors(errors)}'
    print('\n' + text)
    fuel = errors['engine_fuel_rate']['rms_relative_error']
    assert fuel <= FUEL_TOL, f'fuel-rate RMS relative error {fuel:.4f} > {FUEL_TOL}\n{text}'
    for name in ('generator_loss', 'motor_loss'):
        e = errors[name]
        assert e['rms_relative_error'] <= LOSS_TOL, (
            f'{name}: RMS relative error {e["rms_relative_error"]:.4f} > {LOSS_TOL}\n{text}')
        assert e['rms_error_over_mean_loss'] <= LOSS_TOL, (
            f'{name}: RMS error / mean loss {e["rms_error_over_mean_loss"]:.4f} > {LOSS_TOL}'
            f'\n{text}')
    wot = errors['engine_max_torque']
    assert abs(wot['fit_peak_nm'] / wot['map_peak_nm'] - 1.0) < 0.01, text
    assert wot['max_abs_error_nm'] < 2.0, text


@pytest.fixture(scope='module')
def refit() -> dict:
    assert DATA is not None
    return fitting.fit_all(DATA, fit_date='2000-01-01')


def test_refit_meets_tolerances(refit: dict) -> None:
    fits = component_fits_from_dict(refit)
    _check(fitting.evaluate_fits(fits, DATA), 're-fit from shared/data')


def test_shipped_fits_meet_tolerances() -> None:
    fits = load_component_fits(default_fits_path())
    _check(fitting.evaluate_fits(fits, DATA), f'shipped {default_fits_path().name}')


def test_check_rejects_poor_fits(refit: dict) -> None:
    """The tolerance checks can fail: fits degraded by a few per cent are rejected."""
    assert DATA is not None
    doc = copy.deepcopy(refit)
    fuel = doc['engine']['fuel_rate']
    fuel['coefficients'] = [1.06 * c for c in fuel['coefficients']]       # +6 % everywhere
    with pytest.raises(AssertionError, match='fuel-rate RMS relative error'):
        _check(fitting.evaluate_fits(component_fits_from_dict(doc), DATA), 'degraded fuel')
    doc = copy.deepcopy(refit)
    sym = doc['motor']['loss']['symmetric']
    sym['coefficients'] = [1.15 * c for c in sym['coefficients']]
    with pytest.raises(AssertionError, match='motor_loss'):
        _check(fitting.evaluate_fits(component_fits_from_dict(doc), DATA), 'degraded MG2')


def test_shipped_fits_match_a_refit(refit: dict) -> None:
    """The shipped file is what the fitting script produces from the current data."""
    shipped = json.loads(default_fits_path().read_text(encoding='utf-8'))
    for section, sub in (('engine', 'fuel_rate'), ('engine', 'max_torque'),
                         ('generator', 'loss'), ('motor', 'loss')):
        a, b = shipped[section][sub], refit[section][sub]
        for key in ('source_file', 'source_files', 'source_sha256'):
            if key in b:
                assert a[key] == b[key], (
                    f'{section}.{sub}.{key} differs: the shared map changed; re-run '
                    'fit_component_maps')
        pairs = ([(a, b)] if 'coefficients' in b
                 else [(a[k], b[k]) for k in ('symmetric', 'power_sign')])
        for x, y in pairs:
            assert x['exponents'] == y['exponents']
            np.testing.assert_allclose(x['coefficients'], y['coefficients'], rtol=1e-6,
                                       atol=1e-9, err_msg=f'{section}.{sub}')


def test_json_names_sources_and_exclusions(refit: dict) -> None:
    text = json.dumps(refit)
    assert 'within_max_torque=no' in text
    for name in ('generator', 'motor'):
        loss = refit[name]['loss']
        excluded = ' '.join(loss['excluded'])
        assert '0 rpm' in excluded or '[0.0' in excluded
        assert 'torque 0' in excluded
        assert loss['source_files']['efficiency_map'].startswith('components/')
        assert loss['domain']['abs_tau_nm'][1] > 0
    assert 'generating' in refit['generator']['loss']['source_torque_sign']
    # names only: no map rows copied in
    assert 'speed_rpm,torque_Nm' not in text


def test_main_writes_only_where_told(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'fits.json'
    argv = ['--data-dir', str(DATA), '--out', str(out), '--fit-date', '2000-01-01']
    assert fitting.main(argv) == 0
    printed = capsys.readouterr().out
    assert 'engine_fuel_rate: rms_relative_error' in printed and 'motor_loss' in printed
    fits = load_component_fits(out)
    assert fits.fit_date == '2000-01-01'
    assert fits.errors['motor_loss']['rms_relative_error'] <= LOSS_TOL


def test_main_reports_a_bad_data_dir(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / 'components').mkdir()
    assert fitting.main(['--data-dir', str(tmp_path), '--out', str(tmp_path / 'x.json')]) == 1
    assert 'cannot read the map' in capsys.readouterr().err
    assert not (tmp_path / 'x.json').exists()


def test_mg1_sign_convention_is_converted() -> None:
    """MG1 file: torque > 0 at speed > 0 is generating; in the motor convention tau < 0."""
    assert DATA is not None
    spec = next(s for s in fitting.MACHINES if s.name == 'generator')
    pts = fitting.machine_loss_points(DATA, spec)
    # ADVISOR generator convention (file torque * speed > 0 = generating) -> motor convention
    assert spec.file_torque_sign == -1
    gen = pts.tau_nm * pts.omega_rad_s < 0
    assert gen.any() and (~gen).any()
    # generating loss |P|(1 - eta) is below motoring loss P(1/eta - 1) at the mirrored point
    i = int(np.flatnonzero(gen)[0])
    j = np.flatnonzero((pts.tau_nm == -pts.tau_nm[i]) & (pts.omega_rad_s == pts.omega_rad_s[i]))
    assert j.size == 1
    assert pts.loss_w[i] < pts.loss_w[j[0]]
