"""Replay node: publish the messages of a bag back onto their topics, then exit.

Executable ``replay`` (``python -m hev_sim_node.bag.replay_node``)::

    replay --ros-args -p bag:=out/bags/run_1 -p rate:=0.0 -r __ns:=/hev_replay

``replay --help`` lists the parameters (read-only, with ranges, validated in
:data:`hev_sim_node.plant.node_params.REPLAY`):

* ``bag`` (str, required): bag folder (or ``.mcap``/``.db3`` file), see :mod:`.bagio`;
* ``rate`` (float, 1.0): real-time factor on the recorded time stamps; ``0.0`` = as fast as
  possible (no flow control: a subscriber whose keep-last depth is below a burst, or that
  takes longer per message than the replay, drops messages, as with ``ros2 bag play``; use
  a rate > 0 for such subscribers);
* ``namespace`` (str, ``''``): publish the recorded namespace's topics under this namespace
  instead; ``''`` keeps the recorded names, or with ``--ros-args -r __ns:=/NS`` uses ``/NS``.
  The recorded namespace is the bag's
  ``custom_data.hev_namespace`` (written by the recorder) or the parent of its ``.../state``;
* ``publish_clock`` (bool, True): replay the recorded ``/clock`` (also when ``topics`` does
  not name it); if the bag has none,
  publish a ``/clock`` with the bag time stamp before each message of a new time stamp. False:
  no ``/clock`` at all;
* ``topics`` (str[], all): replay only these topics (recorded names or table keys such as
  ``'state'``);
* ``wait_for_subscribers_s`` (float, 1.0): before the first message, wait until every
  publisher has a subscriber, at most this long, then 0.5 s more for discovery to settle on
  the subscriber side (volatile topics lose what is published before a subscriber matched).

Messages are published raw (the recorded CDR bytes) in time-stamp order with the QoS of
:mod:`hev_msgs_py.qos` for the topics of the table, the recorded offered QoS otherwise. With
``rate`` > 0 no message goes out before its time on the schedule; the log line ``paced at
rate ...`` gives the recorded and the wall span and how far behind the schedule the replay
fell at most (a busy machine). The
run is bounded: the bag's duration / ``rate`` plus the waits. At the end the node waits (at
most 5 s) for reliable subscribers to acknowledge, logs the counts per topic and exits with 0;
2 for a bad parameter or an unreadable bag.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosReliability

from hev_msgs_py.errors import TopicNameError
from hev_msgs_py.qos import qos_for
from hev_msgs_py.topics import CLOCK_TOPIC, TABLE, validate_namespace

from .bagio import CLOCK, BagInfo, BagReadError, bag_info, iter_messages, value_cdr
from ..plant.node_signals import StopRequest
from .recorder_node import message_class
from ..plant.node_params import REPLAY
from ..plant.ros_executor import declare_parameters, run_node

__all__ = ['ReplayTopic', 'remap', 'plan_topics', 'ReplayNode', 'main']

_ACK_TIMEOUT_S = 5.0
_FALLBACK_DEPTH = 100
_SETTLE_S = 0.5


@dataclass(frozen=True)
class ReplayTopic:
    """One replayed topic: recorded name, published name, type, QoS."""

    recorded: str
    published: str
    msgtype: str
    qos: QoSProfile


def remap(topic: str, recorded_ns: str, target_ns: str) -> str:
    """``topic`` moved from ``recorded_ns`` to ``target_ns`` (unchanged outside it)."""
    if not target_ns or not recorded_ns or recorded_ns == target_ns:
        return topic
    if recorded_ns == '/':
        rest = topic
    elif topic.startswith(recorded_ns + '/'):
        rest = topic[len(recorded_ns):]
    else:
        return topic
    return rest if target_ns == '/' else target_ns + rest


def _key_of(topic: str, recorded_ns: str) -> str | None:
    """The :data:`TABLE` key of a recorded topic, if it is one."""
    for row in TABLE:
        if row.topic.startswith('/'):
            if topic == row.topic:
                return row.key
        elif recorded_ns and topic == (f'/{row.topic}' if recorded_ns == '/'
                                       else f'{recorded_ns}/{row.topic}'):
            return row.key
    return None


def _qos_from_bag(offered: Sequence[Qos]) -> QoSProfile:
    reliable = bool(offered) and all(q.reliability == QosReliability.RELIABLE for q in offered)
    latched = bool(offered) and all(
        q.durability == QosDurability.TRANSIENT_LOCAL for q in offered
    )
    depth = max([q.depth for q in offered if q.depth > 0] or [_FALLBACK_DEPTH])
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable or not offered
        else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def plan_topics(
    info: BagInfo, *, namespace: str = '', topics: Sequence[str] = (), publish_clock: bool = True
) -> list[ReplayTopic]:
    """The topics to replay (those with messages), their published names and QoS.

    Raises:
        BagReadError: a topic of ``topics`` is not in the bag.
        TopicNameError: ``namespace`` is not a valid namespace.
    """
    if namespace:
        validate_namespace(namespace)
    keys = {row.key for row in TABLE}
    selected: list[str] = []
    for t in topics:
        name = t
        if t not in info.topics and t in keys:
            name = next((n for n in info.topics if _key_of(n, info.namespace) == t), t)
        if name not in info.topics:
            have = ', '.join(sorted(info.topics)) or 'none'
            raise BagReadError(f'bag {str(info.path)!r} has no topic {t!r}; topics: {have}')
        selected.append(name)
    names = selected or list(info.topics)
    if publish_clock and CLOCK_TOPIC in info.topics and CLOCK_TOPIC not in names:
        names.append(CLOCK_TOPIC)  # publish_clock: /clock goes with any selection
    out: list[ReplayTopic] = []
    for name in names:
        t = info.topics[name]
        if (name == CLOCK_TOPIC and not publish_clock) or t.count == 0:
            continue
        key = _key_of(name, info.namespace)
        qos = qos_for(key) if key is not None else _qos_from_bag(t.offered_qos)
        out.append(ReplayTopic(name, remap(name, info.namespace, namespace), t.msgtype, qos))
    return out


class ReplayNode(Node):
    """Publishes the messages of a bag (see the module docstring); :meth:`run` does it."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('hev_replay', **kwargs)
        cfg = declare_parameters(self, REPLAY)       # read-only, validated (node_params.py)
        self.rate = cfg['rate']
        self.wait_s = cfg['wait_for_subscribers_s']
        topics = list(cfg['topics'])
        self.publish_clock = cfg['publish_clock']
        bag = cfg['bag']
        self.bag = bag
        self.info = bag_info(bag)
        if self.info.message_count == 0:
            raise BagReadError(f'bag {bag!r} is empty: nothing to replay')
        # -r __ns:=/NS replays the recorded namespace's topics under /NS (the parameter wins)
        target = cfg['namespace'] or ('' if self.get_namespace() == '/' else self.get_namespace())
        self.plan = plan_topics(self.info, namespace=target, topics=topics,
                                publish_clock=self.publish_clock)
        self.publishers_: dict[str, Any] = {}
        for t in self.plan:
            try:
                cls = message_class(t.msgtype)
            except (ImportError, AttributeError, ValueError):
                self.get_logger().warning(f'not replaying {t.recorded}: type {t.msgtype} '
                                          'is not installed')
                continue
            self.publishers_[t.recorded] = self.create_publisher(cls, t.published, t.qos)
        self.synth_clock = None
        if self.publish_clock and CLOCK_TOPIC not in self.info.topics:
            self.synth_clock = self.create_publisher(message_class(CLOCK), CLOCK_TOPIC,
                                                     qos_for('clock'))
        self.counts: dict[str, int] = {t.published: 0 for t in self.plan
                                       if t.recorded in self.publishers_}
        self._names = {t.recorded: t.published for t in self.plan}
        self._reliable = {t.recorded: t.qos.reliability == ReliabilityPolicy.RELIABLE
                          for t in self.plan}
        self.pacing: dict[str, float] = {}
        """rate > 0: recorded_s, wall_s (first to last message) and behind_max_s of the run."""

    def _wait_for_subscribers(self, stop: Any) -> None:
        deadline = time.monotonic() + self.wait_s
        pubs = list(self.publishers_.values())
        while time.monotonic() < deadline and not stop.requested:
            if all(p.get_subscription_count() > 0 for p in pubs):
                break
            time.sleep(0.02)
        missing = [p.topic_name for p in pubs if p.get_subscription_count() == 0]
        if missing:
            self.get_logger().info(f'no subscriber yet on {", ".join(missing)}; replaying anyway')
        if len(missing) < len(pubs):
            # The publisher sees a subscriber before that subscriber has matched the
            # publisher; samples sent in between are repaired only at the next heartbeat
            # (Fast DDS: 3 s) or lost once keep-last overwrites them. Let discovery settle.
            time.sleep(_SETTLE_S)

    def run(self, stop: Any) -> dict[str, int]:
        """Publish every selected message in time order; return the counts per published topic."""
        self._wait_for_subscribers(stop)
        t0_bag: int | None = None
        t0_wall = time.monotonic()
        last_clock = -1
        last_bag, last_wall, behind_s = 0, t0_wall, 0.0
        for msg in iter_messages(self.bag, list(self.publishers_)):
            if stop.requested:
                break
            if t0_bag is None:
                t0_bag, t0_wall = msg.timestamp_ns, time.monotonic()
            if self.rate > 0.0:
                target = t0_wall + (msg.timestamp_ns - t0_bag) * 1e-9 / self.rate
                while not stop.requested:
                    left = target - time.monotonic()
                    if left <= 0.0:
                        break
                    time.sleep(min(left, 0.05))
                last_bag, last_wall = msg.timestamp_ns, time.monotonic()
                behind_s = max(behind_s, last_wall - target)
            if self.synth_clock is not None and msg.timestamp_ns != last_clock:
                self.synth_clock.publish(value_cdr(CLOCK, msg.timestamp_ns))
                last_clock = msg.timestamp_ns
            self.publishers_[msg.topic].publish(msg.data)
            self.counts[self._names[msg.topic]] += 1
        deadline = time.monotonic() + _ACK_TIMEOUT_S
        for topic, pub in self.publishers_.items():
            left = max(0.0, deadline - time.monotonic())
            if self._reliable[topic] and not pub.wait_for_all_acked(Duration(seconds=left)):
                self.get_logger().warning(f'{pub.topic_name}: not every message acknowledged')
        total = sum(self.counts.values())
        if self.rate > 0.0 and t0_bag is not None:
            # the replay's own account of its pacing: never ahead of the schedule by
            # construction; how far behind it fell (a busy machine) is reported, not hidden
            recorded_s = (last_bag - t0_bag) * 1e-9
            self.pacing = {'recorded_s': recorded_s, 'wall_s': last_wall - t0_wall,
                           'behind_max_s': behind_s}
            self.get_logger().info(
                f'paced at rate {self.rate:g}: {recorded_s:.4f} s of recorded time in '
                f'{last_wall - t0_wall:.4f} s of wall time (schedule '
                f'{recorded_s / self.rate:.4f} s, never ahead of it, at most {behind_s:.4f} s '
                'behind)')
        self.get_logger().info(f'replayed {total} messages from {self.bag}')
        for name, n in sorted(self.counts.items()):
            self.get_logger().info(f'  {name}: {n}')
        return dict(self.counts)


def main(args: list[str] | None = None) -> int:
    """Replay the bag once; 0 when done (or stopped by SIGINT/SIGTERM), 2 on a bad setup."""
    stop = StopRequest()
    return run_node('replay', ReplayNode, lambda n, _e: n.run(stop),
                    (BagReadError, TopicNameError, ParameterException, ValueError), args,
                    spec=REPLAY, stop=stop)


if __name__ == '__main__':
    sys.exit(main())
