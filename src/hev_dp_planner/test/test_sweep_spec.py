"""hev-sweep's study file without a cluster: expansion, job keys, bad specs (exit 2).

The sweeps themselves (a real Dask LocalCluster) are in the workspace's tests/test_sweep.py.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml

from hev_dp_planner.studies import sweep
from hev_dp_planner.studies.sweep_spec import SpecError, load_spec, spec_from_dict
from hev_sim_node.model.params import default_vehicle_path


def _route(path: Path, cruise_kmh: float = 40.0, duration_s: int = 40) -> Path:
    rows = [f'{t},{cruise_kmh * min(t, duration_s - t, 10) / 10:.3f}'
            for t in range(duration_s + 1)]
    path.write_text('time_s,speed_kmh\n' + '\n'.join(rows) + '\n')
    return path


@pytest.fixture()
def folder(tmp_path: Path) -> Path:
    (tmp_path / 'fleet').mkdir()
    _route(tmp_path / 'fleet' / 'a.csv')
    _route(tmp_path / 'fleet' / 'b.csv', 50.0)
    _route(tmp_path / 'r.csv')
    return tmp_path


def _spec(folder: Path, text: str) -> Path:
    path = folder / 'spec.yaml'
    path.write_text(text)
    return path


def test_product_of_every_axis(folder):
    spec = load_spec(_spec(folder, """
