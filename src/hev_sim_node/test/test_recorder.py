"""Live: the recorder and the replay node as subprocesses, an in-test rclpy node (Fast DDS).

Every test has its own ROS_DOMAIN_ID (numbers 60-69, shifted per run: hev_msgs_py.domains) and
a namespace unique to the run, localhost discovery; waits are bounded; the subprocesses are
stopped by PID (signal, wait with a timeout, kill as the last resort) and the in-test nodes
destroyed, also when a test fails.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ruamel.yaml import YAML

rclpy = pytest.importorskip('rclpy')

from rclpy.context import Context  # noqa: E402
from rclpy.duration import Duration  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import Bool, Float64, Float64MultiArray  # noqa: E402

import hev_msgs_py  # noqa: E402
from hev_msgs_py.domains import run_domain  # noqa: E402
import hev_sim_node  # noqa: E402
from hev_msgs_py.convert import bool_msg, float64_msg, from_msg, to_msg  # noqa: E402
from hev_msgs_py.qos import qos_for  # noqa: E402
from hev_msgs_py.schemas import (  # noqa: E402
    Mode,
    PlannedTrajectory,
    PlantState,
    PowertrainCommand,
    clutches_of,
)
from hev_msgs_py.topics import Topics  # noqa: E402
from hev_sim_node.bag import bagio  # noqa: E402

N = 300
DT_NS = 100_000_000
PACE_S = 0.001
WAIT_S = 30.0
STOP_TIMEOUT_S = 30.0
FLUSH_S = 0.5


# -------------------------------------------------------------------------------------------
# records (the same kind as in test_bagio)


def make_state(k: int) -> PlantState:
    c1, c2 = clutches_of(Mode.SPLIT)
    return PlantState(
        time_s=0.1 * k, v_m_s=5.0 + 0.01 * k, omega_e_rad_s=150.0 + k, omega_g_rad_s=-200.0,
        omega_m_rad_s=400.0, tau_e_nm=90.0, tau_g_nm=-30.0, tau_m_nm=40.0, tau_b_nm=0.0,
        soc=0.6 - 1e-4 * k, p_batt_w=-1500.0, fuel_rate_g_s=1.2, fuel_g=0.12 * k,
        mode=Mode.SPLIT, u_c1=c1, u_c2=c2, clutch_loss_j=0.0, step_index=k,
        rejected_commands=0, missed_commands=0, rejected_bad_schema=0, rejected_nonfinite=0,
        rejected_bad_clutch=0, rejected_torque_limit=0, rejected_stale_step=0,
    )


def make_command(k: int) -> PowertrainCommand:
    return PowertrainCommand.for_mode(Mode.PARALLEL, step_index=k, tau_e_nm=50.0 + k)


def make_plan(n: int = 8) -> PlannedTrajectory:
    k = np.arange(n, dtype=float)
    return PlannedTrajectory.from_columns(
        dt_s=0.1, case_code=1, model_code=1, soc0=0.6, total_cost_g=3.0, time_s=0.1 * k,
        mode=k % 3, tau_e_nm=k, omega_e_rad_s=100.0 + k, tau_m_nm=-k, tau_g_nm=k,
        tau_b_nm=np.zeros(n), soc=0.6 - 0.01 * k, cost_g=k, v_m_s=k,
    )


def clock_msg(ns: int) -> Clock:
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(ns, 10**9)
    return msg


# -------------------------------------------------------------------------------------------
# processes and rclpy


def ros_env(domain_id: int) -> dict[str, str]:
    env = dict(os.environ)
    roots = [str(Path(m.__file__).resolve().parents[1]) for m in (hev_sim_node, hev_msgs_py)]
    env['PYTHONPATH'] = os.pathsep.join([*roots, env.get('PYTHONPATH', '')])
    env['ROS_DOMAIN_ID'] = str(run_domain(domain_id))
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_STATIC_PEERS', None)
    env['PYTHONUNBUFFERED'] = '1'
    return env


@contextmanager
def started(args: list[str], domain_id: int, log: Path) -> Iterator[subprocess.Popen[bytes]]:
    """``python -m <args>`` in its own domain; stopped and reaped on leaving, whatever happens."""
    with log.open('wb') as out:
        proc = subprocess.Popen([sys.executable, '-m', *args], env=ros_env(domain_id),
                                stdout=out, stderr=subprocess.STDOUT, cwd=log.parent)
        try:
            yield proc
        finally:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout=10)


@contextmanager
def ros_context(domain_id: int, monkeypatch: pytest.MonkeyPatch) -> Iterator[
        tuple[Context, SingleThreadedExecutor, list[Node]]]:
    domain_id = run_domain(domain_id)
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.delenv('ROS_STATIC_PEERS', raising=False)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    executor = SingleThreadedExecutor(context=ctx)
    nodes: list[Node] = []
    try:
        yield ctx, executor, nodes
    finally:
        executor.shutdown(timeout_sec=1.0)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def wait_until(done: Callable[[], bool], what: str, timeout: float = WAIT_S,
               executor: SingleThreadedExecutor | None = None) -> None:
    deadline = time.monotonic() + timeout
    while not done():
        if time.monotonic() > deadline:
            pytest.fail(f'timed out after {timeout} s waiting for {what}')
        if executor is not None:
            executor.spin_once(timeout_sec=0.02)
        else:
            time.sleep(0.02)


def stop(proc: subprocess.Popen[bytes], sig: signal.Signals) -> int:
    proc.send_signal(sig)
    return proc.wait(timeout=STOP_TIMEOUT_S)


def flushed_counts(bag: Path, scratch: Path) -> dict[str, int]:
    """The counts per topic a recovery of the live bag gets now ({} while none), into a
    fresh folder under ``scratch`` each time."""
    scratch.mkdir(parents=True, exist_ok=True)
    try:
        return bagio.recover_bag(bag, Path(tempfile.mkdtemp(dir=scratch)) / 'bag')
    except Exception:  # noqa: BLE001 - a live file caught mid-write: not yet
        return {}


def has_all(counts: dict[str, int], published: dict[str, int]) -> bool:
    return all(counts.get(topic, 0) == n for topic, n in published.items())


def unique_ns(prefix: str) -> str:
    return f'/{prefix}{uuid.uuid4().hex[:10]}'


# -------------------------------------------------------------------------------------------
# one recorded run


@dataclass
class Run:
    """What a recorded run published and where the bag is."""

    bag: Path
    log: Path
    namespace: str
    returncode: int | None
    published: dict[str, int] = field(default_factory=dict)
    hashes: dict[str, str] = field(default_factory=dict)


def record_run(
    tmp: Path, domain_id: int, monkeypatch: pytest.MonkeyPatch, *, storage: str = 'mcap',
    sig: signal.Signals = signal.SIGINT, extra_args: tuple[str, ...] = (),
) -> Run:
    """Start the recorder, publish N states, N commands, N /clock, a latched plan (before the
    recorder starts), route_done, and 30 messages on a topic found by discovery; stop the
    recorder with ``sig`` (SIGKILL: after two flush periods)."""
    ns = unique_ns('t')
    topics = Topics(ns)
    bag = tmp / f'bag_{storage}'
    log = tmp / f'recorder_{storage}.log'
    extra = f'{ns}/debug/extra'
    run = Run(bag, log, ns, None)
    with ros_context(domain_id, monkeypatch) as (ctx, _executor, nodes):
        node = Node('recorder_test_pub', context=ctx)
        nodes.append(node)
        pubs = {
            topics.state: node.create_publisher(Float64MultiArray, topics.state,
                                                qos_for('state')),
            topics.command: node.create_publisher(Float64MultiArray, topics.command,
                                                  qos_for('command')),
            topics.clock: node.create_publisher(Clock, topics.clock, qos_for('clock')),
            topics.plan: node.create_publisher(Float64MultiArray, topics.plan, qos_for('plan')),
            topics.route_done: node.create_publisher(Bool, topics.route_done,
                                                     qos_for('route_done')),
        }
        published = dict.fromkeys(pubs, 0)
        pubs[topics.plan].publish(to_msg(make_plan()))  # latched, before the recorder runs
        published[topics.plan] = 1
        args = ['hev_sim_node.bag.recorder_node', '--ros-args', '-p', f'output:={bag}',
                '-p', f'namespace:={ns}', '-p', f'storage:={storage}',
                '-p', f'flush_period_s:={FLUSH_S}', '-p', 'discovery_period_s:=0.3',
                *extra_args]
        with started(args, domain_id, log) as proc:
            wait_until(lambda: all(p.get_subscription_count() > 0 for p in pubs.values())
                       or proc.poll() is not None, 'the recorder subscriptions')
            assert proc.poll() is None, log.read_text()
            pubs[extra] = node.create_publisher(Float64, extra, qos_for('soc'))
            published[extra] = 0
            wait_until(lambda: pubs[extra].get_subscription_count() > 0,
                       'the recorder to discover the extra topic')
            # a reader that has not matched this side yet gets what is sent now by the
            # writer's repair (keep-last 1000 > N): wait_for_all_acked below covers it
            for k in range(N):
                pubs[topics.clock].publish(clock_msg(k * DT_NS))
                pubs[topics.command].publish(to_msg(make_command(k)))
                pubs[topics.state].publish(to_msg(make_state(k)))
                published[topics.clock] += 1
                published[topics.command] += 1
                published[topics.state] += 1
                if k % 10 == 0:
                    pubs[extra].publish(float64_msg(float(k)))
                    published[extra] += 1
                time.sleep(PACE_S)  # a plant step takes time; keep-last 1000 is never outrun
            pubs[topics.route_done].publish(bool_msg(True))
            published[topics.route_done] += 1
            for p in pubs.values():  # acknowledged = in the recorder's reader history
                assert p.wait_for_all_acked(Duration(seconds=10))
            run.hashes = {
                t: str(node.get_publishers_info_by_topic(t)[0].topic_type_hash) for t in pubs
            }
            if sig == signal.SIGKILL:
                # kill once the bag on disk holds every message (the wall-time flush):
                # what a recovery of it now gets
                wait_until(lambda: has_all(flushed_counts(bag, tmp / 'flushed'), published),
                           'every message flushed to the bag', timeout=60.0)
                proc.kill()
                run.returncode = proc.wait(timeout=STOP_TIMEOUT_S)
            else:
                run.returncode = stop(proc, sig)
    run.published = published
    return run


def check_recorded(run: Run, counts: dict[str, int]) -> None:
    """Recorded counts equal the published ones on every topic (0 on the silent ones)."""
    topics = Topics(run.namespace)
    silent = {topics.soc: 0, topics.speed: 0}
    assert counts == {**silent, **run.published}


# -------------------------------------------------------------------------------------------
# tests


def test_rosbags_cdr_and_rclpy_cdr_agree() -> None:
    """What a raw subscription records (Fast CDR) reads with rosbags, and what bagio writes
    reads with rclpy (bytes may differ only in alignment padding, which Fast CDR does not
    zero)."""
    ts = bagio.jazzy_typestore()
    for rec in (make_state(7), make_command(3), make_plan()):
        rclpy_bytes = serialize_message(to_msg(rec))
        assert from_msg(ts.deserialize_cdr(rclpy_bytes, bagio.FLOAT64_MULTI_ARRAY),
                        type(rec)) == rec
        back = deserialize_message(bagio.record_cdr(rec), Float64MultiArray)
        assert from_msg(back, type(rec)) == rec
    assert bagio.value_cdr(bagio.FLOAT64, 0.25) == serialize_message(Float64(data=0.25))
    assert deserialize_message(bagio.value_cdr(bagio.CLOCK, 12 * 10**9 + 5),
                               Clock).clock.nanosec == 5
    padded = serialize_message(Bool(data=True))
    assert len(padded) == 8 and ts.deserialize_cdr(padded, bagio.BOOL).data is True


@pytest.mark.parametrize(
    ('sig', 'storage', 'domain_id'),
    [(signal.SIGINT, 'mcap', 61), (signal.SIGTERM, 'mcap', 62),
     (signal.SIGINT, 'sqlite3', 63), (signal.SIGTERM, 'sqlite3', 64)],
    ids=['SIGINT-mcap', 'SIGTERM-mcap', 'SIGINT-sqlite3', 'SIGTERM-sqlite3'],
)
def test_record(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, sig: signal.Signals,
                storage: str, domain_id: int) -> None:
    extra_args: tuple[str, ...] = ()
    if sig == signal.SIGTERM and storage == 'sqlite3':
        extra_args = ('-p', 'use_sim_time:=true')
    run = record_run(tmp_path, domain_id, monkeypatch, storage=storage, sig=sig,
                     extra_args=extra_args)
    log = run.log.read_text()
    assert run.returncode == 0, log
    assert f'{sig.name}: stopping' in log
    topics = Topics(run.namespace)

    data = bagio.read_bag(run.bag)
    check_recorded(run, data.counts)
    assert data.storage == storage and data.namespace == run.namespace
    np.testing.assert_array_equal(data['state'].column('step_index'), np.arange(N))
    np.testing.assert_array_equal(data['command'].column('step_index'), np.arange(N))
    np.testing.assert_array_equal(data['/clock'].values, np.arange(N) * DT_NS)
    assert data['plan'].records[0] == make_plan()
    assert data['route_done'].records == (True,)
    assert np.all(np.diff(data['state'].stamps_ns) >= 0)
    if extra_args:  # use_sim_time: stamps are the /clock time of the recorder
        stamps = data['state'].stamps_ns
        assert stamps.max() <= (N - 1) * DT_NS
        assert stamps[-1] >= (N - 5) * DT_NS

    meta = YAML(typ='safe').load((run.bag / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == storage
    tmeta = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    check_recorded(run, {n: t['message_count'] for n, t in tmeta.items()})
    types = {n: t['topic_metadata']['type'] for n, t in tmeta.items()}
    assert types[topics.state] == types[topics.command] == 'std_msgs/msg/Float64MultiArray'
    assert types['/clock'] == 'rosgraph_msgs/msg/Clock'
    assert types[topics.route_done] == 'std_msgs/msg/Bool'
    assert types[topics.soc] == types[f'{run.namespace}/debug/extra'] == 'std_msgs/msg/Float64'
    for name, rihs in run.hashes.items():  # the hashes rclpy (Jazzy) itself reports
        assert rihs.startswith('RIHS01_')
        assert tmeta[name]['topic_metadata']['type_description_hash'] == rihs
    plan_qos = tmeta[topics.plan]['topic_metadata']['offered_qos_profiles']
    assert plan_qos[0]['durability'] == 'transient_local'

    counts_file = json.loads((run.bag / 'recorder_counts.json').read_text())
    assert counts_file == data.counts
    assert f'closed {run.bag}: {sum(run.published.values())} messages recorded' in log
    assert f'{topics.state}: {N}' in log
    assert 'discovered' in log and '/debug/extra' in log
    assert sorted(p.name for p in run.bag.iterdir()) == sorted(
        ['metadata.yaml', 'recorder_counts.json',
         f'{run.bag.name}.{"mcap" if storage == "mcap" else "db3"}'])


@pytest.mark.parametrize(('storage', 'domain_id'), [('mcap', 65), ('sqlite3', 66)])
def test_killed_recorder_keeps_flushed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                       storage: str, domain_id: int) -> None:
    """SIGKILL after two flush periods: nothing closed, but every message is recoverable."""
    run = record_run(tmp_path, domain_id, monkeypatch, storage=storage, sig=signal.SIGKILL)
    assert run.returncode == -signal.SIGKILL
    assert not (run.bag / 'metadata.yaml').exists()
    with pytest.raises(bagio.BagReadError, match='no metadata.yaml'):
        bagio.read_bag(run.bag)
    counts = bagio.recover_bag(run.bag, tmp_path / 'recovered')
    check_recorded(run, counts)
    data = bagio.read_bag(tmp_path / 'recovered')
    assert data.namespace == run.namespace
    np.testing.assert_array_equal(data['state'].column('step_index'), np.arange(N))


def test_replay_into_another_namespace(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    domain_id = 67
    run = record_run(tmp_path, domain_id, monkeypatch, storage='mcap', sig=signal.SIGINT)
    assert run.returncode == 0, run.log.read_text()
    recorded = bagio.read_bag(run.bag)
    expected_rec = {t: n for t, n in recorded.counts.items() if n}
    target = unique_ns('r')
    expected = {
        (t if t == '/clock' else target + t[len(run.namespace):]): n
        for t, n in expected_rec.items()
    }
    types = {t: recorded[t].msgtype for t in expected_rec}

    with ros_context(domain_id, monkeypatch) as (ctx, executor, nodes):
        node = Node('replay_test_sub', context=ctx)
        nodes.append(node)
        executor.add_node(node)
        got: dict[str, list[Any]] = {t: [] for t in expected}
        classes = {'std_msgs/msg/Float64MultiArray': Float64MultiArray,
                   'std_msgs/msg/Float64': Float64, 'std_msgs/msg/Bool': Bool,
                   'rosgraph_msgs/msg/Clock': Clock}
        for (src, n), dst in zip(expected_rec.items(), expected):
            latched = dst.endswith(('/plan', '/route_done'))
            qos = QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=1000,
                reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                else DurabilityPolicy.VOLATILE,
            )
            node.create_subscription(classes[types[src]], dst,
                                     lambda m, d=dst: got[d].append(m), qos)
            del n
        arrivals: dict[int, float] = {}

        def arrived(m: Float64MultiArray) -> None:
            arrivals[from_msg(m, PlantState).step_index] = time.monotonic()

        node.create_subscription(Float64MultiArray, f'{target}/state', arrived,
                                 QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))

        log = tmp_path / 'replay.log'
        args = ['hev_sim_node.bag.replay_node', '--ros-args', '-p', f'bag:={run.bag}',
                '-p', f'namespace:={target}', '-p', 'rate:=0.0',
                '-p', 'wait_for_subscribers_s:=20.0']
        with started(args, domain_id, log) as proc:
            wait_until(lambda: {t: len(v) for t, v in got.items()} == expected
                       or (proc.poll() is not None and proc.returncode != 0),
                       'the replayed messages', executor=executor)
            assert proc.wait(timeout=STOP_TIMEOUT_S) == 0, log.read_text()
        executor.spin_once(timeout_sec=0.2)  # nothing more may come
        assert {t: len(v) for t, v in got.items()} == expected
        states = [from_msg(m, PlantState) for m in got[f'{target}/state']]
        assert [s.step_index for s in states] == list(range(N))
        assert from_msg(got[f'{target}/plan'][0], PlannedTrajectory) == make_plan()
        text = log.read_text()
        assert f'replayed {sum(expected.values())} messages' in text
        assert f'{target}/state: {N}' in text

        # paced, filtered, no /clock: rate 0.5 on the recorded time line (slow enough for
        # this Python subscriber, whose callbacks time the arrivals)
        for v in got.values():
            v.clear()
        arrivals.clear()
        args = ['hev_sim_node.bag.replay_node', '--ros-args', '-p', f'bag:={run.bag}',
                '-p', f'namespace:={target}', '-p', 'rate:=0.5', '-p', 'publish_clock:=false',
                '-p', "topics:=['state']", '-p', 'wait_for_subscribers_s:=20.0']
        stamps = recorded['state'].stamps_ns
        recorded_s = (int(stamps[-1]) - int(stamps[0])) * 1e-9
        log2 = tmp_path / 'replay2.log'
        with started(args, domain_id, log2) as proc:
            wait_until(lambda: len(got[f'{target}/state']) == N or proc.poll() is not None,
                       'the paced replay', executor=executor)
            assert proc.wait(timeout=STOP_TIMEOUT_S) == 0
        executor.spin_once(timeout_sec=0.2)
        assert len(got[f'{target}/state']) == N == len(arrivals)
        assert sorted(arrivals, key=arrivals.__getitem__) == list(range(N))   # in order
        assert all(len(v) == 0 for t, v in got.items() if t != f'{target}/state')
        # the pacing by the replay's own account (load makes it late, never early): the
        # recorded span took at least span / rate of wall time; the lag is reported
        m = re.search(r'paced at rate 0\.5: ([0-9.]+) s of recorded time in ([0-9.]+) s of '
                      r'wall time \(schedule ([0-9.]+) s, never ahead of it, at most ([0-9.]+) s '
                      r'behind\)', log2.read_text())
        assert m, log2.read_text()
        span_s, wall_s, schedule_s, behind_s = map(float, m.groups())
        assert span_s == pytest.approx(recorded_s, abs=1e-4)
        assert schedule_s == pytest.approx(recorded_s / 0.5, abs=1e-3)
        assert wall_s >= schedule_s - 1e-4, (wall_s, schedule_s)
        assert wall_s <= schedule_s + behind_s + 1e-3, (wall_s, schedule_s, behind_s)


def test_bad_configuration_exits_2(tmp_path: Path) -> None:
    """Existing output, bad storage: one line on stderr, exit status 2, nothing written."""
    existing = tmp_path / 'taken'
    existing.mkdir()
    (existing / 'keep.txt').write_text('mine')
    cases = [
        (['-p', f'output:={existing}'], 'exists already'),
        (['-p', f'output:={existing}', '-p', 'overwrite:=true'], 'not part of a bag'),
        (['-p', f'output:={tmp_path / "new"}', '-p', 'storage:=rosbag1'], "storage 'rosbag1'"),
        (['-p', f'output:={tmp_path / "new"}', '-p', 'namespace:=hev'], 'must start with "/"'),
    ]
    for args, message in cases:
        proc = subprocess.run(
            [sys.executable, '-m', 'hev_sim_node.bag.recorder_node', '--ros-args', *args],
            env=ros_env(68), capture_output=True, text=True, timeout=60,
        )
        assert proc.returncode == 2, proc.stderr
        assert message in proc.stderr
    assert (existing / 'keep.txt').read_text() == 'mine'
    assert sorted(p.name for p in tmp_path.iterdir()) == ['taken']
    proc = subprocess.run(
        [sys.executable, '-m', 'hev_sim_node.bag.replay_node', '--ros-args', '-p',
         f'bag:={tmp_path / "nothing"}'],
        env=ros_env(68), capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 2 and 'no such file or directory' in proc.stderr


def test_sim_time_flush_rule() -> None:
    """Every 0.8 s of clock; a clock that went back restarts the count after 20 messages;
    two mixed clocks do not make it flush at every message."""
    from hev_sim_node.bag.recorder_node import SimTimeFlush, clock_cdr_ns

    ms = 1_000_000
    rule = SimTimeFlush(800 * ms, back_messages=20)
    flushed = [t for t in range(0, 10_000, 100) if rule.due(t * ms)]
    assert flushed == list(range(800, 10_000, 800))
    # a restarted plant: back to 0; the first 20 messages are behind, then the count restarts
    again = [t for t in range(0, 5_000, 100) if rule.due(t * ms)]
    assert again == [2_700, 3_500, 4_300]          # 1900 (the 20th) restarts, +800 each
    # two clocks interleaved, 100 s apart: flushes follow the latest one only
    mixed = SimTimeFlush(800 * ms)
    n = sum(mixed.due(c * ms) for t in range(0, 10_000, 100) for c in (t, t + 100_000))
    assert n == 12 + 1                              # the jump to 100 s, then every 0.8 s
    assert not any(SimTimeFlush(0).due(t * ms) for t in range(0, 10_000, 100))   # off
    assert clock_cdr_ns(bagio.value_cdr(bagio.CLOCK, 12 * 10**9 + 5)) == 12 * 10**9 + 5
    assert clock_cdr_ns(b'\x00\x01') is None
