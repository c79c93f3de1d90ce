"""Recorder node: every topic of the HEV namespace and ``/clock`` into a rosbag2 bag.

Executable ``recorder`` (``python -m hev_sim_node.bag.recorder_node``)::

    recorder --ros-args -r __ns:=/hev -p output:=out/bags/run_1 -p storage:=mcap

The node sits in ``/hev`` and records that namespace; ``--ros-args -r __ns:=/car1`` moves
both. ``recorder --help`` lists the parameters (read-only, with ranges, validated in
:data:`hev_sim_node.plant.node_params.RECORDER`):

* ``namespace`` (str, ``''``): deprecated alias of ``-r __ns:=``, the namespace whose topics
  are recorded (``''``: the node's own);
* ``output`` (str, ``''``): bag folder; ``''`` makes ``out/bags/run_<YYYYmmdd_HHMMSS>`` under
  the current directory;
* ``storage`` (str, ``'mcap'``): ``'mcap'`` or ``'sqlite3'``;
* ``overwrite`` (bool, False): replace an existing bag folder at ``output``;
* ``flush_period_s`` (float, 1.0, wall time): how often the bag is made durable; a crash
  (SIGKILL, power loss) loses at most the messages of the last period, see
  :mod:`hev_sim_node.bag.bagio` for what that means per storage and how to recover;
* ``flush_sim_period_s`` (float, 0.8, simulated time; 0 = off): the bag is also made durable
  whenever the recorded ``/clock`` has advanced this much since the last flush
  (:class:`SimTimeFlush`), so a run faster than real time (lockstep) loses at most this much
  simulated time plus one state period (0.9 s at 10 Hz) when the recorder is killed. A
  ``/clock`` with more than one publisher (several plants on one domain without remapping)
  is warned about: its times mix;
* ``discovery_period_s`` (float, 1.0, wall time): how often new topics under the namespace
  are looked for (``get_topic_names_and_types``) and subscribed to.

Topic names are resolved with the node's remapping rules (``-r /clock:=/v1/clock`` records
the vehicle's own clock as ``/v1/clock``). Subscriptions are ``raw=True`` (the CDR bytes go
to the bag untouched), reliable, keep-last ``RECORD_DEPTH`` (20000: a recorder held up by a
busy machine catches up later), volatile for the per-step topics and ``/clock``,
transient-local for the latched
``plan`` and ``route_done`` (matching :mod:`hev_msgs_py.qos`; a best-effort publisher would
not be matched and is warned about). Discovered topics get reliable / transient-local only
if every publisher offers it. Time stamps are the receive time on the node's clock (ROS
time: with ``use_sim_time:=true`` the ``/clock`` time, 0 before the first ``/clock``).

SIGINT and SIGTERM stop the node: it takes what the middleware already holds, closes the bag
(summary and ``metadata.yaml``), logs the counts per topic and writes
``<output>/recorder_counts.json`` (topic -> count). Exit status 0; 2 for a bad parameter or
an existing output.
"""

from __future__ import annotations

import importlib
import json
import struct
import sys
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

from hev_msgs_py.errors import TopicNameError
from hev_msgs_py.qos import PROFILES
from hev_msgs_py.topics import DEFAULT_NAMESPACE, TABLE, Topics

from .bagio import NAMESPACE_KEY, BagWriteError, BagWriterSession, Storage, jazzy_typestore
from ..plant.node_signals import StopRequest
from ..plant.node_params import RECORDER
from ..plant.ros_executor import declare_parameters, node_topic_namespace, run_node

__all__ = [
    'RECORD_DEPTH',
    'COUNTS_FILE',
    'RecorderConfig',
    'RecorderNode',
    'default_output',
    'bag_qos',
    'message_class',
    'clock_cdr_ns',
    'SimTimeFlush',
    'main',
]

RECORD_DEPTH = 20000
"""Keep-last depth of every recorder subscription, in messages. The plant does not wait for
the recorder: in lockstep at over 100x a recorder held up by a busy machine falls behind
by 1000 messages a topic in less than a second (measured: 1038 states lost to a depth of
1000 with other work on both cores). 20000 is 2000 control steps, a whole NEDC; the
middleware's reader history grows only as far as the recorder falls behind."""

COUNTS_FILE = 'recorder_counts.json'
"""Written inside the bag folder at close: ``{topic: count}``."""

CLOCK_BACK_MESSAGES = 20
"""/clock messages in a row behind the latest one that mean the clock went back."""

