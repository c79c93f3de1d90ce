"""hev_sim_node.bag.bagio without ROS: write bags with rosbags, read them back, break them.

Pure (rosbags, numpy, hev_msgs_py); the one subprocess (a writer killed with SIGKILL) does not
start rclpy either.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from ruamel.yaml import YAML

import hev_msgs_py
import hev_sim_node
from hev_msgs_py.schemas import (
    PLAN_COLUMNS,
    PLANT_STATE,
    Mode,
    PlannedTrajectory,
    PlantState,
    PowertrainCommand,
    clutches_of,
)
from hev_msgs_py.topics import Topics
from hev_sim_node.bag import bagio
from hev_sim_node.bag.bagio import (
    BOOL,
    CLOCK,
    FLOAT64,
    FLOAT64_MULTI_ARRAY,
    BagReadError,
    BagWriteError,
    BagWriterSession,
    read_bag,
    record_cdr,
    recover_bag,
    value_cdr,
)

NS = '/hev'
N = 40
DT_NS = 100_000_000
T0_NS = 1_700_000_000_000_000_000

JAZZY_HASHES = {
    FLOAT64_MULTI_ARRAY: 'RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f',
    CLOCK: 'RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564',
    FLOAT64: 'RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a',
    BOOL: 'RIHS01_feb91e995ff9ebd09c0cb3d2aed18b11077585839fb5db80193b62d74528f6c9',
}
"""Type hashes of ROS 2 Jazzy (rclpy 7.1 reports the same for its publishers)."""

STORAGES = ['mcap', 'sqlite3']
SUFFIX = {'mcap': '.mcap', 'sqlite3': '.db3'}


# -------------------------------------------------------------------------------------------
# records


def make_state(k: int) -> PlantState:
    """A valid PlantState for step k (power-split, values varying with k)."""
    c1, c2 = clutches_of(Mode.SPLIT)
    return PlantState(
        time_s=0.1 * k, v_m_s=5.0 + 0.01 * k, omega_e_rad_s=150.0 + k, omega_g_rad_s=-200.0,
        omega_m_rad_s=400.0 + 0.5 * k, tau_e_nm=90.0, tau_g_nm=-30.0, tau_m_nm=40.0,
        tau_b_nm=0.0, soc=0.6 - 1e-4 * k, p_batt_w=-1500.0, fuel_rate_g_s=1.2,
        fuel_g=0.12 * k, mode=Mode.SPLIT, u_c1=c1, u_c2=c2, clutch_loss_j=0.0, step_index=k,
        rejected_commands=0, missed_commands=0, rejected_bad_schema=0, rejected_nonfinite=0,
        rejected_bad_clutch=0, rejected_torque_limit=0, rejected_stale_step=0,
    )


def make_command(k: int) -> PowertrainCommand:
    """A valid PowertrainCommand for step k."""
    return PowertrainCommand.for_mode(Mode.PARALLEL, step_index=k, tau_e_nm=50.0 + k,
                                      tau_m_nm=10.0, tau_b_nm=0.5 * k)


def make_plan(n: int = 6) -> PlannedTrajectory:
    """A valid n-step plan."""
    k = np.arange(n, dtype=float)
    return PlannedTrajectory.from_columns(
        dt_s=0.1, case_code=1, model_code=1, soc0=0.6, total_cost_g=12.5, time_s=0.1 * k,
        mode=k % 3, tau_e_nm=10.0 * k, omega_e_rad_s=100.0 + k, tau_m_nm=-k, tau_g_nm=0.5 * k,
        tau_b_nm=np.zeros(n), soc=0.6 - 0.01 * k, cost_g=k / 4.0, v_m_s=2.0 * k,
    )


def foreign_label_cdr(n: int) -> bytes:
    """A Float64MultiArray of n zeros labelled with a schema nobody here knows."""
    ts = bagio.jazzy_typestore()
    dim = ts.types['std_msgs/msg/MultiArrayDimension'](label='acme/Thing@1', size=n, stride=n)
    msg = ts.types[FLOAT64_MULTI_ARRAY](
        layout=ts.types['std_msgs/msg/MultiArrayLayout'](dim=[dim], data_offset=0),
        data=np.zeros(n),
    )
    return bytes(ts.serialize_cdr(msg, FLOAT64_MULTI_ARRAY))


def write_run(path: Path, storage: str, n: int = N, **session_kw: Any) -> dict[str, int]:
    """A run of n steps on every topic of the table; returns the counts written."""
    with BagWriterSession(path, storage=storage,
                          custom_data={bagio.NAMESPACE_KEY: NS}, **session_kw) as bag:
        for row in Topics(NS).table():
            bag.add_topic(row.topic, row.msg_type)
        bag.write(f'{NS}/plan', record_cdr(make_plan()), T0_NS)
        for k in range(n):
            t = T0_NS + k * DT_NS
            bag.write('/clock', value_cdr(CLOCK, k * DT_NS), t)
            bag.write(f'{NS}/command', record_cdr(make_command(k)), t + 1)
            state = make_state(k)
            bag.write(f'{NS}/state', record_cdr(state), t + 2)
            bag.write(f'{NS}/soc', value_cdr(FLOAT64, state.soc), t + 3)
            bag.write(f'{NS}/speed', value_cdr(FLOAT64, state.v_m_s), t + 3)
        bag.write(f'{NS}/route_done', value_cdr(BOOL, True), T0_NS + n * DT_NS)
    return bag.counts


def storage_file(path: Path, storage: str) -> Path:
    return path / f'{path.name}{SUFFIX[storage]}'


def metadata(path: Path) -> dict[str, Any]:
    info: dict[str, Any] = YAML(typ='safe').load((path / 'metadata.yaml').read_text())
    return info['rosbag2_bagfile_information']


# -------------------------------------------------------------------------------------------
# round trip


@pytest.mark.parametrize('storage', STORAGES)
def test_round_trip(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / 'run'
    written = write_run(bag, storage)
    assert written[f'{NS}/state'] == N and written[f'{NS}/plan'] == 1

    run = read_bag(bag)
    assert run.storage == storage
    assert run.namespace == NS
    assert run.counts == written
    assert run.start_ns == T0_NS and run.end_ns == T0_NS + N * DT_NS
    assert run.duration_s == pytest.approx(N * DT_NS * 1e-9)

    state = run['state']
    assert state.name == f'{NS}/state' and state.schema == PLANT_STATE.label
    assert state.values.shape == (N, PLANT_STATE.n_fields)
    assert state.columns == PLANT_STATE.field_names
    assert list(state.records) == [make_state(k) for k in range(N)]
    np.testing.assert_array_equal(state.column('step_index'), np.arange(N))
    np.testing.assert_array_equal(state.stamps_ns, T0_NS + np.arange(N) * DT_NS + 2)
    assert all(np.diff(state.stamps_ns) > 0)

    assert list(run['command'].records) == [make_command(k) for k in range(N)]
    (plan,) = run['plan'].records
    assert plan == make_plan()
    assert run['plan'].values.shape == (1, 6 + 10 * 6)
    np.testing.assert_array_equal(plan.points[:, PLAN_COLUMNS.index('mode')], [0, 1, 2] * 2)
    np.testing.assert_allclose(run['soc'].values, state.column('soc'))
    np.testing.assert_allclose(run[f'{NS}/speed'].values, state.column('v_m_s'))
    assert run['route_done'].records == (True,)
    np.testing.assert_array_equal(run['/clock'].values, np.arange(N) * DT_NS)
    assert run['clock'] is run['/clock']


@pytest.mark.parametrize('storage', STORAGES)
def test_metadata_has_jazzy_types_and_hashes(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / 'run'
    written = write_run(bag, storage)
    meta = metadata(bag)
    assert meta['version'] == 9
    assert meta['storage_identifier'] == storage
    assert meta['relative_file_paths'] == [storage_file(bag, storage).name]
    assert meta['custom_data'] == {bagio.NAMESPACE_KEY: NS}
    topics = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    assert {n: t['message_count'] for n, t in topics.items()} == written
    for t in topics.values():
        tm = t['topic_metadata']
        assert tm['serialization_format'] == 'cdr'
        assert tm['type_description_hash'] == JAZZY_HASHES[tm['type']]
    assert topics['/clock']['topic_metadata']['type'] == CLOCK
    assert topics[f'{NS}/route_done']['topic_metadata']['type'] == BOOL
    info = bagio.bag_info(bag)
    assert {n: t.type_hash for n, t in info.topics.items()} == {
        n: JAZZY_HASHES[t['topic_metadata']['type']] for n, t in topics.items()
    }


def test_cdr_helpers_decode_back() -> None:
    ts = bagio.jazzy_typestore()
    msg = ts.deserialize_cdr(record_cdr(make_state(3)), FLOAT64_MULTI_ARRAY)
    assert msg.layout.dim[0].label == PLANT_STATE.label
    assert ts.deserialize_cdr(value_cdr(CLOCK, 3 * 10**9 + 7), CLOCK).clock.nanosec == 7
    with pytest.raises(BagWriteError, match='value_cdr takes'):
        value_cdr('std_msgs/msg/String', 1.0)


@pytest.mark.parametrize('storage', STORAGES)
def test_foreign_bag_without_custom_data(tmp_path: Path, storage: str) -> None:
    """A bag as another machine writes it (plain rosbags Writer, no custom_data, another
    namespace, zstd chunks for mcap): namespace inferred, everything decodes."""
    bag = tmp_path / 'foreign'
    ts = bagio.jazzy_typestore()
    plugin = bagio.Storage.parse(storage).plugin
    writer = Writer(bag, version=9, storage_plugin=plugin)
    if storage == 'mcap':
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        conn = writer.add_connection('/car_7/state', FLOAT64_MULTI_ARRAY, typestore=ts)
        clock = writer.add_connection('/clock', CLOCK, typestore=ts)
        for k in range(5):
            writer.write(clock, 10 + k, value_cdr(CLOCK, k))
            writer.write(conn, 10 + k, record_cdr(make_state(k)))
    run = read_bag(bag)
    assert run.namespace == '/car_7'
    assert run.counts == {'/car_7/state': 5, '/clock': 5}
    np.testing.assert_array_equal(run['state'].column('step_index'), np.arange(5))
    # the storage file alone reads too
    run2 = read_bag(storage_file(bag, storage))
    assert run2.counts == run.counts


def test_topic_filter_and_extra_topic_by_label(tmp_path: Path) -> None:
    bag = tmp_path / 'extra'
    with BagWriterSession(bag) as out:
        out.add_topic(f'{NS}/state', FLOAT64_MULTI_ARRAY)
        out.add_topic(f'{NS}/debug/last_command', FLOAT64_MULTI_ARRAY)
        for k in range(3):
            out.write(f'{NS}/state', record_cdr(make_state(k)), k)
            out.write(f'{NS}/debug/last_command', record_cdr(make_command(k)), k)
    run = read_bag(bag, topics=['state'])
    assert list(run.topics) == [f'{NS}/state']
    extra = read_bag(bag)[f'{NS}/debug/last_command']
    assert extra.schema == 'hev_msgs_py/PowertrainCommand@1'
    assert extra.records[2] == make_command(2)


# -------------------------------------------------------------------------------------------
# writing: refusals


@pytest.mark.parametrize('storage', STORAGES)
def test_refuses_to_overwrite(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / 'run'
    write_run(bag, storage, n=3)
    before = {p.name: p.stat().st_size for p in bag.iterdir()}
    with pytest.raises(BagWriteError, match='exists already') as err:
        write_run(bag, storage, n=5)
    assert str(bag) in str(err.value) and 'overwrite=True' in str(err.value)
    assert {p.name: p.stat().st_size for p in bag.iterdir()} == before
    assert read_bag(bag).counts[f'{NS}/state'] == 3

    write_run(bag, storage, n=5, overwrite=True)
    assert read_bag(bag).counts[f'{NS}/state'] == 5


def test_overwrite_never_deletes_a_foreign_folder(tmp_path: Path) -> None:
    folder = tmp_path / 'home'
    folder.mkdir()
    (folder / 'thesis.tex').write_text('precious')
    with pytest.raises(BagWriteError, match='not part of a bag.*thesis.tex'):
        BagWriterSession(folder, overwrite=True).open()
    assert (folder / 'thesis.tex').read_text() == 'precious'
    afile = tmp_path / 'notes.txt'
    afile.write_text('x')
    with pytest.raises(BagWriteError, match='not a bag folder'):
        BagWriterSession(afile, overwrite=True).open()
    assert afile.read_text() == 'x'


def test_writer_checks(tmp_path: Path) -> None:
    with pytest.raises(BagWriteError, match="storage 'rosbag1'"):
        BagWriterSession(tmp_path / 'x', storage='rosbag1')
    session = BagWriterSession(tmp_path / 'b')
    with pytest.raises(BagWriteError, match='not open'):
        session.add_topic('/a', FLOAT64)
    with session:
        session.add_topic('/a', FLOAT64)
        session.add_topic('/a', FLOAT64)  # idempotent
        with pytest.raises(BagWriteError, match='cannot add it again'):
            session.add_topic('/a', BOOL)
        with pytest.raises(BagWriteError, match='not in the ROS 2 Jazzy type store'):
            session.add_topic('/b', 'my_msgs/msg/Thing')
        with pytest.raises(BagWriteError, match='add_topic'):
            session.write('/c', value_cdr(FLOAT64, 1.0), 0)
        with pytest.raises(BagWriteError, match='must be >= 0'):
            session.write('/a', value_cdr(FLOAT64, 1.0), -1)
        session.write('/a', value_cdr(FLOAT64, 1.0), 5)
    assert session.counts == {'/a': 1}
    assert sorted(p.name for p in (tmp_path / 'b').iterdir()) == ['b.mcap', 'metadata.yaml']
    assert sorted(p.name for p in tmp_path.iterdir()) == ['b']


def test_with_block_keeps_data_on_error(tmp_path: Path) -> None:
    bag = tmp_path / 'b'
    with pytest.raises(RuntimeError, match='boom'):
        with BagWriterSession(bag, storage='sqlite3') as out:
            out.add_topic('/a', FLOAT64)
            out.write('/a', value_cdr(FLOAT64, 1.0), 5)
            raise RuntimeError('boom')
    assert read_bag(bag).counts == {'/a': 1}


# -------------------------------------------------------------------------------------------
# reading: errors


def test_missing_path_and_not_a_bag(tmp_path: Path) -> None:
    with pytest.raises(BagReadError, match='no such file or directory') as err:
        read_bag(tmp_path / 'nope')
    assert '\n' not in str(err.value)
    (tmp_path / 'empty_dir').mkdir()
    with pytest.raises(BagReadError, match='not a rosbag2 bag'):
        read_bag(tmp_path / 'empty_dir')
    (tmp_path / 'notes.txt').write_text('hello')
    with pytest.raises(BagReadError, match='not a rosbag2 bag'):
        read_bag(tmp_path / 'notes.txt')
    fake = tmp_path / 'fake'
    fake.mkdir()
    (fake / 'metadata.yaml').write_text('just: [a, yaml')
    with pytest.raises(BagReadError, match='metadata'):
        read_bag(fake)
    assert isinstance(BagReadError('x'), ValueError)


@pytest.mark.parametrize('storage', STORAGES)
def test_empty_bag(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / 'empty'
    with BagWriterSession(bag, storage=storage) as out:
        out.add_topic(f'{NS}/state', FLOAT64_MULTI_ARRAY)
    with pytest.raises(BagReadError, match=r'is empty: 0 messages on 1 topic'):
        read_bag(bag)
    assert bagio.bag_info(bag).message_count == 0


@pytest.mark.parametrize('storage', STORAGES)
@pytest.mark.parametrize('keep', [0.0, 0.3, 0.9])
def test_truncated_storage(tmp_path: Path, storage: str, keep: float) -> None:
    bag = tmp_path / 'run'
    write_run(bag, storage, n=400)
    f = storage_file(bag, storage)
    os.truncate(f, int(f.stat().st_size * keep))
    with pytest.raises(BagReadError, match='truncated or corrupt') as err:
        read_bag(bag)
    assert f.name in str(err.value) and '\n' not in str(err.value)


@pytest.mark.parametrize('storage', STORAGES)
def test_corrupt_storage(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / 'run'
    write_run(bag, storage, n=400)
    f = storage_file(bag, storage)
    data = bytearray(f.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 4096] = b'\xff' * 4096
    f.write_bytes(bytes(data))
    with pytest.raises(BagReadError, match='truncated or corrupt'):
        read_bag(bag)


def test_storage_file_missing(tmp_path: Path) -> None:
    bag = tmp_path / 'run'
    write_run(bag, 'mcap', n=3)
    storage_file(bag, 'mcap').unlink()
    with pytest.raises(BagReadError, match='missing'):
        read_bag(bag)


@pytest.mark.parametrize('storage', STORAGES)
def test_missing_topic(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / 'run'
    write_run(bag, storage, n=3)
    with pytest.raises(BagReadError, match=r"has no topic '/hev/planner_debug'; topics: /clock"):
        read_bag(bag, topics=['state', '/hev/planner_debug'])
    run = read_bag(bag, topics=['state'])
    with pytest.raises(BagReadError, match="topic 'command' was not read"):
        run.topic('command')
    with pytest.raises(BagReadError, match="no topic 'nothing'"):
        run.topic('nothing')


@pytest.mark.parametrize('storage', STORAGES)
def test_wrong_schema_label(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / 'wrong'
    with BagWriterSession(bag, storage=storage) as out:
        out.add_topic(f'{NS}/state', FLOAT64_MULTI_ARRAY)
        out.write(f'{NS}/state', record_cdr(make_state(0)), 1)
        out.write(f'{NS}/state', record_cdr(make_command(1)), 2)  # another schema
    with pytest.raises(BagReadError) as err:
        read_bag(bag)
    text = str(err.value)
    assert "topic '/hev/state' message 1" in text
    assert 'hev_msgs_py/PowertrainCommand@1' in text and 'names another schema' in text
    assert '\n' not in text
    assert read_bag(bag, topics=[]).counts == {}  # nothing selected, nothing decoded


@pytest.mark.parametrize('storage', STORAGES)
def test_undecodable_commands_are_left_out_and_counted(tmp_path: Path, storage: str) -> None:
    """A faulty controller's messages on the command topic (rejected by the plant) do not
    make the bag unreadable: they are left out and counted; the good ones are read."""
    bag = tmp_path / 'faulty_controller'
    nan_cmd = record_cdr(make_command(2))
    with BagWriterSession(bag, storage=storage) as out:
        out.add_topic(f'{NS}/state', FLOAT64_MULTI_ARRAY)
        out.add_topic(f'{NS}/command', FLOAT64_MULTI_ARRAY)
        out.write(f'{NS}/state', record_cdr(make_state(0)), 1)
        out.write(f'{NS}/command', foreign_label_cdr(8), 2)
        out.write(f'{NS}/command', record_cdr(make_command(0)), 3)
        out.write(f'{NS}/command', record_cdr(make_state(1)), 4)      # another schema
        out.write(f'{NS}/command', nan_cmd, 5)
        out.write(f'{NS}/command', record_cdr(make_command(1)), 6)
    run = read_bag(bag)
    cmd = run['command']
    assert cmd.undecodable == 2 and cmd.count == 3 == len(cmd.records)
    np.testing.assert_array_equal(cmd.stamps_ns, [3, 5, 6])
    np.testing.assert_array_equal(cmd.column('step_index'), [0, 2, 1])
    assert run.counts[f'{NS}/command'] == 5                         # as recorded
    assert run['state'].undecodable == 0


def test_unknown_label_on_extra_topic(tmp_path: Path) -> None:
    bag = tmp_path / 'odd'
    with BagWriterSession(bag) as out:
        out.add_topic(f'{NS}/thing', FLOAT64_MULTI_ARRAY)
        out.write(f'{NS}/thing', foreign_label_cdr(1), 1)
    with pytest.raises(BagReadError, match="topic '/hev/thing'.*acme/Thing@1"):
        read_bag(bag)


# -------------------------------------------------------------------------------------------
# flushing and recovery of a killed writer

_KILLED_WRITER = textwrap.dedent('''
    import os, signal, sys
    from hev_sim_node.bag import bagio
    from hev_msgs_py.schemas import Mode, PowertrainCommand
    path, storage, n_flushed, n_after, flush = sys.argv[1], sys.argv[2], *map(int, sys.argv[3:])
    bag = bagio.BagWriterSession(path, storage=storage).open()
    bag.add_topic('/hev/command', bagio.FLOAT64_MULTI_ARRAY)
    bag.add_topic('/clock', bagio.CLOCK)
    for k in range(n_flushed + n_after):
        bag.write('/hev/command', bagio.record_cdr(PowertrainCommand.for_mode(
            Mode.EV, step_index=k)), 1000 + k)
        bag.write('/clock', bagio.value_cdr(bagio.CLOCK, k), 1000 + k)
        if flush and k + 1 == n_flushed:
            bag.flush()
    os.kill(os.getpid(), signal.SIGKILL)
''')


def _killed_writer(path: Path, storage: str, n_flushed: int, n_after: int, flush: bool) -> None:
    env = dict(os.environ)
    roots = [str(Path(m.__file__).resolve().parents[1]) for m in (hev_sim_node, hev_msgs_py)]
    env['PYTHONPATH'] = os.pathsep.join([*roots, env.get('PYTHONPATH', '')])
    proc = subprocess.run(
        [sys.executable, '-c', _KILLED_WRITER, str(path), storage, str(n_flushed),
         str(n_after), str(int(flush))],
        env=env, timeout=60, capture_output=True, text=True,
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr


@pytest.mark.parametrize('storage', STORAGES)
def test_killed_writer_loses_only_unflushed(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / 'killed'
    _killed_writer(bag, storage, n_flushed=250, n_after=30, flush=True)
    assert not (bag / 'metadata.yaml').exists()
    with pytest.raises(BagReadError, match='no metadata.yaml.*recover_bag'):
        read_bag(bag)
    counts = recover_bag(bag, tmp_path / 'recovered')
    assert counts == {'/hev/command': 250, '/clock': 250}
    run = read_bag(tmp_path / 'recovered')
    assert run.counts == counts
    assert run.storage == storage
    np.testing.assert_array_equal(run['/hev/command'].column('step_index'), np.arange(250))
    assert sorted(p.name for p in bag.iterdir())[0] == storage_file(bag, storage).name
    with pytest.raises(BagWriteError, match='exists already'):
        recover_bag(bag, tmp_path / 'recovered')


@pytest.mark.parametrize('storage', STORAGES)
def test_rosbags_alone_loses_everything_when_killed(tmp_path: Path, storage: str) -> None:
    """Why flush() exists: without it, rosbags keeps an mcap chunk in memory (< 1 MiB) and
    sqlite3 rows in one open transaction until close()."""
    bag = tmp_path / 'killed'
    _killed_writer(bag, storage, n_flushed=0, n_after=300, flush=False)
    size = storage_file(bag, storage).stat().st_size
    assert size == 0 if storage == 'mcap' else size > 0  # sqlite3: a hot journal rolls back
    with pytest.raises(BagReadError, match='nothing to recover'):
        recover_bag(bag, tmp_path / 'recovered')
    assert not (tmp_path / 'recovered').exists()


def test_recover_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / 'killed'
    _killed_writer(bag, 'mcap', n_flushed=10, n_after=0, flush=True)
    assert bagio.main(['info', str(bag)]) == 2
    assert 'no metadata.yaml' in capsys.readouterr().err
    assert bagio.main(['recover', str(bag), str(tmp_path / 'ok')]) == 0
    assert bagio.main(['info', str(tmp_path / 'ok')]) == 0
    out = capsys.readouterr().out
    assert '/hev/command: 10 x std_msgs/msg/Float64MultiArray RIHS01_' in out
