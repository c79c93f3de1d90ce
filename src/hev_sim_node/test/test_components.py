"""Engine and electric-machine models built from the parameter file and the shipped fits."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hev_sim_node.model.components import (Components, PolyTerms, default_fits_path,
                                           load_component_fits, load_components)
from hev_sim_node.errors import FitDataError
from hev_sim_node.model.params import RPM_TO_RAD_S, load_vehicle_params


@pytest.fixture(scope='module')
def comps() -> Components:
    return load_components(load_vehicle_params())


# ------------------------------------------------------------------ engine


def test_zero_fuel_with_engine_stopped(comps: Components) -> None:
    e = comps.engine
    tau = np.linspace(-20.0, 150.0, 18)
    assert np.all(e.fuel_rate_g_s(np.zeros_like(tau), tau) == 0.0)
    assert e.fuel_rate_g_s(0.0, 0.0) == 0.0


def test_not_firing_below_idle(comps: Components) -> None:
    e = comps.engine
    w = np.linspace(1.0, e.idle_speed_rad_s * 0.99, 7)
    assert np.all(e.fuel_rate_g_s(w, 0.0) == 0.0)       # dragged: no fuel
    assert np.all(e.max_torque_nm(w) == 0.0)             # tau > 0 is outside the envelope
    assert not np.any(e.torque_ok(w, 10.0))
    assert np.all(e.torque_ok(w, 0.0))


def test_idle_fuel_at_zero_torque(comps: Components) -> None:
    e = comps.engine
    idle = e.idle_fuel_g_s
    assert 0.05 < idle < 1.0, idle
    assert e.fuel_rate_g_s(e.idle_speed_rad_s, 0.0) == pytest.approx(idle)
    w = np.linspace(e.idle_speed_rad_s, e.max_speed_rad_s, 50)
    assert np.all(e.fuel_rate_g_s(w, 0.0) > 0.0)
    # hand-scaled: s_t s_w m_f0(map speed clamped to the lowest map speed, 0)
    fit = comps.fits.engine
    lo = fit.fuel_speed_domain_rad_s[0]
    expected = e.torque_scale * e.speed_scale * float(fit.fuel_rate_g_s(lo, 0.0))
    assert e.idle_speed_rad_s / e.speed_scale < lo    # idle is below the map's lowest speed
    assert idle == pytest.approx(expected, rel=1e-12)


def test_fuel_non_negative_and_increasing_in_torque(comps: Components) -> None:
    e = comps.engine
    w = np.linspace(e.idle_speed_rad_s, e.max_speed_rad_s, 120)[:, None]
    frac = np.linspace(0.0, 1.0, 151)[None, :]
    tau = frac * e.max_torque_nm(w)
    fuel = e.fuel_rate_g_s(w, tau)
    assert np.all(np.isfinite(fuel)) and np.all(fuel > 0.0)
    assert np.all(np.diff(fuel, axis=1) > 0.0)
    # never negative anywhere, outside the envelope included
    ww, tt = np.meshgrid(np.linspace(-100, 900, 101), np.linspace(-200, 400, 61))
    anywhere = e.fuel_rate_g_s(ww, tt)
    assert np.all(np.isfinite(anywhere)) and np.all(anywhere >= 0.0)


def test_fuel_scaling_preserves_bsfc(comps: Components) -> None:
    e, fit = comps.engine, comps.fits.engine
    w0 = np.array([150.0, 250.0, 400.0])
    t0 = np.array([20.0, 60.0, 95.0])
    scaled = e.fuel_rate_g_s(w0 * e.speed_scale, t0 * e.torque_scale)
    np.testing.assert_allclose(scaled / (w0 * e.speed_scale * t0 * e.torque_scale),
                               fit.fuel_rate_g_s(w0, t0) / (w0 * t0), rtol=1e-12)


def test_bsfc_is_plausible(comps: Components) -> None:
    e = comps.engine
    w, tau = np.meshgrid(np.linspace(1500, 5000, 50) * RPM_TO_RAD_S, np.linspace(60, 140, 30))
    tau = np.minimum(tau, e.max_torque_nm(w))
    bsfc = e.fuel_rate_g_s(w, tau) / (w * tau) * 3.6e6
    assert 200.0 < bsfc.min() < 260.0   # an Atkinson engine: about 220-230 g/kWh at best


def test_torque_curve(comps: Components) -> None:
    e = comps.engine
    w = np.linspace(e.idle_speed_rad_s, e.max_speed_rad_s, 2001)
    curve = e.max_torque_nm(w)
    assert curve.max() == pytest.approx(e.params.max_torque_nm, rel=0.01)
    assert np.all(curve > 0.0)
    assert e.max_torque_nm(e.max_speed_rad_s * 1.001) == 0.0
    assert e.max_torque_nm(5500 * RPM_TO_RAD_S) > 0.0       # the grid's last point is inside
    assert e.max_torque_nm(0.0) == 0.0
    assert np.all(e.max_torque_nm(np.linspace(-500, 2000, 300)) >= 0.0)
    assert np.all(e.min_torque_nm(w) == 0.0)


def test_vectorised_shapes(comps: Components) -> None:
    e, m = comps.engine, comps.motor
    w = np.linspace(100, 500, 20)[:, None]
    t = np.linspace(0, 100, 7)[None, :]
    assert e.fuel_rate_g_s(w, t).shape == (20, 7)
    assert m.loss_w(t, w).shape == (20, 7)
    assert np.ndim(e.fuel_rate_g_s(200.0, 50.0)) == 0


# ------------------------------------------------------------------ machines


@pytest.mark.parametrize('name', ['generator', 'motor'])
def test_machine_torque_limits(comps: Components, name: str) -> None:
    m = getattr(comps, name)
    p = m.params
    base = p.max_power_w / p.max_torque_nm
    assert m.base_speed_rad_s == pytest.approx(base)
    below = np.linspace(-base, base, 41)
    np.testing.assert_allclose(m.max_torque_nm(below), p.max_torque_nm)
    above = np.linspace(base * 1.01, m.max_speed_rad_s, 40)
    for w in (above, -above):
        lim = m.max_torque_nm(w)
        np.testing.assert_allclose(lim * np.abs(w), p.max_power_w, rtol=1e-12)
        assert np.all(np.diff(lim[np.argsort(np.abs(w))]) < 0)   # falls as P/omega
    np.testing.assert_allclose(m.min_torque_nm(above), -m.max_torque_nm(above))
    over = np.array([m.max_speed_rad_s * 1.01, -m.max_speed_rad_s * 1.5])
    assert not np.any(m.speed_ok(over))
    assert np.all(m.max_torque_nm(over) == 0.0)
    assert np.all(m.speed_ok(np.array([0.0, m.max_speed_rad_s, -m.max_speed_rad_s])))


def test_machine_sizes_are_prius_class(comps: Components) -> None:
    assert comps.motor.params.max_power_w == pytest.approx(60e3)
    assert comps.motor.params.max_torque_nm == pytest.approx(207.0)
    assert comps.generator.params.max_power_w == pytest.approx(42e3)


@pytest.mark.parametrize('name', ['generator', 'motor'])
def test_loss_non_negative_and_finite_in_four_quadrants(comps: Components, name: str) -> None:
    m = getattr(comps, name)
    wmax = m.max_speed_rad_s * 1.2
    w, t = np.meshgrid(np.linspace(-wmax, wmax, 241),
                       np.linspace(-2 * m.params.max_torque_nm, 2 * m.params.max_torque_nm, 161))
    loss = m.loss_w(t, w)
    assert np.all(np.isfinite(loss)) and np.all(loss >= 0.0)
    for sw in (1, -1):
        for st in (1, -1):
            q = (np.sign(w) == sw) & (np.sign(t) == st) & m.torque_ok(t, w)
            assert np.all(loss[q] > 0.0), (sw, st)
    # axes: rest -> 0; pure copper loss at omega = 0 and no-load loss at tau = 0 finite
    assert m.loss_w(0.0, 0.0) == pytest.approx(0.0, abs=1e-9)
    # (stall copper loss is large: the Gen-1 maps have eta ~ 0.53 at 500 rpm, full torque)
    assert 0.0 < m.loss_w(m.params.max_torque_nm, 0.0) < 0.5 * m.params.max_power_w
    assert 0.0 <= m.loss_w(0.0, 0.5 * m.max_speed_rad_s) < 0.05 * m.params.max_power_w
    # continuous across omega = 0 and tau = 0
    eps = 1e-6
    tau = 0.5 * m.params.max_torque_nm
    assert m.loss_w(tau, eps) == pytest.approx(m.loss_w(tau, -eps), rel=1e-4)
    assert m.loss_w(eps, 300.0) == pytest.approx(m.loss_w(-eps, 300.0), rel=1e-4)


@pytest.mark.parametrize('name', ['generator', 'motor'])
def test_loss_scaling_preserves_efficiency(comps: Components, name: str) -> None:
    m = getattr(comps, name)
    fit = getattr(comps.fits, name)
    t0 = np.array([10.0, -20.0, 30.0, -5.0])
    w0 = np.array([100.0, 200.0, -300.0, -50.0])
    t, w = t0 * m.torque_scale, w0 * m.speed_scale
    np.testing.assert_allclose(m.loss_w(t, w) / np.abs(t * w),
                               fit.loss_w(t0, w0) / np.abs(t0 * w0), rtol=1e-12)


@pytest.mark.parametrize('name', ['generator', 'motor'])
def test_efficiency_is_plausible_inside_envelope(comps: Components, name: str) -> None:
    m = getattr(comps, name)
    w = np.linspace(0.2, 1.0, 30)[:, None] * m.max_speed_rad_s
    t = np.linspace(0.3, 1.0, 20)[None, :] * m.max_torque_nm(w)
    p = t * w
    eta_mot = p / (p + m.loss_w(t, w))
    eta_gen = (p - m.loss_w(-t, w)) / p
    for eta in (eta_mot, eta_gen):
        assert 0.6 < eta.min() and eta.max() < 0.97


def test_electric_power_includes_loss(comps: Components) -> None:
    m = comps.motor
    assert m.electric_power_w(100.0, 300.0) == pytest.approx(3e4 + m.loss_w(100.0, 300.0))
    # regenerating returns less than the mechanical power
    assert -m.electric_power_w(-100.0, 300.0) < 3e4


# ------------------------------------------------------------------ fits file


def _shipped() -> dict:
    return json.loads(default_fits_path().read_text(encoding='utf-8'))


@pytest.mark.parametrize('path,expected', [
    (('engine', 'fuel_rate', 'coefficients'), 'engine.fuel_rate.coefficients'),
    (('engine', 'max_torque', 'speed_axis'), 'engine.max_torque.speed_axis'),
    (('motor', 'loss', 'envelope', 'max_power_w'), 'motor.loss.envelope.max_power_w'),
    (('generator',), 'generator'),
])
def test_missing_key_is_named(tmp_path: Path, path: tuple[str, ...], expected: str) -> None:
    doc = _shipped()
    node = doc
    for key in path[:-1]:
        node = node[key]
    del node[path[-1]]
    file = tmp_path / 'fits.json'
    file.write_text(json.dumps(doc), encoding='utf-8')
    with pytest.raises(FitDataError, match=expected.replace('.', r'\.')):
        load_component_fits(file)


def test_bad_values_are_named(tmp_path: Path) -> None:
    file = tmp_path / 'fits.json'
    doc = _shipped()
    doc['engine']['fuel_rate']['coefficients'] = doc['engine']['fuel_rate']['coefficients'][:-1]
    file.write_text(json.dumps(doc), encoding='utf-8')
    with pytest.raises(FitDataError, match=r'engine\.fuel_rate\.coefficients'):
        load_component_fits(file)
    doc = _shipped()
    doc['motor']['loss']['speed_axis']['scale'] = -1.0
    file.write_text(json.dumps(doc), encoding='utf-8')
    with pytest.raises(FitDataError, match=r'motor\.loss\.speed_axis\.scale'):
        load_component_fits(file)
    doc = _shipped()
    doc['generator']['loss']['power_sign']['exponents'][0] = [0, 2]
    file.write_text(json.dumps(doc), encoding='utf-8')
    with pytest.raises(FitDataError, match=r'generator\.loss\.power_sign\.exponents\[0\]'):
        load_component_fits(file)
    doc = _shipped()
    doc['engine']['fuel_rate']['domain']['tau_nm'] = [5.0, 1.0]
    file.write_text(json.dumps(doc), encoding='utf-8')
    with pytest.raises(FitDataError, match=r'engine\.fuel_rate\.domain\.tau_nm'):
        load_component_fits(file)


def test_unreadable_or_invalid_file(tmp_path: Path) -> None:
    with pytest.raises(FitDataError, match='cannot read'):
        load_component_fits(tmp_path / 'absent.json')
    bad = tmp_path / 'bad.json'
    bad.write_text('{not json', encoding='utf-8')
    with pytest.raises(FitDataError, match='not valid JSON'):
        load_component_fits(bad)
    bad.write_text(json.dumps({**_shipped(), 'schema_version': 99}), encoding='utf-8')
    with pytest.raises(FitDataError, match='schema_version'):
        load_component_fits(bad)


def test_load_components_uses_params_fits_file(tmp_path: Path) -> None:
    params = load_vehicle_params()
    assert params.resolve(params.fits_file) == default_fits_path()
    comps = load_components(params)
    assert comps.fits.source == str(default_fits_path())
    with pytest.raises(FitDataError, match='cannot read'):
        load_components(params, tmp_path / 'missing.json')


def test_fast_loss_evaluations_equal_the_elementwise_formula():
    """loss_grid_w (separable) and loss_at_speed_w (1-D) are the same function as loss_w."""
    from hev_sim_node.model.components import load_components
    from hev_sim_node.model.params import load_vehicle_params
    comps = load_components(load_vehicle_params())
    rng = np.random.default_rng(7)
    for machine in (comps.generator, comps.motor):
        tau = rng.uniform(-1.3, 1.3, 37) * machine.params.max_torque_nm
        omega = rng.uniform(-1.1, 1.1, 23) * machine.params.max_speed_rad_s
        grid = machine.loss_grid_w(tau, omega)
        ref = machine.loss_w(tau[:, None], omega[None, :])
        np.testing.assert_allclose(grid, ref, rtol=1e-9, atol=1e-6)
        for w in (0.0, float(omega[0]), float(omega[5])):
            np.testing.assert_allclose(machine.loss_at_speed_w(tau, w), machine.loss_w(tau, w),
                                       rtol=1e-9, atol=1e-6)


def test_scalar_paths_equal_the_vectorised_functions(comps: Components) -> None:
    """The plant's float-only paths (compiled Horner polynomials) are the same functions as
    the vectorised ones, over and beyond the envelopes, in all four quadrants."""
    rng = np.random.default_rng(11)
    for machine in (comps.generator, comps.motor):
        tau = rng.uniform(-1.3, 1.3, 400) * machine.params.max_torque_nm
        omega = rng.uniform(-1.1, 1.1, 400) * machine.params.max_speed_rad_s
        tau[:3], omega[3:6] = 0.0, 0.0
        fast = [machine.electric_power_scalar_w(t, w) for t, w in zip(tau.tolist(), omega.tolist())]
        np.testing.assert_allclose(fast, machine.electric_power_w(tau, omega),
                                   rtol=1e-12, atol=1e-8)
    eng = comps.engine
    w = rng.uniform(-20.0, 1.1 * eng.max_speed_rad_s, 400)
    t = rng.uniform(-20.0, 160.0, 400)
    w[:4] = (0.0, eng.idle_speed_rad_s, eng.max_speed_rad_s, 0.5 * eng.idle_speed_rad_s)
    fuel = [eng.fuel_rate_scalar_g_s(a, b) for a, b in zip(w.tolist(), t.tolist())]
    np.testing.assert_allclose(fuel, eng.fuel_rate_g_s(w, t), rtol=1e-12, atol=1e-12)
    wot = [eng.max_torque_scalar_nm(a) for a in w.tolist()]
    np.testing.assert_allclose(wot, eng.max_torque_nm(w), rtol=1e-12, atol=1e-10)
    poly = comps.fits.engine.fuel
    x, y = rng.uniform(-1, 1, 50), rng.uniform(-1, 1, 50)
    np.testing.assert_allclose([poly.scalar(a, b) for a, b in zip(x.tolist(), y.tolist())],
                               poly(x, y), rtol=1e-12, atol=1e-14)


def _poly_reference(poly: PolyTerms, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The term sum as first written: powers from ones by repeated products, one pass per
    term (what the buffered evaluation must give to the bit)."""
    x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    nx = max(i for i, _ in poly.exponents)
    ny = max(j for _, j in poly.exponents)
    xp = [np.ones(x.shape)]
    for _ in range(nx):
        xp.append(xp[-1] * x)
    yp = [np.ones(y.shape)]
    for _ in range(ny):
        yp.append(yp[-1] * y)
    out = np.zeros(x.shape)
    for (i, j), c in zip(poly.exponents, poly.coefficients):
        out += c * (xp[i] * yp[j])
    return out


@pytest.mark.parametrize('shapes', [((7, 5), (7, 5)), ((6, 1), (1, 9)), ((), (4, 3)),
                                    ((3, 1, 4), (2, 1))])
def test_poly_terms_on_arrays_equal_the_term_sum_to_the_bit(comps: Components, shapes) -> None:
    rng = np.random.default_rng(len(shapes[0]) + 10 * len(shapes[1]))
    polys = [comps.generator.fit.symmetric, comps.generator.fit.power_sign,
             comps.motor.fit.symmetric, PolyTerms(((0, 0), (2, 0), (0, 1), (3, 2)),
                                                  (0.5, -1.25, 2.0, 0.75))]
    x = rng.uniform(-1.5, 1.5, shapes[0])
    y = rng.uniform(-1.5, 1.5, shapes[1])
    if x.size > 4:
        x.flat[:4] = [np.inf, np.nan, -0.0, 0.0]
    with np.errstate(invalid='ignore'):
        for poly in polys:
            got = poly(x, y)
            ref = _poly_reference(poly, x, y)
            assert got.shape == ref.shape
            np.testing.assert_array_equal(got, ref)
            np.testing.assert_array_equal(np.signbit(got), np.signbit(ref))
