"""``hev-compare`` on bags the suite records itself, without ROS.

The runs are the closed loop of the node graph in pure Python: the DP planner
(:func:`hev_dp_planner.plan.planning.plan_route`,
:class:`~hev_dp_planner.control.planner_core.PlannerCore`)
and the plant (:class:`~hev_sim_node.plant.plant_core.PlantCore`) exchange records as the nodes do,
and every message the recorder would see is written with :class:`BagWriterSession`. Other
bags are written record by record (known numbers), or broken on purpose.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from hev_msgs_py.schemas import PLAN_COLUMNS, Mode, PlannedTrajectory, PlantState, clutches_of
from hev_msgs_py.schemas import PowertrainCommand
from hev_msgs_py.topics import Topics
from hev_sim_node.analysis import compare
from hev_sim_node.bag import bagio
from hev_sim_node.bag.bagio import (
    BOOL,
    CLOCK,
    FLOAT64,
    FLOAT64_MULTI_ARRAY,
    BagWriterSession,
    read_bag,
    record_cdr,
    value_cdr,
)
from hev_sim_node.model.cycles import DriveCycle, get_cycle
from hev_sim_node.model.dynamics import BaselineModel, PowertrainModel
from hev_sim_node.model.params import RPM_TO_RAD_S, load_vehicle_params
from hev_sim_node.plant.plant_core import PlantCore

NS = '/hev'
T0_NS = 1_000_000_000
ROUTE_STEPS = 200
#: the tolerances the end-to-end test of the graph states for the plant against the route
SPEED_RMS_BOUND_M_S = 0.15
SPEED_MAX_BOUND_M_S = 1.0


def _topics(bag: BagWriterSession, ns: str = NS) -> None:
    for row in Topics(ns).table():
        bag.add_topic(row.topic, row.msg_type)


def _publish_state(bag: BagWriterSession, msg: PlantState, ns: str = NS) -> None:
    t_ns = int(round(msg.time_s * 1e9))
    bag.write('/clock', value_cdr(CLOCK, t_ns), T0_NS + t_ns)
    bag.write(f'{ns}/state', record_cdr(msg), T0_NS + t_ns)
    bag.write(f'{ns}/soc', value_cdr(FLOAT64, msg.soc), T0_NS + t_ns)
    bag.write(f'{ns}/speed', value_cdr(FLOAT64, msg.v_m_s), T0_NS + t_ns)


def simulate_to_bag(path: Path, cycle: DriveCycle, model: str, soc0: float = 0.6) -> None:
    """The node graph's closed loop on ``cycle`` without ROS, recorded as the recorder does:
    the plan once, then per step the command and the plant's ten sub-step states."""
    from hev_dp_planner.control.planner_core import PlannerCore, plan_message
    from hev_dp_planner.plan.planning import plan_route

    params = load_vehicle_params()
    plan = plan_route(params, cycle, 2, model, soc0)
    planner = PlannerCore(plan)
    core = PlantCore(params, cycle, soc0=soc0, substeps=10)
    with BagWriterSession(path, custom_data={bagio.NAMESPACE_KEY: NS}) as bag:
        _topics(bag)
        bag.write(f'{NS}/plan', record_cdr(plan_message(plan)), T0_NS)
        _publish_state(bag, core.state_message())
        while not core.done:
            state = core.state_message()
            cmd = planner.command(state)
            assert cmd is not None
            bag.write(f'{NS}/command', record_cdr(cmd),
                      T0_NS + int(round(state.time_s * 1e9)) + 1)
            assert core.offer(cmd) is None
            core.begin_step()
            for s, f in zip(core.advance_step(), core.substep_flows):
                _publish_state(bag, core.state_message_for(s, f))
        bag.write(f'{NS}/route_done', value_cdr(BOOL, True), T0_NS + int(core.n_steps * 1e9) + 2)


