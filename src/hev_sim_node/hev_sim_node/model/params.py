"""Vehicle parameters: typed, frozen dataclasses loaded from a YAML file and validated.

The default set, "paper prototype", is ``data/paper_prototype.yaml`` (installed in
``share/hev_sim_node/config``). Every number in it carries its source in a comment.
A user passes a file of their own to :func:`load_vehicle_params`; every key is checked,
an unknown key (a typo) is an error, and the error names the dotted key and the value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any, Literal, Mapping

import numpy as np
import yaml

from ..errors import NO_VALUE, ParameterError

__all__ = [
    'VehicleBody',
    'Driveline',
    'EngineParams',
    'MachineParams',
    'BatteryParams',
    'CostParams',
    'VehicleParams',
    'default_vehicle_path',
    'load_vehicle_params',
    'vehicle_params_from_dict',
    'RPM_TO_RAD_S',
]

RPM_TO_RAD_S = math.pi / 30.0


@dataclass(frozen=True)
class VehicleBody:
    """Vehicle body and road, eq. (1)-(2)."""

    mass_kg: float
    tire_radius_m: float
    frontal_area_m2: float
    drag_coefficient: float
    rolling_resistance_coefficient: float
    air_density_kg_m3: float
    gravity_m_s2: float
    road_slope_rad: float


@dataclass(frozen=True)
class Driveline:
    """Inertias and ratios of the two planetary gears and the differential (Table 1), eq. (20)."""

    inertia_engine_kg_m2: float
    inertia_generator_kg_m2: float
    inertia_motor_kg_m2: float
    inertia_ring1_kg_m2: float
    inertia_ring2_kg_m2: float
    inertia_differential_kg_m2: float
    eps1: float
    eps2: float
    g_r: float
    g_f: float
    efficiency_b_eta: float
    """B_eta of eq. (20): applied as a factor to power flowing to the wheels, as a divisor back."""
    spin_loss_nm_per_m_s: float
    """A_eta(v) = -spin_loss * v (Nm at the propeller shaft): a drag, never a drive."""


@dataclass(frozen=True)
class EngineParams:
    """Engine limits and the scaling of the fitted fuel map (ADVISOR-style factors)."""

    max_torque_nm: float
    max_speed_rpm: float
    idle_speed_rpm: float
    map_torque_scale: float
    """Prototype torque / map torque: the fitted map's torque axis is multiplied by it."""
    map_speed_scale: float
    """Prototype speed / map speed; fuel rate scales with torque_scale * speed_scale."""
    displacement_l: float
    """Swept volume (L); with the friction mean effective pressure it gives the drag torque."""
    fmep_c0_bar: float
    """Friction mean effective pressure fmep = c0 + c1 (N/1000) + c2 (N/1000)^2 (bar, N in
    rpm): the torque that turns an unfuelled engine, tau_f = fmep V_d / (4 pi)."""
    fmep_c1_bar: float
    fmep_c2_bar: float
    start_fuel_g: float
    """Fuel of one engine start beyond the running fuel (the first cycles' enrichment)."""


@dataclass(frozen=True)
class MachineParams:
    """An electric machine (MG1 generator or MG2 motor), motor-and-inverter."""

    max_torque_nm: float
    max_power_w: float
    max_speed_rpm: float
    map_torque_scale: float
    map_speed_scale: float
    """Loss scales with torque_scale * speed_scale (efficiency preserved at scaled points)."""

    @property
    def base_speed_rad_s(self) -> float:
        """Speed above which the torque limit falls as max_power / speed."""
        return self.max_power_w / self.max_torque_nm

    @property
    def max_speed_rad_s(self) -> float:
        return self.max_speed_rpm * RPM_TO_RAD_S

    def max_torque_at(self, omega_rad_s: Any) -> Any:
        """Torque limit (Nm, >= 0) at a speed: max_torque up to base speed, then
        max_power / |omega|; the same in both directions and both quadrants. Speeds beyond
        max_speed are not clipped here: check them with ``|omega| <= max_speed_rad_s``. A
        float speed gives a float (the same operations; the plant and the planner ask twice a
        step)."""
        if isinstance(omega_rad_s, float):
            w = abs(omega_rad_s)
            return (self.max_power_w / max(w, 1e-12) if w > self.base_speed_rad_s
                    else self.max_torque_nm)
        w_abs = np.abs(np.asarray(omega_rad_s, dtype=float))
        return np.where(w_abs > self.base_speed_rad_s,
                        self.max_power_w / np.maximum(w_abs, 1e-12), self.max_torque_nm)


