"""The study file of ``hev-sweep``: what to vary, expanded into jobs with a key each.

A spec is a YAML mapping (every key optional but one of ``routes`` / ``jobs``)::

    name: capacity study
    routes: [nedc, routes/commute.csv, routes/fleet/]   # built-in names, files, folders
    vehicles: [default, my_car.yaml]                    # 'default': the paper prototype
    overrides:                                          # dotted vehicle keys -> values
      battery.capacity_ah: [4, 6.5, 8]
    cases: [1, 2]                                       # grids of Table 2 ...
    grids: [{case: 2, dx_soc: 0.005}]                   # ... or cases with steps changed
    gamma_e: [0.0129, 0.05]                             # cost.gamma_e_g_per_kj
    soc0: [0.5, 0.6]
    models: [exact, baseline]
    formulations: [paper]                               # passed to plan_route only if given
    substeps: 10                                        # plant sub-steps per control step
    heatmap: [battery.capacity_ah, gamma_e]             # the two keys of the heat map

The sweep is the product of the lists. Instead of the lists, ``jobs:`` gives the jobs one by
one, each a mapping of the singular keys ``route, vehicle, case | grid, gamma_e, soc0,
model, formulation`` and dotted override keys (``route`` is required, the others default
to the paper prototype, case 2, its Gamma_e, 0.6, exact).

Relative paths are read against the spec file's folder. Every route is loaded and every
vehicle built (overrides applied) when the spec is read, so a bad spec fails before any job
runs, with one line naming the key and the value (:class:`SpecError`). Each job carries its
loaded route and vehicle data (workers need no copy of the files) and a key: the SHA-256 of
every input, the contents of the route file, the vehicle file and the files it names
(component fits, SoC table) included.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import inspect
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from hev_sim_node.model.cycles import BUILTIN_CYCLES, CYCLE_ALIASES, DriveCycle, get_cycle
from hev_sim_node.errors import HevModelError
from hev_sim_node.model.params import default_vehicle_path, vehicle_params_from_dict

from hev_dp_planner.errors import DPError
from hev_dp_planner.plan.problem import CASES, GridSpec

__all__ = ['SpecError', 'SweepSpec', 'Job', 'load_spec', 'spec_from_dict', 'SPEC_KEYS',
           'JOB_KEYS']

SPEC_KEYS = ('name', 'routes', 'vehicles', 'overrides', 'cases', 'grids', 'formulations',
             'gamma_e', 'soc0', 'models', 'jobs', 'substeps', 'heatmap')
JOB_KEYS = ('route', 'vehicle', 'case', 'grid', 'formulation', 'gamma_e', 'soc0', 'model')
_GRID_KEYS = ('case', 'dx_soc', 'dtau_e_nm', 'domega_e_rpm', 'soc_min', 'soc_max')
_MODELS = ('exact', 'baseline')
_GAMMA_KEY = 'cost.gamma_e_g_per_kj'
#: bump when a job's meaning changes, so --resume does not reuse rows of another meaning
KEY_VERSION = 1


class SpecError(ValueError):
    """A study file that cannot be run: names the key and the value."""

    def __init__(self, key: str, value: object, reason: str) -> None:
        shown = _short(value)
        super().__init__(f'{key} = {shown}: {reason}' if shown else f'{key}: {reason}')
        self.key = key
        self.value = value
        self.reason = reason


def _short(value: object, limit: int = 80) -> str:
    if value is _MISSING:
        return ''
    text = repr(value).replace('\n', ' ')
    return text if len(text) <= limit else text[:limit - 3] + '...'


_MISSING = object()


@dataclass(frozen=True)
class Job:
    """One solve-and-drive job: the inputs as the table shows them, and what a worker needs."""

    key: str
    labels: dict[str, Any]
    """The input columns of the row: route, vehicle, override keys, grid, gamma_e, soc0,
    model (and formulation when the spec gives it)."""
    cycle: DriveCycle = field(repr=False)
    vehicle_data: dict[str, Any] = field(repr=False)
    """The vehicle YAML mapping with the overrides and Gamma_e applied."""
    vehicle_source: str = ''
    """The vehicle file ('' for the paper prototype: the worker's own installed copy)."""
    grid: GridSpec | int = 2
    formulation: str | None = None
    soc0: float = 0.6
    model: str = 'exact'
    substeps: int = 10

    def plan_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of plan_route beyond params and cycle (``formulation`` only
        when the spec gives it)."""
        kw: dict[str, Any] = {'grid': self.grid, 'model': self.model, 'soc0': self.soc0}
        if self.formulation is not None:
            kw['formulation'] = self.formulation
        return kw


@dataclass(frozen=True)
class SweepSpec:
    """A loaded study: its jobs (distinct keys, spec order) and what the report needs."""

    name: str
    jobs: tuple[Job, ...]
    swept: tuple[str, ...]
    """Input columns that take more than one value, in column order."""
    heatmap: tuple[str, str] | None
    source: str = ''


# ---------------------------------------------------------------------------- helpers
def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, 'rb') as f:
        for block in iter(lambda: f.read(1 << 20), b''):
            h.update(block)
    return h.hexdigest()


def _list(spec: Mapping[str, Any], key: str, default: list[Any] | None = None,
          label: str = '') -> list[Any]:
    """The list under ``key`` (a single value counts as a list of one)."""
    label = label or key
    if key not in spec:
        return list(default) if default is not None else []
    value = spec[key]
    if value is None or isinstance(value, Mapping):
        raise SpecError(label, value, 'expected a list of values')
    if not isinstance(value, list):
        value = [value]
    if not value:
        raise SpecError(label, value, 'empty list: give at least one value or leave the key out')
    return value


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(float(value)):
        raise SpecError(key, value, 'expected a finite number')
    return float(value)


class _Routes:
    """Routes by spec entry: built-in names, files and folders of ``*.csv``."""

    def __init__(self, base: Path) -> None:
        self.base = base
        self.cache: dict[str, tuple[str, DriveCycle, str]] = {}

    def expand(self, key: str, entry: Any) -> list[tuple[str, DriveCycle, str]]:
        """(label, cycle, identity for the key) of each route the entry names."""
        if not isinstance(entry, str) or not entry.strip():
            raise SpecError(key, entry, 'expected a built-in route name '
                            f'({", ".join(BUILTIN_CYCLES)}), a CSV file or a folder of them')
        name = entry.strip()
        if name.lower().replace('-', '_') in CYCLE_ALIASES:
            return [self._load(key, name, name, None)]
        path = Path(name).expanduser()
        path = path if path.is_absolute() else self.base / path
        if path.is_dir():
            files = sorted(path.glob('*.csv'))
            if not files:
                raise SpecError(key, entry, f'folder {path} holds no *.csv route')
            return [self._load(key, str(Path(name) / f.name), str(f), f) for f in files]
        return [self._load(key, name, str(path), path)]

    def _load(self, key: str, label: str, where: str,
              path: Path | None) -> tuple[str, DriveCycle, str]:
        if where not in self.cache:
            try:
                cycle = get_cycle(where if path is None else path, dt_s=1.0)
            except (HevModelError, ValueError, OSError) as exc:
                raise SpecError(key, label, f'the route does not load: {exc}'.splitlines()[0]) \
                    from exc
            ident = f'builtin:{cycle.name}' if path is None else \
                f'file:{path.resolve()}:{_sha256_file(path)}'
            self.cache[where] = (label, cycle, ident)
        return self.cache[where]


class _Vehicles:
    """Vehicle files read once; a job's data is the mapping with its overrides applied."""

    def __init__(self, base: Path) -> None:
        self.base = base
        self.cache: dict[str, tuple[str, dict[str, Any], str]] = {}

    def load(self, key: str, entry: Any) -> tuple[str, dict[str, Any], str]:
        """(source path or '' for the default, parsed mapping, identity for the key)."""
        if entry is None or entry == 'default':
            path, source = default_vehicle_path(), ''
        elif isinstance(entry, str) and entry.strip():
            path = Path(entry).expanduser()
            path = path if path.is_absolute() else self.base / path
            source = str(path.resolve())
        else:
            raise SpecError(key, entry, "expected 'default' or the path of a vehicle YAML file")
        k = str(path)
        if k not in self.cache:
            try:
                data = yaml.safe_load(path.read_text(encoding='utf-8'))
            except OSError as exc:
                raise SpecError(key, entry, f'cannot read the vehicle file ({exc.strerror})') \
                    from exc
            except yaml.YAMLError as exc:
                raise SpecError(key, entry, f'not valid YAML ({exc})'.splitlines()[0]) from exc
            try:
                params = vehicle_params_from_dict(data, source=str(path))
            except HevModelError as exc:
                raise SpecError(key, entry, str(exc).splitlines()[0]) from exc
            # the files the vehicle names are inputs too
            named = [params.resolve(params.fits_file)]
            if params.battery.soc_table_file:
                named.append(params.resolve(params.battery.soc_table_file))
            digests = [_sha256_file(p) if p.is_file() else 'missing' for p in named]
            ident = f'{source or "default"}:{_sha256_file(path)}:{":".join(digests)}'
            self.cache[k] = (source, data, ident)
        return self.cache[k]


def _apply(data: dict[str, Any], key: str, dotted: str, value: Any) -> None:
    """Set a dotted vehicle key (``battery.capacity_ah``) that must exist."""
    parts = dotted.split('.')
    node: Any = data
    for i, part in enumerate(parts):
        if not isinstance(node, dict) or part not in node:
            raise SpecError(key, dotted, 'no such vehicle key (dotted keys of the vehicle '
                            'file, e.g. battery.capacity_ah)')
        if i == len(parts) - 1:
            node[part] = value
        else:
            node = node[part]


def _grid_choice(key: str, entry: Any) -> tuple[str, GridSpec | int, Any]:
    """(label, plan_route grid argument, identity) of a case number or a grid mapping."""
    if isinstance(entry, int) and not isinstance(entry, bool):
        if entry not in CASES:
            raise SpecError(key, entry, f'Table 2 has cases {sorted(CASES)}')
        return f'case {entry}', entry, entry
    if not isinstance(entry, Mapping):
        raise SpecError(key, entry, 'expected a case number (1-4) or a mapping of '
                        f'{", ".join(_GRID_KEYS)}')
    unknown = sorted(set(map(str, entry)) - set(_GRID_KEYS))
    if unknown:
        raise SpecError(f'{key}.{unknown[0]}', entry[unknown[0]],
                        f'unknown key (expected one of {", ".join(_GRID_KEYS)})')
    base = entry.get('case', 2)
    if isinstance(base, bool) or base not in CASES:
        raise SpecError(f'{key}.case', base, f'Table 2 has cases {sorted(CASES)}')
    values = {k: _number(f'{key}.{k}', v) for k, v in entry.items() if k != 'case'}
    for k, v in values.items():
        if k.startswith('soc_') and not 0.0 <= v <= 1.0:
            raise SpecError(f'{key}.{k}', entry[k], 'SoC bounds are fractions in [0, 1]')
        if not k.startswith('soc_') and v <= 0:
            raise SpecError(f'{key}.{k}', entry[k], 'a grid step must be a positive number')
    if not values:
        return f'case {base}', int(base), int(base)
    spec = GridSpec(**{**CASES[base].__dict__, **values})
    label = f'case {base}, ' + ', '.join(f'{k} {v:g}' for k, v in values.items())
    return label, spec, spec.__dict__


def _has_formulation() -> bool:
    from hev_dp_planner.plan.planning import plan_route
    return 'formulation' in inspect.signature(plan_route).parameters


@functools.lru_cache(maxsize=1)
def _plan_defaults() -> dict[str, str]:
    """plan_route's default arguments: part of every key, so that a job run under another
    default (a new default formulation, terminal window, ...) is another job."""
    from hev_dp_planner.plan.planning import plan_route
    return {name: repr(p.default) for name, p in inspect.signature(plan_route).parameters.items()
            if p.default is not inspect.Parameter.empty and name not in ('progress', 'workers')}


# ---------------------------------------------------------------------------- loading
def load_spec(path: str | Path) -> SweepSpec:
    """Read and expand a study file. Raises :class:`SpecError` (one line, key and value)."""
    file = Path(path)
    try:
        text = file.read_text(encoding='utf-8')
    except OSError as exc:
        raise SpecError('spec', str(file), f'cannot read the study file ({exc.strerror})') \
            from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise SpecError('spec', str(file), f'not valid YAML ({exc})'.splitlines()[0]) from exc
    return spec_from_dict(data, base=file.resolve().parent, source=str(file),
                          default_name=file.stem)


def spec_from_dict(data: Any, base: Path | None = None, source: str = '',
                   default_name: str = 'sweep') -> SweepSpec:
    """Expand a parsed study mapping into jobs (relative paths against ``base``)."""
    if not isinstance(data, Mapping):
        raise SpecError('spec', data, 'a study file holds a mapping of keys (routes, models, '
                        '...)')
    unknown = sorted(set(map(str, data)) - set(SPEC_KEYS))
    if unknown:
        raise SpecError(unknown[0], data[unknown[0]],
                        f'unknown key (expected one of {", ".join(SPEC_KEYS)})')
    base = Path.cwd() if base is None else Path(base)
    name = str(data.get('name', default_name))
    substeps = data.get('substeps', 10)
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
        raise SpecError('substeps', substeps, 'expected an integer >= 1')
    routes, vehicles = _Routes(base), _Vehicles(base)
    if 'jobs' in data:
        lists = sorted(set(data) & {'routes', 'vehicles', 'overrides', 'cases', 'grids',
                                    'formulations', 'gamma_e', 'soc0', 'models'})
        if lists:
            raise SpecError(lists[0], data[lists[0]], "give either the lists or 'jobs', "
                            'not both')
        rows = _explicit_jobs(data, routes, vehicles, substeps)
    else:
        rows = _product_jobs(data, routes, vehicles, substeps)
    seen: dict[str, Job] = {}
    for job in rows:
        seen.setdefault(job.key, job)
    jobs = tuple(seen.values())
    columns = list(dict.fromkeys(k for j in jobs for k in j.labels))
    swept = tuple(c for c in columns
                  if len({json.dumps(j.labels.get(c), sort_keys=True, default=str)
                          for j in jobs}) > 1)
    heatmap = None
    if 'heatmap' in data:
        hm = data['heatmap']
        if not (isinstance(hm, list) and len(hm) == 2 and all(isinstance(h, str) for h in hm)):
            raise SpecError('heatmap', hm, 'expected two input keys, e.g. [soc0, gamma_e]')
        for h in hm:
            if h not in columns:
                raise SpecError('heatmap', h, f'not an input of this sweep ({", ".join(columns)})')
        heatmap = (hm[0], hm[1])
    elif len(swept) >= 2:
        heatmap = (swept[0], swept[1])
    return SweepSpec(name=name, jobs=jobs, swept=swept, heatmap=heatmap, source=source)


def _make_job(route: tuple[str, DriveCycle, str], vehicle_key: str,
              vehicle: tuple[str, dict[str, Any], str], vehicle_label: str,
              overrides: list[tuple[str, Any]], grid: tuple[str, GridSpec | int, Any],
              formulation: str | None, gamma_e: float | None, soc0: float, model: str,
              substeps: int) -> Job:
    source, raw, vehicle_id = vehicle
    data = copy.deepcopy(raw)
    for dotted, value in overrides:
        _apply(data, f'overrides.{dotted}', dotted, value)
    if gamma_e is not None:
        _apply(data, 'gamma_e', _GAMMA_KEY, gamma_e)
    try:
        params = vehicle_params_from_dict(data, source=source or str(default_vehicle_path()))
    except HevModelError as exc:
        bad = getattr(exc, 'key', '')
        hit = [d for d, _ in overrides if d == bad]
        key = f'overrides.{hit[0]}' if hit else ('gamma_e' if bad == _GAMMA_KEY else vehicle_key)
        value = dict(overrides).get(bad, gamma_e if bad == _GAMMA_KEY else vehicle_label)
        reason = str(exc).splitlines()[0]
        if hit or bad == _GAMMA_KEY:
            reason = reason.rsplit(': ', 1)[-1]
        raise SpecError(key, value, reason) from exc
    g_label, g_arg, g_id = grid
    spec = CASES[g_arg] if isinstance(g_arg, int) else g_arg
    try:
        spec.validate(params.engine.max_torque_nm, params.engine.max_speed_rpm)
    except DPError as exc:
        raise SpecError('grids', g_label, str(exc)) from exc
    if not spec.soc_min <= soc0 <= spec.soc_max:
        raise SpecError('soc0', soc0, f'outside the SoC bounds [{spec.soc_min}, '
                        f'{spec.soc_max}] of {g_label}')
    labels: dict[str, Any] = {'route': route[0], 'vehicle': vehicle_label}
    labels.update({d: v for d, v in overrides})
    labels['grid'] = g_label
    if formulation is not None:
        labels['formulation'] = formulation
    labels.update({'gamma_e': params.cost.gamma_e_g_per_kj, 'soc0': soc0, 'model': model})
    ident = {'v': KEY_VERSION, 'route': route[2], 'vehicle': vehicle_id, 'data': data,
             'grid': g_id, 'formulation': formulation, 'soc0': soc0, 'model': model,
             'substeps': substeps, 'plan_defaults': _plan_defaults()}
    key = hashlib.sha256(json.dumps(ident, sort_keys=True, default=str).encode()).hexdigest()
    return Job(key=key[:20], labels=labels, cycle=route[1], vehicle_data=data,
               vehicle_source=source, grid=g_arg, formulation=formulation, soc0=soc0,
               model=model, substeps=substeps)


def _check_model(key: str, m: Any) -> str:
    if m not in _MODELS:
        raise SpecError(key, m, f'expected one of {", ".join(_MODELS)}')
    return str(m)


def _check_formulation(key: str, f: Any) -> str:
    if not isinstance(f, str) or not f:
        raise SpecError(key, f, 'expected a formulation name')
    if not _has_formulation():
        raise SpecError(key, f, 'this version of plan_route takes no formulation argument')
    return f


def _soc0(key: str, v: Any) -> float:
    x = _number(key, v)
    if not 0.0 < x < 1.0:
        raise SpecError(key, v, 'an initial SoC is a fraction in (0, 1)')
    return x


def _gamma(key: str, v: Any) -> float:
    x = _number(key, v)
    if x < 0:
        raise SpecError(key, v, 'Gamma_e (g/kJ) must not be negative')
    return x


def _product_jobs(data: Mapping[str, Any], routes: _Routes, vehicles: _Vehicles,
                  substeps: int) -> list[Job]:
    if 'routes' not in data:
        raise SpecError('routes', _MISSING, "missing: name the routes (or give 'jobs')")
    route_list = [r for entry in _list(data, 'routes') for r in routes.expand('routes', entry)]
    vehicle_list = [(v if v is not None else 'default', vehicles.load('vehicles', v))
                    for v in _list(data, 'vehicles', ['default'])]
    over = data.get('overrides', {})
    if not isinstance(over, Mapping):
        raise SpecError('overrides', over, 'expected a mapping of dotted vehicle keys to lists')
    override_axes = []
    for dotted, values in over.items():
        if dotted == _GAMMA_KEY and 'gamma_e' in data:
            raise SpecError(f'overrides.{dotted}', values, "sweep Gamma_e with 'gamma_e' only")
        vals = _list(over, dotted, label=f'overrides.{dotted}')
        override_axes.append([(str(dotted), v) for v in vals])
    grids = [_grid_choice('cases', c) for c in _list(data, 'cases')] + \
        [_grid_choice('grids', g) for g in _list(data, 'grids')]
    if not grids:
        grids = [_grid_choice('cases', 2)]
    forms = [_check_formulation('formulations', f) for f in _list(data, 'formulations')] \
        or [None]
    gammas = [_gamma('gamma_e', g) for g in _list(data, 'gamma_e')] or [None]
    socs = [_soc0('soc0', s) for s in _list(data, 'soc0', [0.6])]
    models = [_check_model('models', m) for m in _list(data, 'models', ['exact'])]
    jobs = []
    for route, (vlabel, vehicle), *rest in itertools.product(
            route_list, vehicle_list, *override_axes, grids, forms, gammas, socs, models):
        overrides = list(rest[:len(override_axes)])
        grid, form, gamma, soc0, model = rest[len(override_axes):]
        jobs.append(_make_job(route, 'vehicles', vehicle, str(vlabel), overrides, grid, form,
                              gamma, soc0, model, substeps))
    return jobs


def _explicit_jobs(data: Mapping[str, Any], routes: _Routes, vehicles: _Vehicles,
                   substeps: int) -> list[Job]:
    entries = _list(data, 'jobs')
    jobs = []
    for i, entry in enumerate(entries):
        where = f'jobs[{i}]'
        if not isinstance(entry, Mapping):
            raise SpecError(where, entry, 'expected a mapping (route, model, soc0, ...)')
        for k in entry:
            if k not in JOB_KEYS and '.' not in str(k):
                raise SpecError(f'{where}.{k}', entry[k], 'unknown key (expected one of '
                                f'{", ".join(JOB_KEYS)} or a dotted vehicle key)')
        if 'route' not in entry:
            raise SpecError(f'{where}.route', _MISSING, 'missing: every job names its route')
        if 'case' in entry and 'grid' in entry:
            raise SpecError(f'{where}.grid', entry['grid'], "give 'case' or 'grid', not both")
        found = routes.expand(f'{where}.route', entry['route'])
        if len(found) != 1:
            raise SpecError(f'{where}.route', entry['route'], 'a job drives one route, not a '
                            'folder')
        v = entry.get('vehicle', 'default')
        vehicle = vehicles.load(f'{where}.vehicle', v)
        overrides = [(str(k), val) for k, val in entry.items() if '.' in str(k)]
        if any(d == _GAMMA_KEY for d, _ in overrides) and 'gamma_e' in entry:
            raise SpecError(f'{where}.{_GAMMA_KEY}', entry[_GAMMA_KEY], "give 'gamma_e' only")
        grid = _grid_choice(f'{where}.grid' if 'grid' in entry else f'{where}.case',
                            entry.get('grid', entry.get('case', 2)))
        form = _check_formulation(f'{where}.formulation', entry['formulation']) \
            if 'formulation' in entry else None
        gamma = _gamma(f'{where}.gamma_e', entry['gamma_e']) if 'gamma_e' in entry else None
        soc0 = _soc0(f'{where}.soc0', entry.get('soc0', 0.6))
        model = _check_model(f'{where}.model', entry.get('model', 'exact'))
        try:
            jobs.append(_make_job(found[0], f'{where}.vehicle', vehicle, str(v), overrides,
                                  grid, form, gamma, soc0, model, substeps))
        except SpecError as exc:
            key = exc.key.replace('overrides.', f'{where}.') if exc.key.startswith(
                'overrides.') else exc.key
            raise SpecError(key, exc.value, exc.reason) from exc
    return jobs