@pytest.fixture(scope='module')
def route() -> DriveCycle:
    """The first 200 s of the Japanese 10-15 mode: idle, two hills, a cruise at 40 km/h."""
    c = get_cycle('japan_10_15')
    return DriveCycle('j1015_head', c.time_s[:ROUTE_STEPS + 1], c.speed_m_s[:ROUTE_STEPS + 1])


@pytest.fixture(scope='module')
def route_csv(route: DriveCycle, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp('route') / 'j1015_head.csv'
    rows = '\n'.join(f'{t:g},{v:.9f}' for t, v in zip(route.time_s, route.speed_m_s))
    path.write_text('# first 200 s of the Japanese 10-15 mode\ntime_s,speed_mps\n' + rows + '\n')
    return path


@pytest.fixture(scope='module')
def bags(route: DriveCycle, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp('bags')
    out = {}
    for model in ('exact', 'baseline'):
        out[model] = root / model
        simulate_to_bag(out[model], route, model)
    return out


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    lines = err.strip('\n').split('\n')
    assert len(lines) == 1, err
    assert lines[0].startswith('hev-compare: error: '), err
    return lines[0]


# -------------------------------------------------------------------------------------------
# two simulated runs, exact and baseline


@pytest.fixture(scope='module')
def two_run_report(bags: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp('report') / 'report'
    assert compare.main([str(bags['exact']), str(bags['baseline']), '--out', str(out)]) == 0
    return out


def test_report_numbers_are_those_of_the_bags(bags, route, two_run_report):
    metrics = json.loads((two_run_report / 'metrics.json').read_text())
    params = load_vehicle_params()
    report = (two_run_report / 'report.md').read_text()
    finals = {}
    for entry, model in zip(metrics['runs'], ('exact', 'baseline')):
        assert entry['label'] == model and entry['model'] == model and entry['case_code'] == 2
        m = entry['metrics']
        states = read_bag(bags[model], topics=['state'])['state'].records
        last = states[-1]
        finals[model] = last
        assert m['fuel_g'] == last.fuel_g > 5.0
        assert m['soc_final'] == last.soc and m['soc_initial'] == 0.6
        assert m['clutch_loss_j'] == last.clutch_loss_j
        assert m['soc_change'] == pytest.approx(last.soc - 0.6, abs=1e-15)
        assert m['terminal_violation'] == pytest.approx(max(0.0, abs(last.soc - 0.6) - 0.005))
        # distance: the plant's speed integrated, within 1 % of the route's own distance
        assert m['distance_km'] * 1000.0 == pytest.approx(route.distance_m, rel=0.01)
        litres = last.fuel_g / params.cost.fuel_density_g_per_l
        assert m['km_per_l'] == pytest.approx(m['distance_km'] / litres, rel=1e-12)
        assert m['speed_rms_error_m_s'] < SPEED_RMS_BOUND_M_S
        assert m['speed_max_error_m_s'] < SPEED_MAX_BOUND_M_S
        modes = [int(s.mode) for s in states]
        assert m['mode_switches'] == sum(a != b for a, b in zip(modes, modes[1:])) >= 2
        assert m['missed_commands'] == 0 and m['rejected_commands'] == 0
        assert m['commands_recorded'] == ROUTE_STEPS
        assert m['n_states'] == 10 * ROUTE_STEPS + 1
        assert sum(m['time_in_mode_s'].values()) == pytest.approx(ROUTE_STEPS)
        assert m['engine_samples'] > 0
        assert 0.0 <= m['engine_rms_error_rpm'] <= m['engine_max_error_rpm'] < 2000.0
    diff = metrics['difference_b_minus_a']
    assert diff['fuel_g'] == pytest.approx(finals['baseline'].fuel_g - finals['exact'].fuel_g)
    row = (f"| fuel (g) | {finals['exact'].fuel_g:.2f} | {finals['baseline'].fuel_g:.2f} | "
           f"{finals['baseline'].fuel_g - finals['exact'].fuel_g:.2f} |")
    assert row in report
    assert '# Run comparison: exact (A) and baseline (B)' in report
    for name in ('speed', 'engine_speed', 'torques', 'modes', 'soc', 'fuel',
                 'demand_exact_ev', 'demand_exact_split', 'demand_baseline_split'):
        png = two_run_report / f'{name}.png'
        assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and png.stat().st_size > 10_000
        assert f']({name}.png)' in report


def test_demand_torques_are_the_model_inversion(bags):
    """Every step of the analysis against the model's own demand-torque inversion
    (:meth:`PowertrainModel.demand_torques`) and its forward dynamics: the exact torques
    realise the route acceleration and the planned engine transient (model-notes check 4)."""
    params = load_vehicle_params()
    run = compare.load_run(bags['exact'])
    d = compare.demand_analysis(run, params)
    assert d.steps_left_out == 1 and d.time_s.size == ROUTE_STEPS - 1
    model, base = PowertrainModel(params), BaselineModel(params)
    dl = params.driveline
    r_tire = params.body.tire_radius_m
    tau_e_plan = run.plan_column('tau_e_nm')
    seen = set()
    for k in range(d.time_s.size):
        mode = Mode(int(d.mode[k]))
        v, a = float(d.v_m_s[k]), float(d.a_m_s2[k])
        eta = dl.efficiency_b_eta if not d.regenerating[k] else 1.0 / dl.efficiency_b_eta
        big_a = dl.eps2 * model.g_rf * eta                 # A of eq. (21)
        tau_e = float(tau_e_plan[k]) if mode != Mode.EV else 0.0
        dwe = float(d.domega_e_rad_s2[k]) if mode == Mode.SPLIT else 0.0
        dem = model.demand_torques(mode, v, a, tau_e_nm=tau_e, domega_ed_rad_s2=dwe)
        bdem = base.demand_torques(mode, v, a, tau_e_nm=tau_e)
        if float(dem.tau_b_nm) > 0.0 or float(bdem.tau_b_nm) > 0.0:
            continue                                       # the brake takes part: skip
        seen.add(mode)
        # the 1-D demand is the torque the driveline delivers to the wheels, eq. (1)
        assert d.baseline_nm[k] == pytest.approx(float(bdem.tau_drive_nm), abs=1e-9)
        # the exact demand is what the machines deliver, referred to the wheels
        ring = big_a * float(dem.tau_m_nm)
        if mode == Mode.PARALLEL:
            ring += model.g_rf * eta * model.k * tau_e     # B k tau_e, eq. (28a)
        if mode == Mode.SPLIT:
            ring += model.g_rf * eta * model.k * tau_e     # b22 tau_e, eq. (29a)
            t1 = tau_e + (1 + dl.eps1) * float(dem.tau_g_nm)
            assert d.engine_exact_nm[k] == pytest.approx(t1, abs=1e-9)
            # forward dynamics (29a) with these torques: the planned transient and the route
            dwe_fwd, dv_fwd = model.accelerations(mode, float(d.omega_e_rad_s[k]), v, tau_e,
                                                  float(dem.tau_g_nm), float(dem.tau_m_nm), 0.0,
                                                  moving=v > 0 or a > 0)
            assert float(dwe_fwd) == pytest.approx(dwe, abs=1e-9)
            assert float(dv_fwd) == pytest.approx(a, abs=1e-9)
        assert d.exact_nm[k] == pytest.approx(ring * r_tire, abs=1e-9)
    assert seen == {Mode.EV, Mode.PARALLEL, Mode.SPLIT}


def test_demand_tables_show_the_engine_transient(bags):
    params = load_vehicle_params()
    d = compare.demand_analysis(compare.load_run(bags['exact']), params)
    split = d.mode == Mode.SPLIT
    prev_off = np.flatnonzero(split & (np.concatenate([[Mode.EV], d.mode[:-1]]) == Mode.EV))
    assert prev_off.size >= 1                                 # engine starts in the plan
    k = int(prev_off[0])
    # starting from rest within one step: dw_e/dt = w_e / dt
    assert d.domega_e_rad_s2[k] == pytest.approx(d.omega_e_rad_s[k] / 1.0)
    a11 = PowertrainModel(params).split_matrix()[0, 0]
    assert d.engine_inertia_nm[k] == pytest.approx(a11 * d.domega_e_rad_s2[k])
    assert np.all(np.isnan(d.domega_e_rad_s2[~split]))
    top = d.largest_engine(3)
    assert abs(top[0].exact_nm) == pytest.approx(float(np.nanmax(np.abs(d.engine_exact_nm))))
    assert top[0].baseline_nm == 0.0 and top[0].difference_pct == pytest.approx(100.0)
    ev = d.largest(Mode.EV, 4)
    diffs = [abs(r.difference_nm) for r in ev]
    assert diffs == sorted(diffs, reverse=True)
    assert sum(r.steps_alike for r in d.largest(Mode.EV, 10_000)) == int(np.sum(d.mode == 0))
    s = d.summary(Mode.SPLIT)
    assert s.steps == int(split.sum())
    assert s.max_abs_difference_nm == pytest.approx(float(np.max(np.abs(d.difference_nm[split]))))


def test_one_bag_summarises_that_run(bags, tmp_path, capsys):
    out = tmp_path / 'one'
    assert compare.main([str(bags['baseline']), '--out', str(out)]) == 0
    assert 'hev-compare: report' in capsys.readouterr().out
    report = (out / 'report.md').read_text()
    assert report.startswith('# Run report: baseline\n')
    assert 'B - A' not in report
    metrics = json.loads((out / 'metrics.json').read_text())
    assert len(metrics['runs']) == 1 and 'difference_b_minus_a' not in metrics


def test_route_option_tracks_the_given_route(bags, route_csv, tmp_path):
    out = tmp_path / 'route'
    assert compare.main([str(bags['exact']), '--out', str(out), '--route', str(route_csv)]) == 0
    metrics = json.loads((out / 'metrics.json').read_text())['runs'][0]
    assert metrics['route'] == 'route j1015_head'
    assert metrics['demand_torque']['steps_left_out'] == 0
    assert metrics['metrics']['speed_rms_error_m_s'] < SPEED_RMS_BOUND_M_S
    # another route: reported as a mismatch, and the speed error shows it
    out2 = tmp_path / 'other'
    assert compare.main([str(bags['exact']), '--out', str(out2), '--route', 'nedc']) == 0
    report = (out2 / 'report.md').read_text()
    assert 'differs from the plan\'s route' in report
    assert json.loads((out2 / 'metrics.json').read_text())['runs'][0]['metrics'][
        'speed_max_error_m_s'] > 2.0


def test_bag_of_another_recorder(bags, tmp_path):
    """The run as another machine records it (a plain rosbags Writer: no custom_data, another
    namespace, sqlite3, no route_done): the same metrics."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    foreign = tmp_path / 'car_7_run'
    ts = bagio.jazzy_typestore()
    writer = Writer(foreign, version=9, storage_plugin=StoragePlugin.SQLITE3)
    conns = {}
    with writer:
        for msg in bagio.iter_messages(bags['exact']):
            if msg.topic.endswith('/route_done'):
                continue
            topic = msg.topic.replace(NS + '/', '/car_7/')
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msg.msgtype, typestore=ts)
            writer.write(conns[topic], msg.timestamp_ns, msg.data)
    ours = compare.compare_bags([bags['exact']])
    theirs = compare.compare_bags([foreign])
    assert theirs.runs[0].namespace == '/car_7' and theirs.runs[0].storage == 'sqlite3'
    assert theirs.metrics[0] == ours.metrics[0]
    np.testing.assert_array_equal(theirs.demand[0].exact_nm, ours.demand[0].exact_nm)


# -------------------------------------------------------------------------------------------
# a run written record by record: every metric has a known value


def _state(k: int, **kw) -> PlantState:
    mode = kw.pop('mode', Mode.EV)
    c1, c2 = clutches_of(mode)
    fields = dict(time_s=0.5 * k, v_m_s=1.0 * k, omega_e_rad_s=0.0, omega_g_rad_s=0.0,
                  omega_m_rad_s=0.0, tau_e_nm=0.0, tau_g_nm=0.0, tau_m_nm=10.0, tau_b_nm=0.0,
                  soc=0.6, p_batt_w=0.0, fuel_rate_g_s=0.0, fuel_g=0.0, mode=mode, u_c1=c1,
                  u_c2=c2, clutch_loss_j=0.0, step_index=k // 2, rejected_commands=0,
                  missed_commands=0, rejected_bad_schema=0, rejected_nonfinite=0,
                  rejected_bad_clutch=0, rejected_torque_limit=0, rejected_stale_step=0)
    fields.update(kw)
    return PlantState(**fields)


def _scripted_plan(model_code: int = 0) -> PlannedTrajectory:
    # 4 steps of 1 s: EV, split (engine to 1500 rpm), split (2000 rpm), parallel
    w = np.array([0.0, 1500.0, 2000.0, 3000.0]) * RPM_TO_RAD_S
    return PlannedTrajectory.from_columns(
        dt_s=1.0, case_code=2, model_code=model_code, soc0=0.6, total_cost_g=3.5,
        time_s=np.arange(4.0), mode=np.array([0.0, 2.0, 2.0, 1.0]), tau_e_nm=np.full(4, 50.0),
        omega_e_rad_s=w, tau_m_nm=np.zeros(4), tau_g_nm=np.zeros(4), tau_b_nm=np.zeros(4),
        soc=np.full(4, 0.6), cost_g=np.array([0.0, 1.0, 1.0, 1.5]),
        v_m_s=np.arange(4.0) * 2.0)


def _scripted_states() -> list[PlantState]:
    """Speeds 0.1 m/s above the route (v = 2t), engine 100 rpm below the plan at the step
    ends, SoC down to 0.59, two plastic engagements, rejections of three kinds."""
    rpm = RPM_TO_RAD_S
    s = [_state(0, v_m_s=0.0)]
    s.append(_state(1, v_m_s=1.1, fuel_g=0.0))
    s.append(_state(2, v_m_s=2.1, mode=Mode.EV, soc=0.598))                    # end of step 0
    s.append(_state(3, v_m_s=3.1, mode=Mode.SPLIT, omega_e_rad_s=800 * rpm, fuel_g=0.5,
                    clutch_loss_j=20.0, rejected_commands=1, rejected_nonfinite=1))
    s.append(_state(4, v_m_s=4.1, mode=Mode.SPLIT, omega_e_rad_s=1400 * rpm, fuel_g=1.0,
                    clutch_loss_j=20.0, rejected_commands=1, rejected_nonfinite=1))  # step 1
    s.append(_state(5, v_m_s=5.1, mode=Mode.SPLIT, omega_e_rad_s=1700 * rpm, fuel_g=1.5,
                    clutch_loss_j=20.0, rejected_commands=1, rejected_nonfinite=1))
    s.append(_state(6, v_m_s=6.1, mode=Mode.SPLIT, omega_e_rad_s=1900 * rpm, fuel_g=2.0,
                    clutch_loss_j=20.0, rejected_commands=2, rejected_nonfinite=1,
                    rejected_stale_step=1, missed_commands=1))                      # step 2
    s.append(_state(7, v_m_s=6.6, mode=Mode.PARALLEL, omega_e_rad_s=2500 * rpm, fuel_g=2.6,
                    clutch_loss_j=55.0, rejected_commands=4, rejected_nonfinite=1,
                    rejected_stale_step=1, rejected_bad_clutch=2, missed_commands=1,
                    soc=0.59))
    return s


def _write_scripted(path: Path, states=None, plan=None, duplicate: int | None = 4) -> None:
    states = _scripted_states() if states is None else states
    with BagWriterSession(path, storage='sqlite3') as bag:
        _topics(bag)
        if plan is not False:
            bag.write(f'{NS}/plan', record_cdr(plan or _scripted_plan()), T0_NS)
        for i, s in enumerate(states):
            _publish_state(bag, s)
            if i == duplicate:       # the plant offers the state again while it waits
                bag.write(f'{NS}/state', record_cdr(s), T0_NS + int(s.time_s * 1e9) + 5)
            if i % 2 == 0 and i < len(states) - 1:
                cmd = PowertrainCommand.for_mode(
                    Mode.SPLIT if i in (2, 4) else Mode.EV, step_index=i // 2,
                    omega_e_ref_rad_s=(1500.0 if i == 2 else 2000.0) * RPM_TO_RAD_S)
                bag.write(f'{NS}/command', record_cdr(cmd), T0_NS + int(s.time_s * 1e9) + 1)


def test_scripted_run_metrics(tmp_path):
    bag = tmp_path / 'scripted'
    _write_scripted(bag)
    run = compare.load_run(bag)
    assert run.n_state_messages == 9 and run.state['time_s'].size == 8   # duplicate dropped
    assert run.model == 'exact' and run.label == 'exact'
    m = compare.run_metrics(run, load_vehicle_params())
    # route from the plan: v = 2 t up to t = 3 s (start of the last step); plant 0.1 above
    # except at t = 0 (0.0) and t = 3.5 s (outside the plan's route, left out)
    err = np.array([0.0] + [0.1] * 6)
    assert m.speed_rms_error_m_s == pytest.approx(float(np.sqrt(np.mean(err ** 2))))
    assert m.speed_max_error_m_s == pytest.approx(0.1)
    # engine: end of step 1 (t = 2 s, 1400 vs 1500 rpm), step 2 (t = 3 s, 1900 vs 2000 rpm)
    assert m.engine_samples == 2
    assert m.engine_rms_error_rpm == pytest.approx(100.0)
    assert m.engine_max_error_rpm == pytest.approx(100.0)
    assert m.engine_ref_samples == 2 and m.engine_ref_rms_error_rpm == pytest.approx(100.0)
    assert m.mode_agreement == pytest.approx(1.0)                # steps 0, 1, 2 as planned
    assert m.fuel_g == 2.6 and m.clutch_loss_j == 55.0
    # eq. (33) with the constant U_o: fuel + Gamma_e U_o Q_b (SoC_0 - SoC_N)
    p = load_vehicle_params()
    electric_j = p.battery.open_circuit_voltage_v * p.battery.capacity_ah * 3600.0 * 0.01
    assert m.equivalent_cost_g == pytest.approx(2.6 + p.cost.gamma_e_g_per_kj * electric_j
                                                / 1000.0, rel=1e-9)
    assert m.soc_final == 0.59 and m.soc_change == pytest.approx(-0.01)
    assert m.terminal_violation == pytest.approx(0.005)
    assert m.mode_switches == 2 and m.plan_mode_switches == 2
    assert m.time_in_mode_s == {'EV': 1.0, 'parallel': 0.5, 'power-split': 2.0}
    assert m.missed_commands == 1 and m.rejected_commands == 4
    assert m.rejected_by_reason == {'rejected_bad_schema': 0, 'rejected_nonfinite': 1,
                                    'rejected_bad_clutch': 2, 'rejected_torque_limit': 0,
                                    'rejected_stale_step': 1}
    assert m.distance_km == pytest.approx(float(np.trapezoid(
        [s.v_m_s for s in _scripted_states()], [s.time_s for s in _scripted_states()])) / 1000)
    assert m.commands_recorded == 4 and m.plan_total_cost_g == 3.5


def test_scripted_report_shows_the_violation(tmp_path):
    bag = tmp_path / 'scripted'
    _write_scripted(bag)
    out = tmp_path / 'r'
    assert compare.main([str(bag), '--out', str(out)]) == 0
    report = (out / 'report.md').read_text()
    assert '| terminal-window violation (beyond +-0.005) | 0.0050 |' in report
    assert '|   rejected_bad_clutch | 2 |' in report
    assert 'No step of the plan is in EV mode.' not in report
    assert '| missed commands | 1 |' in report


def test_same_model_twice_is_labelled_a_and_b(tmp_path):
    a, b = tmp_path / 'a', tmp_path / 'b'
    _write_scripted(a)
    _write_scripted(b, plan=_scripted_plan(model_code=7))
    c = compare.compare_bags([a, a])
    assert [r.label for r in c.runs] == ['A', 'B']
    c2 = compare.compare_bags([a, b])
    assert [r.label for r in c2.runs] == ['exact', 'model code 7']


def test_three_bags_side_by_side(bags, tmp_path):
    """Two or more bags: every run in the tables and figures, the differences to the first
    (B - A, C - A); the two-bag report keeps its B - A column."""
    out = tmp_path / 'three'
    assert compare.main([str(bags['exact']), str(bags['baseline']), str(bags['exact']),
                         '--out', str(out)]) == 0
    metrics = json.loads((out / 'metrics.json').read_text())
    assert [r['label'] for r in metrics['runs']] == ['A', 'B', 'C']    # a model twice
    diff = metrics['difference_to_first']
    assert set(diff) == {'B', 'C'}
    fuel = [r['metrics']['fuel_g'] for r in metrics['runs']]
    assert diff['B']['fuel_g'] == pytest.approx(fuel[1] - fuel[0])
    assert diff['C']['fuel_g'] == 0.0
    assert metrics['difference_b_minus_a'] == diff['B']
    report = (out / 'report.md').read_text()
    assert report.startswith('# Run comparison: A (A), B (B) and C (C)')
    assert '| metric | A | B | C | B - A | C - A |' in report
    row = next(line for line in report.splitlines() if line.startswith('| fuel (g) |'))
    assert row.count('|') == 7 and row.rstrip().endswith('| 0.00 |'), row
    for name in ('speed.png', 'soc.png', 'fuel.png', 'modes.png', 'engine_speed.png'):
        assert (out / name).stat().st_size > 0
    c = compare.compare_bags([bags['exact'], bags['baseline'], bags['exact'], bags['baseline']])
    assert [r.label for r in c.runs] == ['A', 'B', 'C', 'D']
    assert [r.label for r in compare.compare_bags([bags['exact'], bags['baseline']]).runs] \
        == ['exact', 'baseline']


# -------------------------------------------------------------------------------------------
# errors: one line, exit code 2, no report


def _assert_fails(capsys, args: list[str], *expect: str) -> str:
    out_dir = Path(args[args.index('--out') + 1])
    assert compare.main(args) == 2
    line = _one_line_error(capsys)
    for e in expect:
        assert e in line, line
    assert not (out_dir / 'report.md').exists()
    return line


def test_truncated_bag(bags, tmp_path, capsys):
    broken = tmp_path / 'broken'
    shutil.copytree(bags['exact'], broken)
    storage = broken / f'{bags["exact"].name}.mcap'
    os.truncate(storage, storage.stat().st_size // 2)
    _assert_fails(capsys, [str(bags['baseline']), str(broken), '--out', str(tmp_path / 'r')],
                  'truncated or corrupt', storage.name, str(broken))


def test_corrupted_bag(bags, tmp_path, capsys):
    broken = tmp_path / 'garbled'
    shutil.copytree(bags['exact'], broken)
    storage = broken / f'{bags["exact"].name}.mcap'
    data = bytearray(storage.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 8192] = b'\xa5' * 8192
    storage.write_bytes(bytes(data))
    _assert_fails(capsys, [str(broken), '--out', str(tmp_path / 'r')],
                  'truncated or corrupt', storage.name)


def test_missing_bag_and_not_a_bag(tmp_path, capsys):
    _assert_fails(capsys, [str(tmp_path / 'nope'), '--out', str(tmp_path / 'r')],
                  'no such file or directory', str(tmp_path / 'nope'))
    (tmp_path / 'notes').mkdir()
    _assert_fails(capsys, [str(tmp_path / 'notes'), '--out', str(tmp_path / 'r')],
                  'is not a rosbag2 bag')


def test_empty_bag(tmp_path, capsys):
    bag = tmp_path / 'empty'
    with BagWriterSession(bag) as out:
        _topics(out)
    _assert_fails(capsys, [str(bag), '--out', str(tmp_path / 'r')],
                  'is empty: 0 messages on 7 topic(s)', str(bag))


def test_missing_topic(tmp_path, capsys):
    bag = tmp_path / 'no_plan'
    with BagWriterSession(bag) as out:
        out.add_topic(f'{NS}/state', FLOAT64_MULTI_ARRAY)
        for s in _scripted_states():
            out.write(f'{NS}/state', record_cdr(s), T0_NS + int(s.time_s * 1e9))
    _assert_fails(capsys, [str(bag), '--out', str(tmp_path / 'r')],
                  "has no topic 'plan'", f'{NS}/state')


def test_plan_topic_without_message(tmp_path, capsys):
    bag = tmp_path / 'silent_planner'
    _write_scripted(bag, plan=False)
    _assert_fails(capsys, [str(bag), '--out', str(tmp_path / 'r')],
                  f"topic '{NS}/plan' has no message", str(bag))


def test_another_schema(tmp_path, capsys):
    bag = tmp_path / 'other_schema'
    with BagWriterSession(bag) as out:
        _topics(out)
        out.write(f'{NS}/plan', record_cdr(_scripted_plan()), T0_NS)
        for k in range(3):               # commands on the state topic
            out.write(f'{NS}/state', record_cdr(PowertrainCommand.for_mode(
                Mode.EV, step_index=k)), T0_NS + k)
    _assert_fails(capsys, [str(bag), '--out', str(tmp_path / 'r')],
                  f"topic '{NS}/state' message 0", 'hev_msgs_py/PowertrainCommand@1',
                  'names another schema')


def test_too_few_states(tmp_path, capsys):
    bag = tmp_path / 'one_state'
    _write_scripted(bag, states=_scripted_states()[:1], duplicate=None)
    _assert_fails(capsys, [str(bag), '--out', str(tmp_path / 'r')],
                  f"topic '{NS}/state' has 1 message(s)")


def test_bad_route_and_out_is_a_file(tmp_path, capsys):
    bag = tmp_path / 'scripted'
    _write_scripted(bag)
    _assert_fails(capsys, [str(bag), '--out', str(tmp_path / 'r'), '--route', 'mars_rover'],
                  'mars_rover')
    afile = tmp_path / 'afile'
    afile.write_text('x')
    assert compare.main([str(bag), '--out', str(afile)]) == 2
    assert 'exists and is not a folder' in _one_line_error(capsys)
    assert afile.read_text() == 'x'


def test_plan_columns_used_exist():
    for name in ('time_s', 'mode', 'omega_e_rad_s', 'tau_e_nm', 'v_m_s', 'soc', 'cost_g'):
        assert name in PLAN_COLUMNS


def test_compare_does_not_import_the_planner() -> None:
    """What the plan message means (model codes, the terminal window) is hev_msgs_py's, so the
    analysis imports nothing of hev_dp_planner (the package direction: planner -> sim)."""
    import subprocess
    import sys

    probe = ('import sys, hev_sim_node.analysis.compare; '
             'print(sorted(m for m in sys.modules if m.startswith("hev_dp_planner")))')
    out = subprocess.run([sys.executable, '-c', probe], check=True, capture_output=True,
                         text=True).stdout.strip()
    assert out == '[]', out