name: study
routes: [r.csv, fleet]
overrides: {battery.capacity_ah: [4, 8]}
cases: [1]
grids: [{case: 2, dx_soc: 0.02}]
gamma_e: [0.0129, 0.05]
soc0: [0.6]
models: [exact, baseline]
"""))
    assert len(spec.jobs) == 3 * 2 * 2 * 2 * 2
    assert spec.swept == ('route', 'battery.capacity_ah', 'grid', 'gamma_e', 'model')
    assert spec.heatmap == ('route', 'battery.capacity_ah')
    assert {j.labels['route'] for j in spec.jobs} == {'r.csv', 'fleet/a.csv', 'fleet/b.csv'}
    assert {j.labels['grid'] for j in spec.jobs} == {'case 1', 'case 2, dx_soc 0.02'}
    job = next(j for j in spec.jobs if j.labels['battery.capacity_ah'] == 8
               and j.labels['gamma_e'] == 0.05)
    assert job.vehicle_data['battery']['capacity_ah'] == 8
    assert job.vehicle_data['cost']['gamma_e_g_per_kj'] == 0.05
    assert len({j.key for j in spec.jobs}) == len(spec.jobs)
    # no formulation in the spec: plan_route is called without one
    assert all('formulation' not in j.plan_kwargs() for j in spec.jobs)


def test_explicit_jobs_and_defaults(folder):
    spec = spec_from_dict({'jobs': [{'route': 'r.csv'},
                                    {'route': 'nedc', 'model': 'baseline', 'soc0': 0.5,
                                     'battery.capacity_ah': 5.0, 'case': 1}]}, base=folder)
    a, b = spec.jobs
    assert (a.grid, a.model, a.soc0) == (2, 'exact', 0.6)
    assert (b.grid, b.model, b.soc0) == (1, 'baseline', 0.5)
    assert b.vehicle_data['battery']['capacity_ah'] == 5.0
    assert b.labels['route'] == 'nedc'


def test_key_hashes_file_contents(folder):
    path = _spec(folder, 'routes: [r.csv]\ncases: [1]\n')
    key = load_spec(path).jobs[0].key
    assert load_spec(path).jobs[0].key == key          # the same inputs, the same key
    _route(folder / 'r.csv', cruise_kmh=41.0)           # same name, other contents
    assert load_spec(path).jobs[0].key != key
    # the vehicle file and the fits file it names are inputs too
    default = default_vehicle_path()
    data = yaml.safe_load(default.read_text())
    fits = folder / 'fits.json'
    shutil.copy(default.parent / data['fits_file'], fits)
    data['fits_file'] = 'fits.json'
    (folder / 'car.yaml').write_text(yaml.safe_dump(data))
    path = _spec(folder, 'routes: [r.csv]\ncases: [1]\nvehicles: [car.yaml]\n')
    keys = [load_spec(path).jobs[0].key]
    fits.write_text(fits.read_text() + '\n')
    keys.append(load_spec(path).jobs[0].key)
    data['vehicle']['mass_kg'] += 1.0
    (folder / 'car.yaml').write_text(yaml.safe_dump(data))
    keys.append(load_spec(path).jobs[0].key)
    assert len(set(keys)) == 3 and key not in keys


def test_duplicate_jobs_run_once(folder):
    spec = spec_from_dict({'routes': ['r.csv', 'r.csv'], 'soc0': [0.6, 0.6]}, base=folder)
    assert len(spec.jobs) == 1


@pytest.mark.parametrize('text, key, value', [
    ('routes: [r.csv]\nmodel: [exact]\n', 'model', 'exact'),                     # unknown key
    ('routes: [r.csv]\nsoc0: []\n', 'soc0', '[]'),                               # empty list
    ('routes: []\n', 'routes', '[]'),
    ('routes: [r.csv, missing.csv]\n', 'routes', 'missing.csv'),               # does not load
    ('routes: [no_such_cycle]\n', 'routes', 'no_such_cycle'),
    ('routes: [empty]\n', 'routes', 'empty'),                                   # empty folder
    ('routes: [r.csv]\noverrides: {battery.capacity_ahh: [4]}\n',
     'overrides.battery.capacity_ahh', 'capacity_ahh'),
    ('routes: [r.csv]\noverrides: {battery.capacity_ah: [4, -1]}\n',
     'overrides.battery.capacity_ah', '-1'),
    ('routes: [r.csv]\noverrides: {battery.capacity_ah: []}\n',
     'overrides.battery.capacity_ah', '[]'),
    ('routes: [r.csv]\nmodels: [exact, fast]\n', 'models', 'fast'),
    ('routes: [r.csv]\ncases: [7]\n', 'cases', '7'),
    ('routes: [r.csv]\ngrids: [{case: 2, dx_soc: 0}]\n', 'grids.dx_soc', '0'),
    ('routes: [r.csv]\ngrids: [{case: 2, dx_soc: 5}]\n', 'grids', 'dx_soc'),
    ('routes: [r.csv]\ngrids: [{case: 2, dxsoc: 0.1}]\n', 'grids.dxsoc', '0.1'),
    ('routes: [r.csv]\nsoc0: [1.5]\n', 'soc0', '1.5'),
    ('routes: [r.csv]\ngamma_e: [-1]\n', 'gamma_e', '-1'),
    ('routes: [r.csv]\nvehicles: [nope.yaml]\n', 'vehicles', 'nope.yaml'),
    ('routes: [r.csv]\nheatmap: [soc0, nothing]\n', 'heatmap', 'nothing'),
    ('routes: [r.csv]\njobs: [{route: r.csv}]\n', 'routes', 'r.csv'),
    ('jobs: [{route: r.csv, speed: 3}]\n', 'jobs[0].speed', '3'),
    ('jobs: [{route: r.csv, battery.capacity_ah: 0}]\n', 'jobs[0].battery.capacity_ah', '0'),
    ('[1, 2]\n', 'spec', ''),
])
def test_bad_spec_one_line_exit_2(folder, capsys, text, key, value):
    (folder / 'empty').mkdir(exist_ok=True)
    path = _spec(folder, text)
    with pytest.raises(SpecError) as info:
        load_spec(path)
    assert info.value.key == key, str(info.value)
    assert value in str(info.value)
    assert sweep.main([str(path), '--out', str(folder / 'out'), '--quiet']) == 2
    err = capsys.readouterr().err.strip().split('\n')
    assert len(err) == 1 and err[0].startswith('hev-sweep: error: ') and key in err[0], err
    assert not (folder / 'out').exists()                 # nothing written, nothing started


def test_bad_options_exit_2(folder, capsys):
    path = _spec(folder, 'routes: [r.csv]\n')
    for argv in (['--workers', '0'], ['--scheduler', 'localhost:8786'],
                 ['--scheduler', 'tcp://127.0.0.1:1', '--workers', '2']):
        assert sweep.main([str(path), '--quiet', '--out', str(folder / 'o'), *argv]) == 2
        err = capsys.readouterr().err.strip().split('\n')
        assert len(err) == 1 and err[0].startswith('hev-sweep: error: --'), err


def test_formulations_need_a_plan_route_that_takes_them(folder):
    import inspect

    from hev_dp_planner.plan.planning import plan_route
    takes = 'formulation' in inspect.signature(plan_route).parameters
    data = {'routes': ['r.csv'], 'formulations': ['paper']}
    if takes:
        job = spec_from_dict(data, base=folder).jobs[0]
        assert job.plan_kwargs()['formulation'] == 'paper'
        assert job.labels['formulation'] == 'paper'
    else:
        with pytest.raises(SpecError, match='formulations'):
            spec_from_dict(data, base=folder)
