"""Battery model, eqs. (34)-(37), constant and SoC-table variants."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from hev_sim_node.model.battery import Battery, battery_power_w
from hev_sim_node.model.components import load_components
from hev_sim_node.errors import BatteryPowerError, FitDataError, ParameterError
from hev_sim_node.model.params import BatteryParams, load_vehicle_params
from hev_sim_node.model.reference_data import find_shared_data

PARAMS = load_vehicle_params()
BAT = PARAMS.battery
U, R, Q = BAT.open_circuit_voltage_v, BAT.internal_resistance_ohm, BAT.capacity_ah * 3600.0
P_MAX = U * U / (4 * R)


@pytest.fixture()
def battery() -> Battery:
    return Battery.from_vehicle(PARAMS)


def test_eq37_against_hand_computation(battery: Battery) -> None:
    p = 10_000.0
    # eq. (37) as printed
    hand = (-U + math.sqrt(U * U - 4 * R * p)) / (2 * Q * R)
    assert battery.soc_rate_per_s(p, 0.5) == pytest.approx(hand, rel=1e-12)
    # and as -I_b/Q_b with I_b from eq. (34): P_b = U I - I^2 R
    i = battery.current_a(p, 0.5)
    assert U * i - i * i * R == pytest.approx(p, rel=1e-12)
    assert battery.soc_rate_per_s(p, 0.5) == pytest.approx(-i / Q, rel=1e-12)
    # numbers: 201.6 V, 0.654 ohm, 10 kW -> (201.6 - sqrt(201.6^2 - 26160)) / 1.308 = 62.12 A
    assert i == pytest.approx(62.12, abs=0.01)


def test_charge_and_discharge_signs(battery: Battery) -> None:
    p = np.array([-12e3, -1e3, 0.0, 1e3, 12e3])
    rate = battery.soc_rate_per_s(p, 0.6)
    assert rate[2] == 0.0
    assert np.all(rate[:2] > 0) and np.all(rate[3:] < 0)
    # the resistance loss makes discharge cost more charge than charging returns
    assert abs(rate[4]) > abs(rate[0])
    # small powers: linear limit -P/(U Q), no cancellation error
    assert battery.soc_rate_per_s(1e-6, 0.5) == pytest.approx(-1e-6 / (U * Q), rel=1e-9)


def test_nan_and_error_above_max_power(battery: Battery) -> None:
    p = np.array([P_MAX * 0.5, P_MAX, P_MAX * 1.01, 1e9])
    rate = battery.soc_rate_per_s(p, 0.5)
    assert np.isfinite(rate[0]) and np.isfinite(rate[1])
    assert rate[1] == pytest.approx(-U / (2 * R) / Q)          # I = U/(2R) at the limit
    assert np.all(np.isnan(rate[2:]))
    with pytest.raises(BatteryPowerError) as info:
        battery.soc_rate_per_s(p, 0.5, check=True)
    msg = str(info.value)
    assert f'{P_MAX * 1.01:.6g}' in msg and f'{P_MAX:.6g}' in msg
    with pytest.raises(BatteryPowerError, match='U_o'):
        battery.soc_rate_checked(P_MAX * 1.5, 0.5)
    assert battery.soc_rate_checked(5e3, 0.5) == pytest.approx(
        float(battery.soc_rate_per_s(5e3, 0.5)))
    battery.check_power(np.array([-1e5, 0.0, P_MAX]), 0.5)      # no error


def test_extra_soc_change_is_the_secant_of_eq37(battery: Battery) -> None:
    # 5 kJ on top of a 6 kW step: the SoC of 11 kW minus that of 6 kW
    dx = battery.extra_soc_change(6e3, 5e3, 0.6, 1.0)
    assert dx == pytest.approx(battery.soc_rate_per_s(11e3, 0.6)
                               - battery.soc_rate_per_s(6e3, 0.6), rel=1e-12)
    # the internal resistance's loss at 6-11 kW: some 40 % more than 5 kJ at U_o
    at_ocv = -5e3 / (U * Q)
    assert 1.3 < dx / at_ocv < 1.6
    # nothing extra changes nothing; on an idle step the price is close to U_o's
    assert battery.extra_soc_change(6e3, 0.0, 0.6, 1.0) == 0.0
    assert battery.extra_soc_change(0.0, 100.0, 0.6, 1.0) == pytest.approx(
        -100.0 / (U * Q), rel=3e-3)
    # energy given back while the step discharges saves more than at U_o
    assert battery.extra_soc_change(10e3, -3e3, 0.6, 1.0) > 3e3 / (U * Q)
    # beyond U_o^2 / (4 R_b) the sum is held just below it: finite
    assert np.isfinite(battery.extra_soc_change(12e3, 10e3, 0.6, 1.0))
    # arrays broadcast; a longer step spreads the energy over more time
    both = battery.extra_soc_change(np.array([0.0, 6e3]), np.array([[5e3], [1e3]]), 0.6, 1.0)
    assert both.shape == (2, 2)
    assert abs(battery.extra_soc_change(6e3, 5e3, 0.6, 2.0)) < abs(dx)


def test_power_limits(battery: Battery) -> None:
    dis, chg = battery.power_limits_w(np.array([0.2, 0.6]))
    np.testing.assert_allclose(dis, BAT.max_discharge_power_w)
    np.testing.assert_allclose(chg, BAT.max_charge_power_w)
    assert battery.max_power_w(0.5) == pytest.approx(P_MAX)
    capped = Battery(dataclasses.replace(BAT, max_discharge_power_w=1e6))
    assert capped.power_limits_w(0.5)[0] == pytest.approx(P_MAX)


def test_electric_power_telescopes(battery: Battery) -> None:
    rng = np.random.default_rng(7)
    dt = 1.0
    p_b = rng.uniform(-12e3, 12e3, 500)
    soc0 = 0.6
    soc = soc0
    total = 0.0
    for p in p_b:                                  # loop over time only
        rate = float(battery.soc_rate_per_s(p, soc))
        total += float(battery.electric_power_w(rate)) * dt     # m_e dt, eq. (36)
        soc += rate * dt
    assert total == pytest.approx(U * Q * (soc0 - soc), rel=1e-9, abs=1e-6)
    # m_e = U_o I_b = P_b + I_b^2 R_b: the chemical power, above P_b when discharging
    rate = battery.soc_rate_per_s(10e3, 0.5)
    i = battery.current_a(10e3, 0.5)
    assert battery.electric_power_w(rate) == pytest.approx(10e3 + i * i * R, rel=1e-9)


def test_battery_power_eq35() -> None:
    comps = load_components(PARAMS)
    m, g = comps.motor, comps.generator
    tau_m, w_m = np.array([100.0, -80.0]), np.array([300.0, 400.0])
    tau_g, w_g = np.array([-30.0, 20.0]), np.array([500.0, -200.0])
    p_b = battery_power_w(tau_m, w_m, tau_g, w_g, m, g)
    hand = tau_m * w_m + tau_g * w_g + m.loss_w(tau_m, w_m) + g.loss_w(tau_g, w_g)
    np.testing.assert_allclose(p_b, hand)
    assert battery_power_w(0.0, 0.0, 0.0, 0.0, m, g) == pytest.approx(0.0, abs=1e-9)


# ------------------------------------------------------------------ SoC table

DATA = find_shared_data(required=False)
needs_data = pytest.mark.skipif(DATA is None, reason='shared reference data not found; set '
                                                     'HEV_SHARED_DATA to test the soc_table model')


def _table_params(**changes: object) -> BatteryParams:
    assert DATA is not None
    csv = DATA / 'components' / 'battery_nimh6_module_ocv_r.csv'
    return dataclasses.replace(BAT, model='soc_table', soc_table_file=str(csv), **changes)


@needs_data
def test_soc_table_with_shared_csv() -> None:
    bat = Battery(_table_params())
    n = BAT.modules_in_series
    # table rows (ADVISOR ESS_NIMH6, per module) at SoC 0.6 and 0.7, times 28 modules
    assert bat.ocv_v(0.6) == pytest.approx(n * 7.7294)
    assert bat.resistance_ohm(0.6, 1e3) == pytest.approx(n * 0.0269)     # discharge
    assert bat.resistance_ohm(0.6, -1e3) == pytest.approx(n * 0.0198)    # charge
    assert bat.ocv_v(0.65) == pytest.approx(n * 0.5 * (7.7294 + 7.7666))  # linear in SoC
    np.testing.assert_allclose(bat.resistance_ohm(np.array([0.6, 0.6]), np.array([1.0, -1.0])),
                               [n * 0.0269, n * 0.0198])
    # eq. (37) with U_o(SoC), R_b(SoC, sign P_b)
    for p, r in ((8e3, n * 0.0269), (-8e3, n * 0.0198)):
        u = n * 7.7294
        hand = (-u + math.sqrt(u * u - 4 * r * p)) / (2 * Q * r)
        assert bat.soc_rate_per_s(p, 0.6) == pytest.approx(hand, rel=1e-12)
    # OCV rises with SoC; limits follow the table
    socs = np.linspace(0.0, 1.0, 21)
    assert np.all(np.diff(bat.ocv_v(socs)) > 0)
    u0, r0 = n * 7.237, n * 0.0377
    assert bat.max_power_w(0.0) == pytest.approx(u0 * u0 / (4 * r0))
    assert np.isnan(bat.soc_rate_per_s(u0 * u0 / (4 * r0) * 1.01, 0.0))
    with pytest.raises(BatteryPowerError):
        bat.soc_rate_per_s(u0 * u0 / (4 * r0) * 1.01, 0.0, check=True)
    # vectorised over SoC and power together
    rate = bat.soc_rate_per_s(np.array([5e3, -5e3]), np.array([0.3, 0.8]))
    assert rate.shape == (2,) and rate[0] < 0 < rate[1]
    # m_e with U_o at the SoC
    assert bat.electric_power_w(-1e-4, 0.6) == pytest.approx(n * 7.7294 * Q * 1e-4)


@needs_data
def test_soc_table_relative_path_uses_base_dir() -> None:
    assert DATA is not None
    params = dataclasses.replace(BAT, model='soc_table',
                                 soc_table_file='components/battery_nimh6_module_ocv_r.csv')
    bat = Battery(params, DATA)
    assert bat.table_path == DATA / 'components' / 'battery_nimh6_module_ocv_r.csv'
    assert bat.ocv_v(1.0) == pytest.approx(BAT.modules_in_series * 8.3645)


def test_soc_table_errors(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match='battery.soc_table_file'):
        Battery(dataclasses.replace(BAT, model='soc_table', soc_table_file=''))
    with pytest.raises(ParameterError, match='battery.soc_table_file'):
        Battery(dataclasses.replace(BAT, model='soc_table', soc_table_file='nope.csv'), tmp_path)
    bad = tmp_path / 'bad.csv'
    bad.write_text('# comment\nsoc,voc_V_per_module,r_discharge_ohm_per_module\n'
                   '0,7,0.02\n1,8,0.03\n')
    with pytest.raises(FitDataError, match='r_charge_ohm_per_module'):
        Battery(dataclasses.replace(BAT, model='soc_table', soc_table_file=str(bad)))
    bad.write_text('soc,voc_V_per_module,r_discharge_ohm_per_module,r_charge_ohm_per_module\n'
                   '0.5,7,0.02,0.02\n0.2,8,0.03,0.02\n')
    with pytest.raises(FitDataError, match='increasing'):
        Battery(dataclasses.replace(BAT, model='soc_table', soc_table_file=str(bad)))