@dataclass(frozen=True)
class BatteryParams:
    """Battery of eqs. (34)-(37)."""

    model: Literal['constant', 'soc_table']
    open_circuit_voltage_v: float
    internal_resistance_ohm: float
    capacity_ah: float
    soc_min: float
    soc_max: float
    max_discharge_power_w: float
    max_charge_power_w: float
    soc_table_file: str
    """CSV with columns soc, voc_V_per_module, r_discharge_ohm_per_module,
    r_charge_ohm_per_module (used when model == 'soc_table'); relative to the YAML file."""
    modules_in_series: int

    @property
    def capacity_c(self) -> float:
        """Q_b in coulombs."""
        return self.capacity_ah * 3600.0


@dataclass(frozen=True)
class CostParams:
    """Cost weighting of eq. (33) and the fuel density for km/L."""

    gamma_e_g_per_kj: float
    """Gamma_e in g of fuel per kJ of electric energy (see model-notes: per kJ, not per J)."""
    fuel_density_g_per_l: float


@dataclass(frozen=True)
class VehicleParams:
    """One complete parameter set."""

    name: str
    body: VehicleBody
    driveline: Driveline
    engine: EngineParams
    generator: MachineParams
    motor: MachineParams
    battery: BatteryParams
    cost: CostParams
    fits_file: str
    """Path of the fitted component coefficients (JSON), resolved against the YAML's folder."""
    source_path: str = ''

    @property
    def g_rf_per_m(self) -> float:
        """G_rf = g_r g_f / R_tire of eq. (14), ring speed per vehicle speed (rad/m)."""
        return self.driveline.g_r * self.driveline.g_f / self.body.tire_radius_m

    def resolve(self, relative: str) -> Path:
        """Resolve a file named in the parameter file against the file's folder."""
        path = Path(relative)
        if path.is_absolute() or not self.source_path:
            return path
        return Path(self.source_path).parent / path


_SECTIONS: dict[str, type] = {
    'vehicle': VehicleBody,
    'driveline': Driveline,
    'engine': EngineParams,
    'generator': MachineParams,
    'motor': MachineParams,
    'battery': BatteryParams,
    'cost': CostParams,
}
_FIELD_OF_SECTION = {'vehicle': 'body'}
_TOP_KEYS = {'schema_version', 'name', 'fits_file', *_SECTIONS}
SCHEMA_VERSION = 1


def default_vehicle_path() -> Path:
    """The installed "paper prototype" parameter file."""
    return Path(str(resources.files('hev_sim_node.model') / 'data' / 'paper_prototype.yaml'))


def load_vehicle_params(path: str | Path | None = None) -> VehicleParams:
    """Load and validate a vehicle parameter YAML file.

    Args:
        path: the file; ``None`` for the built-in "paper prototype".

    Raises:
        ParameterError: unreadable file, missing or unknown key, wrong type, or a value
            outside its range; the message names the dotted key and the value.
    """
    file = Path(path) if path is not None else default_vehicle_path()
    try:
        text = file.read_text(encoding='utf-8')
    except OSError as exc:
        raise ParameterError('file', str(file),
                             f'cannot read the parameter file ({exc.strerror})') from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParameterError('file', str(file), f'not valid YAML ({exc})') from exc
    return vehicle_params_from_dict(data, source=str(file))


