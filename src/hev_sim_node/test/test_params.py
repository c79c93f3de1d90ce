"""Vehicle parameter files: the default set, user files, and every kind of bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from hev_sim_node.errors import ParameterError
from hev_sim_node.model.params import default_vehicle_path, load_vehicle_params


def test_paper_prototype_table_1():
    p = load_vehicle_params()
    assert p.name == 'paper prototype'
    assert p.body.mass_kg == 1733.5
    assert p.body.tire_radius_m == 0.305
    assert p.body.frontal_area_m2 == 2.16
    d = p.driveline
    assert (d.inertia_engine_kg_m2, d.inertia_motor_kg_m2, d.inertia_generator_kg_m2) == \
        (0.141, 0.0154, 0.074)
    assert d.inertia_ring1_kg_m2 == d.inertia_ring2_kg_m2 == d.inertia_differential_kg_m2 == 1e-10
    assert (d.eps1, d.eps2, d.g_r, d.g_f) == (2.6, 3.8, 0.43, 3.95)
    assert p.engine.max_torque_nm == 150 and p.engine.max_speed_rpm == 5500
    assert p.cost.gamma_e_g_per_kj == 0.0129
    assert p.g_rf_per_m == pytest.approx(0.43 * 3.95 / 0.305)




def _write(tmp_path: Path, mutate) -> Path:
    data = yaml.safe_load(default_vehicle_path().read_text())
    mutate(data)
    path = tmp_path / 'vehicle.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def test_user_file_round_trip(tmp_path):
    path = _write(tmp_path, lambda d: d['vehicle'].__setitem__('mass_kg', 1500.0))
    p = load_vehicle_params(path)
    assert p.body.mass_kg == 1500.0
    assert p.resolve('component_fits.json') == tmp_path / 'component_fits.json'


@pytest.mark.parametrize('mutate, key, fragment', [
    (lambda d: d['vehicle'].pop('mass_kg'), 'vehicle.mass_kg', 'missing key'),
    (lambda d: d['vehicle'].__setitem__('mass_kg', 'heavy'), 'vehicle.mass_kg', 'number'),
    (lambda d: d['vehicle'].__setitem__('mass_kg', -5.0), 'vehicle.mass_kg', 'positive'),
    (lambda d: d['driveline'].__setitem__('inertia_engine_kg_m2', 0.0),
     'driveline.inertia_engine_kg_m2', 'positive'),
    (lambda d: d['driveline'].__setitem__('efficiency_b_eta', 1.2),
     'driveline.efficiency_b_eta', 'create energy'),
    (lambda d: d['vehicle'].__setitem__('mass_kgg', 1.0), 'vehicle.mass_kgg', 'unknown key'),
    (lambda d: d.__setitem__('vehicel', {}), 'vehicel', 'unknown key'),
    (lambda d: d.pop('battery'), 'battery', 'missing section'),
    (lambda d: d['battery'].__setitem__('soc_min', 0.995), 'battery.soc_min', 'soc_min < soc_max'),
    (lambda d: d['battery'].__setitem__('max_discharge_power_w', 1e6),
     'battery.max_discharge_power_w', 'U_o^2/(4 R_b)'),
    (lambda d: d['battery'].__setitem__('model', 'magic'), 'battery.model', "'constant'"),
    (lambda d: d['motor'].__setitem__('max_power_w', 1e9), 'motor.max_power_w', 'base speed'),
    (lambda d: d['engine'].__setitem__('idle_speed_rpm', 9000), 'engine.idle_speed_rpm', 'lie in'),
    (lambda d: d['vehicle'].__setitem__('mass_kg', True), 'vehicle.mass_kg', 'number'),
    (lambda d: d['vehicle'].__setitem__('mass_kg', float('nan')), 'vehicle.mass_kg', 'finite'),
    (lambda d: d.__setitem__('schema_version', 7), 'schema_version', 'schema_version 1'),
])
def test_bad_parameter_file_names_key_and_value(tmp_path, mutate, key, fragment):
    path = _write(tmp_path, mutate)
    with pytest.raises(ParameterError) as info:
        load_vehicle_params(path)
    message = str(info.value)
    assert key in message and fragment in message, message
    assert str(path) in message
    assert info.value.key == key


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(ParameterError, match='cannot read'):
        load_vehicle_params(tmp_path / 'nope.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('vehicle: [unclosed\n')
    with pytest.raises(ParameterError, match='not valid YAML'):
        load_vehicle_params(bad)
    bad.write_text('- just\n- a list\n')
    with pytest.raises(ParameterError, match='mapping'):
        load_vehicle_params(bad)


def test_machine_torque_limit_of_a_float_is_the_array_formula():
    """max_torque_at takes a float path for the plant and the planner (issue 12): the same
    value as the array formula at every speed, the base speed and its neighbours included."""
    params = load_vehicle_params()
    rng = np.random.default_rng(3)
    for m in (params.motor, params.generator):
        base = m.base_speed_rad_s
        speeds = [*rng.uniform(-2.0 * m.max_speed_rad_s, 2.0 * m.max_speed_rad_s, 500),
                  0.0, -0.0, base, -base, float(np.nextafter(base, np.inf)), 1e-13]
        for w in speeds:
            got = m.max_torque_at(float(w))
            assert isinstance(got, float)
            assert got == float(m.max_torque_at(np.array([w]))[0]), w