_DRAIN_IDLE_S = 0.3
_DRAIN_MAX_S = 30.0
_DRAIN_WAIT_S = 0.05
_INFINITE = QosTime(2147483647, 4294967295)  # how rosbag2 (Jazzy) writes an infinite duration


@dataclass(frozen=True)
class RecorderConfig:
    """The recorder's parameters, validated (see the module docstring)."""

    namespace: str = DEFAULT_NAMESPACE
    output: Path = Path('out/bags/run')
    storage: Storage = Storage.MCAP
    overwrite: bool = False
    flush_period_s: float = 1.0
    flush_sim_period_s: float = 0.8
    discovery_period_s: float = 1.0


def default_output(now: datetime | None = None) -> Path:
    """``out/bags/run_<YYYYmmdd_HHMMSS>`` under the current directory."""
    stamp = (now or datetime.now()).strftime('%Y%m%d_%H%M%S')
    return Path.cwd() / 'out' / 'bags' / f'run_{stamp}'


def clock_cdr_ns(data: bytes) -> int | None:
    """The time (ns) of a raw CDR ``rosgraph_msgs/Clock``; None when it is too short."""
    if len(data) < 12:
        return None
    order = '<' if data[1] & 1 else '>'     # encapsulation: 0x0001 CDR_LE, 0x0000 CDR_BE
    sec, nanosec = struct.unpack_from(order + 'iI', data, 4)
    return sec * 1_000_000_000 + nanosec


class SimTimeFlush:
    """When to flush by recorded simulation time (ROS-free; the recorder feeds it /clock).

    :meth:`due` is True when the latest clock has advanced ``period_ns`` since the last
    flush. A clock that stays
    behind the latest for ``back_messages`` messages in a row went back (a restarted plant):
    the count starts again from it. Two clocks mixed on one topic never stay behind that
    long, so they cannot make it flush at every message.
    """

    def __init__(self, period_ns: int, back_messages: int = CLOCK_BACK_MESSAGES) -> None:
        self.period_ns = int(period_ns)
        self.back_messages = back_messages
        self.latest_ns: int | None = None
        self.flushed_at_ns = 0
        self.behind = 0

    def due(self, clock_ns: int) -> bool:
        """Observe one clock message; True when the bag should be flushed now."""
        if self.latest_ns is None:
            self.latest_ns = self.flushed_at_ns = clock_ns
            return False
        if clock_ns < self.latest_ns:
            self.behind += 1
            if self.behind >= self.back_messages:
                self.latest_ns = self.flushed_at_ns = clock_ns
                self.behind = 0
            return False
        self.latest_ns, self.behind = clock_ns, 0
        if self.period_ns <= 0 or clock_ns - self.flushed_at_ns < self.period_ns:
            return False
        self.flushed_at_ns = clock_ns
        return True


def message_class(msgtype: str) -> Any:
    """The Python message class of ``'pkg/msg/Type'`` (ImportError/AttributeError if none)."""
    pkg, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