def vehicle_params_from_dict(data: Any, source: str = '') -> VehicleParams:
    """Build and validate :class:`VehicleParams` from a mapping (the parsed YAML)."""
    if not isinstance(data, Mapping):
        raise ParameterError('<top>', NO_VALUE, 'the parameter file must hold a mapping', source)
    unknown = sorted(set(map(str, data)) - _TOP_KEYS)
    if unknown:
        raise ParameterError(unknown[0], NO_VALUE,
                             f'unknown key (expected one of {sorted(_TOP_KEYS)})', source)
    version = data.get('schema_version', NO_VALUE)
    if version != SCHEMA_VERSION:
        raise ParameterError('schema_version', version,
                             f'this version reads schema_version {SCHEMA_VERSION}', source)
    name = _typed(data, 'name', str, source)
    fits_file = _typed(data, 'fits_file', str, source)
    built: dict[str, Any] = {}
    for section, cls in _SECTIONS.items():
        if section not in data:
            raise ParameterError(section, NO_VALUE, 'missing section', source)
        built[_FIELD_OF_SECTION.get(section, section)] = _build_section(
            section, cls, data[section], source)
    params = VehicleParams(name=name, fits_file=fits_file, source_path=source, **built)
    _validate(params, source)
    return params


def _typed(data: Mapping[str, Any], key: str, kind: type, source: str, label: str = '') -> Any:
    label = label or key
    if key not in data:
        raise ParameterError(label, NO_VALUE, 'missing key', source)
    value = data[key]
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(label, value, 'expected a number', source)
        value = float(value)
        if not math.isfinite(value):
            raise ParameterError(label, value, 'must be finite', source)
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(label, value, 'expected an integer', source)
        return value
    if not isinstance(value, kind):
        raise ParameterError(label, value, f'expected {kind.__name__}', source)
    return value


def _build_section(section: str, cls: type, raw: Any, source: str) -> Any:
    if not isinstance(raw, Mapping):
        raise ParameterError(section, raw, 'expected a mapping of keys to values', source)
    names = {f.name: f for f in fields(cls)}
    unknown = sorted(set(map(str, raw)) - set(names))
    if unknown:
        raise ParameterError(f'{section}.{unknown[0]}', raw[unknown[0]],
                             f'unknown key (expected one of {sorted(names)})', source)
    values: dict[str, Any] = {}
    for name, fld in names.items():
        kind = {'float': float, 'int': int, 'str': str}.get(str(fld.type), str)
        if str(fld.type).startswith('Literal'):
            kind = str
        values[name] = _typed(raw, name, kind, source, f'{section}.{name}')
    return cls(**values)


def _require(cond: bool, key: str, value: object, reason: str, source: str) -> None:
    if not cond:
        raise ParameterError(key, value, reason, source)


