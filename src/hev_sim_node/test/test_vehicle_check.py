"""A user's component fits whose engine torque curve dips below zero is an error, not a clip."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import yaml

from hev_sim_node.model.components import default_fits_path, load_components
from hev_sim_node.errors import FitDataError
from hev_sim_node.model.params import default_vehicle_path, load_vehicle_params
from hev_sim_node.model.vehicle_check import check_components


def _vehicle_with_fits(tmp_path: Path, mutate) -> Path:
    """A copy of the default vehicle whose fits file is a mutated copy of the shipped one."""
    fits = json.loads(default_fits_path().read_text())
    mutate(fits)
    (tmp_path / 'my_fits.json').write_text(json.dumps(fits))
    data = yaml.safe_load(default_vehicle_path().read_text())
    data['fits_file'] = 'my_fits.json'
    path = tmp_path / 'my_car.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def test_shipped_vehicle_passes():
    check_components(load_components(load_vehicle_params()))


def test_copied_fits_pass(tmp_path):
    shutil.copy(default_fits_path(), tmp_path / 'copy.json')
    check_components(load_components(load_vehicle_params(), tmp_path / 'copy.json'))


def _dip(fits):
    wot = fits['engine']['max_torque']
    wot['coefficients'] = [c if i != 4 else c - 200.0 for i, c in enumerate(wot['coefficients'])]


def test_negative_torque_curve_is_named(tmp_path):
    path = _vehicle_with_fits(tmp_path, _dip)
    params = load_vehicle_params(path)                      # the keys are all valid ...
    with pytest.raises(FitDataError) as info:               # ... the curve is not: the
        load_components(params)                             # loader checks it (every user)
    msg = str(info.value)
    assert '\n' not in msg
    assert 'my_fits.json' in msg and 'engine.max_torque' in msg and 'below zero' in msg
    assert ' Nm at ' in msg and ' rpm' in msg
    value = float(msg.split('the torque curve is ')[1].split(' Nm')[0])
    assert value < 0


def test_nan_curve_is_named(tmp_path):
    def nan_scale(fits):
        fits['engine']['max_torque']['coefficients'][0] = 1e308
        fits['engine']['max_torque']['coefficients'][1] = 1e308
    params = load_vehicle_params(_vehicle_with_fits(tmp_path, nan_scale))
    with pytest.raises(FitDataError, match='engine.max_torque'):
        load_components(params)