def _qos_time(duration: Any) -> QosTime:
    ns = int(getattr(duration, 'nanoseconds', 0))
    if ns <= 0 or ns >= 2**63 - 1 or ns // 10**9 >= 2147483647:
        return _INFINITE if ns else QosTime(0, 0)
    return QosTime(ns // 10**9, ns % 10**9)


def bag_qos(profile: QoSProfile) -> Qos:
    """An rclpy QoS profile as rosbags writes it to ``offered_qos_profiles``."""

    def enum(kind: Any, value: Any) -> Any:
        try:
            return kind(int(value))
        except ValueError:
            return kind.UNKNOWN

    return Qos(
        history=enum(QosHistory, profile.history),
        depth=int(profile.depth),
        reliability=enum(QosReliability, profile.reliability),
        durability=enum(QosDurability, profile.durability),
        deadline=_qos_time(profile.deadline),
        lifespan=_qos_time(profile.lifespan),
        liveliness=enum(QosLiveliness, profile.liveliness),
        liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def _sub_qos(reliable: bool, latched: bool) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=RECORD_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class RecorderNode(Node):
    """Subscribes (raw) to the namespace's topics and ``/clock`` and writes them to a bag.

    The bag is open from construction to :meth:`close`; call :meth:`close` in a ``finally``.
    """

    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault('namespace', DEFAULT_NAMESPACE)      # -r __ns:=/NS moves it
        super().__init__('hev_recorder', **kwargs)
        self.config = self._read_config(declare_parameters(self, RECORDER))
        topics = Topics(self.config.namespace)
        self.session = BagWriterSession(
            self.config.output,
            storage=self.config.storage,
            overwrite=self.config.overwrite,
            custom_data={NAMESPACE_KEY: self.config.namespace,
                         'hev_recorder': 'hev_sim_node.bag.recorder_node'},
        ).open()
        self._subs: dict[str, Any] = {}
        self._clock_topic = self.resolve_topic_name(topics.clock)
        self._flush_sim_ns = int(round(self.config.flush_sim_period_s * 1e9))
        self._sim_flush = SimTimeFlush(self._flush_sim_ns)
        self._clock_warned = False
        self._ignored: set[str] = set()
        self._checked_hash: set[str] = set()
        self._received = 0
        self._counts_file: Path | None = None
        try:
            for row in TABLE:
                name = self.resolve_topic_name(topics.full(row.key))
                profile = PROFILES[row.qos]
                latched = profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                self._subscribe(name, row.msg_type, _sub_qos(True, latched), [bag_qos(profile)])
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            self._flush_timer = self.create_timer(
                self.config.flush_period_s, self.flush, clock=steady
            )
            self._discovery_timer = self.create_timer(
                self.config.discovery_period_s, self.discover, clock=steady
            )
        except BaseException:
            self.session.close()
            raise
        self.get_logger().info(
            f'recording {self.config.namespace}/* and {self._clock_topic} into '
            f'{self.config.output} ({self.config.storage.value}), flush every '
            f'{self.config.flush_period_s} s and every {self.config.flush_sim_period_s} s of '
            'simulated time'
        )

    # parameters ------------------------------------------------------------------------

    def _read_config(self, cfg: dict[str, Any]) -> RecorderConfig:
        output = cfg['output'] or str(default_output())
        return RecorderConfig(
            namespace=node_topic_namespace(self, cfg['namespace']),
            output=Path(output).expanduser(),
            storage=Storage.parse(cfg['storage']),
            overwrite=cfg['overwrite'],
            flush_period_s=cfg['flush_period_s'],
            flush_sim_period_s=cfg['flush_sim_period_s'],
            discovery_period_s=cfg['discovery_period_s'],
        )

    # recording -------------------------------------------------------------------------

    def _subscribe(
        self, topic: str, msgtype: str, qos: QoSProfile, offered: list[Qos]
    ) -> bool:
        if topic in self._subs or topic in self._ignored:
            return False
        try:
            msg_cls = message_class(msgtype)
        except (ImportError, AttributeError, ValueError):
            self._ignore(topic, f'type {msgtype!r} is not installed')
            return False
        try:
            self.session.add_topic(topic, msgtype, offered_qos=offered)
        except BagWriteError as exc:
            self._ignore(topic, str(exc))
            return False
        self._subs[topic] = self.create_subscription(
            msg_cls, topic, lambda data, t=topic: self._on_message(t, data), qos, raw=True
        )
        return True

    def _ignore(self, topic: str, reason: str) -> None:
        self._ignored.add(topic)
        self.get_logger().warning(f'not recording {topic}: {reason}')

    def _on_message(self, topic: str, data: bytes) -> None:
        self.session.write(topic, data, self.get_clock().now().nanoseconds)
        self._received += 1
        if topic == self._clock_topic and self._flush_sim_ns > 0:
            self._flush_on_sim_time(data)

    def _flush_on_sim_time(self, data: bytes) -> None:
        now_ns = clock_cdr_ns(data)
        if now_ns is not None and self._sim_flush.due(now_ns):
            self.session.flush()

    @property
    def received(self) -> int:
        """Messages recorded so far (all topics)."""
        return self._received

    def flush(self) -> None:
        """Make the bag durable up to now (timer callback, wall time)."""
        if self.session.is_open:
            self.session.flush()

    def _in_namespace(self, topic: str) -> bool:
        ns = self.config.namespace
        return ns == '/' or topic.startswith(ns + '/')

    def discover(self) -> None:
        """Subscribe to new topics under the namespace; check type hashes (timer callback)."""
        store = jazzy_typestore()
        self._check_clock_publishers()
        for name, types in self.get_topic_names_and_types():
            if name in self._subs:
                self._check_hash(name, store)
                continue
            if name in self._ignored or not self._in_namespace(name):
                continue
            pubs = self.get_publishers_info_by_topic(name)
            if not pubs:
                continue  # only subscribers so far: QoS unknown, look again later
            if len(types) != 1:
                self._ignore(name, f'published with several types {types}')
                continue
            reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs)
            latched = all(
                p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs
            )
            if self._subscribe(name, types[0], _sub_qos(reliable, latched),
                               [bag_qos(p.qos_profile) for p in pubs]):
                self.get_logger().info(f'discovered {name} ({types[0]}), recording it')
                self._check_hash(name, store)

    def _check_clock_publishers(self) -> None:
        """Warn (once) when several nodes publish the recorded clock: their times mix."""
        if self._clock_warned:
            return
        pubs = self.get_publishers_info_by_topic(self._clock_topic)
        if len(pubs) > 1:
            self._clock_warned = True
            names = ', '.join(sorted(f'{p.node_namespace.rstrip("/")}/{p.node_name}'
                                     for p in pubs))
            self.get_logger().warning(
                f'{self._clock_topic} has {len(pubs)} publishers ({names}): their simulation '
                'times mix in this bag; give each vehicle its own clock (-r /clock:=<ns>/clock, '
                'run_graph --namespaced-clock) or its own ROS_DOMAIN_ID')

    def _check_hash(self, topic: str, store: Any) -> None:
        if topic in self._checked_hash:
            return
        pubs = self.get_publishers_info_by_topic(topic)
        if not pubs:
            return
        self._checked_hash.add(topic)
        for p in pubs:
            if p.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT and topic in self._subs \
                    and self._subs[topic].qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                self.get_logger().warning(
                    f'{topic}: a best-effort publisher ({p.node_namespace}/{p.node_name}) is not '
                    'matched by the reliable recorder subscription; its messages are not recorded'
                )
            try:
                want = store.hash_rihs01(p.topic_type)
            except Exception:  # noqa: BLE001 - type unknown to the Jazzy store
                continue
            got = str(p.topic_type_hash)
            if got.startswith('RIHS01_') and got != want:
                self.get_logger().warning(
                    f'{topic}: publisher {p.node_name} has type hash {got}, the bag records the '
                    f'Jazzy hash {want} of {p.topic_type} (another distro?)'
                )

    def drain(self, executor: Executor) -> None:
        """Take what the middleware already holds (bounded: idle for 0.3 s of waits in a
        row, or 30 s in all: a backlog of RECORD_DEPTH messages a topic takes seconds). Idle
        counts the executor's own waits that brought nothing, not wall time, so a recorder
        descheduled on a busy machine does not stop early."""
        start = time.monotonic()
        seen = self._received
        idle_waits = 0
        while idle_waits * _DRAIN_WAIT_S < _DRAIN_IDLE_S \
                and time.monotonic() - start < _DRAIN_MAX_S:
            executor.spin_once(timeout_sec=_DRAIN_WAIT_S)
            if self._received != seen:
                seen, idle_waits = self._received, 0
            else:
                idle_waits += 1

    def close(self) -> dict[str, int]:
        """Close the bag, log the counts, write ``recorder_counts.json``. Idempotent."""
        for name in ('_flush_timer', '_discovery_timer'):
            timer = getattr(self, name, None)
            if timer is not None:
                timer.cancel()
        was_open = self.session.is_open
        counts = self.session.close()
        if was_open:
            out = self.config.output / COUNTS_FILE
            out.write_text(json.dumps(counts, indent=2, sort_keys=True) + '\n', encoding='utf-8')
            self._counts_file = out
            total = sum(counts.values())
            self.get_logger().info(f'closed {self.config.output}: {total} messages recorded')
            for topic, n in sorted(counts.items()):
                self.get_logger().info(f'  {topic}: {n}')
        return counts


def _spin(node: RecorderNode, executor: Executor, stop: StopRequest) -> None:
    while not stop.requested and rclpy.ok():
        executor.spin_once(timeout_sec=0.1)
    if stop.requested:
        node.get_logger().info(f'{stop.signal_name}: stopping')
        node.drain(executor)


def main(args: list[str] | None = None) -> int:
    """Run the recorder until SIGINT/SIGTERM; 0 on a clean close, 2 on a bad configuration."""
    stop = StopRequest()
    return run_node('recorder', RecorderNode, lambda n, e: _spin(n, e, stop),
                    (BagWriteError, TopicNameError, ParameterException, ValueError), args,
                    spec=RECORDER, stop=stop, on_exit=RecorderNode.close)


if __name__ == '__main__':
    sys.exit(main())