def _validate(p: VehicleParams, source: str) -> None:
    b, d, e, bat, c = p.body, p.driveline, p.engine, p.battery, p.cost
    for key, value in (('vehicle.mass_kg', b.mass_kg), ('vehicle.tire_radius_m', b.tire_radius_m),
                       ('vehicle.frontal_area_m2', b.frontal_area_m2),
                       ('vehicle.air_density_kg_m3', b.air_density_kg_m3),
                       ('vehicle.gravity_m_s2', b.gravity_m_s2)):
        _require(value > 0, key, value, 'must be positive', source)
    _require(b.drag_coefficient >= 0, 'vehicle.drag_coefficient', b.drag_coefficient,
             'must not be negative', source)
    _require(0 <= b.rolling_resistance_coefficient < 1, 'vehicle.rolling_resistance_coefficient',
             b.rolling_resistance_coefficient, 'must lie in [0, 1)', source)
    _require(abs(b.road_slope_rad) < math.pi / 4, 'vehicle.road_slope_rad', b.road_slope_rad,
             'must lie within +-pi/4 rad (a 100 % grade)', source)
    for f in fields(Driveline):
        if f.name.startswith('inertia_'):
            value = getattr(d, f.name)
            _require(value > 0, f'driveline.{f.name}', value,
                     'inertias must be positive (use 1e-10 for a negligible one)', source)
    for key in ('eps1', 'eps2', 'g_r', 'g_f'):
        value = getattr(d, key)
        _require(value > 0, f'driveline.{key}', value, 'gear ratios must be positive', source)
    _require(0 < d.efficiency_b_eta <= 1, 'driveline.efficiency_b_eta', d.efficiency_b_eta,
             'must lie in (0, 1]: a driveline cannot create energy', source)
    _require(d.spin_loss_nm_per_m_s >= 0, 'driveline.spin_loss_nm_per_m_s',
             d.spin_loss_nm_per_m_s, 'must not be negative: A_eta(v) is a drag', source)
    _require(e.max_torque_nm > 0, 'engine.max_torque_nm', e.max_torque_nm, 'must be positive',
             source)
    _require(0 < e.idle_speed_rpm < e.max_speed_rpm, 'engine.idle_speed_rpm', e.idle_speed_rpm,
             f'must lie in (0, engine.max_speed_rpm = {e.max_speed_rpm})', source)
    for key in ('map_torque_scale', 'map_speed_scale', 'displacement_l'):
        value = getattr(e, key)
        _require(value > 0, f'engine.{key}', value, 'must be positive', source)
    for key in ('fmep_c0_bar', 'fmep_c1_bar', 'fmep_c2_bar', 'start_fuel_g'):
        value = getattr(e, key)
        _require(value >= 0, f'engine.{key}', value,
                 'must not be negative (friction and start fuel only cost)', source)
    for section in ('generator', 'motor'):
        m: MachineParams = getattr(p, section)
        for key in ('max_torque_nm', 'max_power_w', 'max_speed_rpm', 'map_torque_scale',
                    'map_speed_scale'):
            value = getattr(m, key)
            _require(value > 0, f'{section}.{key}', value, 'must be positive', source)
        _require(m.base_speed_rad_s < m.max_speed_rad_s, f'{section}.max_power_w', m.max_power_w,
                 f'base speed max_power/max_torque = {m.base_speed_rad_s:.1f} rad/s must be below '
                 f'max_speed_rpm = {m.max_speed_rpm} ({m.max_speed_rad_s:.1f} rad/s)', source)
    _require(bat.model in ('constant', 'soc_table'), 'battery.model', bat.model,
             "must be 'constant' or 'soc_table'", source)
    for key in ('open_circuit_voltage_v', 'internal_resistance_ohm', 'capacity_ah',
                'max_discharge_power_w', 'max_charge_power_w'):
        value = getattr(bat, key)
        _require(value > 0, f'battery.{key}', value, 'must be positive', source)
    _require(0 <= bat.soc_min < bat.soc_max <= 1, 'battery.soc_min', bat.soc_min,
             f'need 0 <= soc_min < soc_max = {bat.soc_max} <= 1', source)
    _require(bat.modules_in_series >= 1, 'battery.modules_in_series', bat.modules_in_series,
             'must be at least 1', source)
    p_max = bat.open_circuit_voltage_v ** 2 / (4.0 * bat.internal_resistance_ohm)
    _require(bat.max_discharge_power_w < p_max, 'battery.max_discharge_power_w',
             bat.max_discharge_power_w,
             f'must be below U_o^2/(4 R_b) = {p_max:.0f} W, the most the battery can deliver',
             source)
    _require(c.gamma_e_g_per_kj >= 0, 'cost.gamma_e_g_per_kj', c.gamma_e_g_per_kj,
             'must not be negative', source)
    _require(c.fuel_density_g_per_l > 0, 'cost.fuel_density_g_per_l', c.fuel_density_g_per_l,
             'must be positive', source)
