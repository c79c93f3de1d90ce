"""Topic names of the HEV node graph and the table the README shows (ROS-free).

All topics but ``/clock`` live under one namespace (default ``/hev``)::

    >>> t = Topics()
    >>> t.state, t.command, t.plan, t.clock
    ('/hev/state', '/hev/command', '/hev/plan', '/clock')

QoS profiles are in :mod:`hev_msgs_py.qos` (which imports rclpy); the table names them and
summarises them in words, and a test checks the words against the profiles.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace

from .errors import TopicNameError
from .schemas import PLANNED_TRAJECTORY, PLANT_STATE, POWERTRAIN_COMMAND

__all__ = [
    'DEFAULT_NAMESPACE',
    'CLOCK_TOPIC',
    'TopicRow',
    'TABLE',
    'Topics',
    'validate_namespace',
    'join_topic',
    'markdown_table',
    'compact_markdown_table',
]

DEFAULT_NAMESPACE = '/hev'
CLOCK_TOPIC = '/clock'
"""Simulation time, ``rosgraph_msgs/Clock``; global by ROS convention (``use_sim_time``)."""

FLOAT64_MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'
FLOAT64 = 'std_msgs/msg/Float64'
BOOL = 'std_msgs/msg/Bool'
CLOCK = 'rosgraph_msgs/msg/Clock'

_PLANT = 'hev_sim_node (plant)'
_PLANNER = 'hev_dp_planner (planner)'
_RECORDER = 'rosbag2 recorder'


@dataclass(frozen=True)
class TopicRow:
    """One topic of the graph.

    Attributes:
        key: attribute of :class:`Topics` (``'state'``).
        topic: name relative to the namespace (``'state'``), or absolute (``'/clock'``).
        msg_type: ROS 2 type (``'std_msgs/msg/Float64MultiArray'``).
        schema: schema label on a Float64MultiArray, ``''`` for plain messages.
        qos: name of the profile in :mod:`hev_msgs_py.qos` (``'STATE_QOS'``).
        qos_summary: the profile in words (``'reliable, keep-last 1000, volatile'``).
        publisher: the node (package) that publishes it.
        subscribers: who reads it.
        rate: how often it is published.
        description: what it carries, units included.
    """

    key: str
    topic: str
    msg_type: str
    schema: str
    qos: str
    qos_summary: str
    publisher: str
    subscribers: str
    rate: str
    description: str


_RELIABLE_1000 = 'reliable, keep-last 1000, volatile'
_SCALAR_RATE = ('lockstep: once per control step (1 Hz of simulated time; every sub-step is in '
                'state); realtime: 10 Hz of simulated time (state_rate_hz)')
_LATCHED_1 = 'reliable, keep-last 1, transient-local'

TABLE: tuple[TopicRow, ...] = (
    TopicRow(
        'state', 'state', FLOAT64_MULTI_ARRAY, PLANT_STATE.label, 'STATE_QOS', _RELIABLE_1000,
        _PLANT, f'{_PLANNER}, {_RECORDER}', '10 Hz of simulated time (state_rate_hz)',
        'plant state after each sub-step (speeds rad/s, torques N*m, SOC, fuel g, mode, clutches, '
        'command counters)',
    ),
    TopicRow(
        'command', 'command', FLOAT64_MULTI_ARRAY, POWERTRAIN_COMMAND.label, 'COMMAND_QOS',
        _RELIABLE_1000, _PLANNER, f'{_PLANT}, {_RECORDER}',
        'once per control step (1 Hz); sent up to early_steps (3) steps ahead of its step',
        'clutch pair and torque/speed requests for plant step step_index',
    ),
    TopicRow(
        'plan', 'plan', FLOAT64_MULTI_ARRAY, PLANNED_TRAJECTORY.label, 'PLAN_QOS', _LATCHED_1,
        _PLANNER, f'{_RECORDER}, tools', 'once (latched)',
        'the DP planned trajectory: header + one PlanPoint row per step (2-D layout)',
    ),
    TopicRow(
        'soc', 'soc', FLOAT64, '', 'STATE_QOS', _RELIABLE_1000, _PLANT, f'{_RECORDER}, tools',
        _SCALAR_RATE, 'battery state of charge (fraction, 0..1) = PlantState.soc',
    ),
    TopicRow(
        'speed', 'speed', FLOAT64, '', 'STATE_QOS', _RELIABLE_1000, _PLANT, f'{_RECORDER}, tools',
        _SCALAR_RATE, 'vehicle speed, m/s = PlantState.v_m_s',
    ),
    TopicRow(
        'route_done', 'route_done', BOOL, '', 'LATCHED_QOS', _LATCHED_1, _PLANT,
        f'{_PLANNER}, {_RECORDER}, launch', 'once at the end of the route (latched)',
        'true once the plant has run the last step of the route',
    ),
    TopicRow(
        'clock', CLOCK_TOPIC, CLOCK, '', 'CLOCK_QOS', _RELIABLE_1000,
        _PLANT, 'every node with use_sim_time, rosbag2 recorder',
        'with every state (10 Hz of simulated time)',
        'simulation time (s, ns) of the plant; global, not namespaced',
    ),
)
"""Every topic of the graph; :func:`markdown_table` renders it."""

_NAME_CHARS = re.compile(r'[A-Za-z0-9_/]*')


def validate_namespace(namespace: object) -> str:
    """``namespace`` if it is a valid absolute ROS 2 namespace, else :class:`TopicNameError`.

    Rules: a string starting with ``'/'``; only ``A-Z a-z 0-9 _ /``; no ``'//'``; no trailing
    ``'/'`` (except the root namespace ``'/'`` itself); no token starting with a digit.
    """
    if not isinstance(namespace, str):
        raise TopicNameError(
            f'namespace {namespace!r}: must be a string such as {DEFAULT_NAMESPACE!r}, '
            f'not {type(namespace).__name__}'
        )
    ns = namespace
    fix = f"write it like '{DEFAULT_NAMESPACE}' or '/fleet/car_1'"
    if not ns.startswith('/'):
        raise TopicNameError(f'namespace {ns!r}: must start with "/"; {fix}')
    if _NAME_CHARS.fullmatch(ns) is None:
        bad = sorted({c for c in ns if _NAME_CHARS.fullmatch(c) is None})
        raise TopicNameError(
            f'namespace {ns!r}: may hold only letters, digits, "_" and "/", found {bad}; {fix}'
        )
    if ns == '/':
        return ns
    if '//' in ns:
        raise TopicNameError(f'namespace {ns!r}: must not contain "//"; {fix}')
    if ns.endswith('/'):
        raise TopicNameError(f'namespace {ns!r}: must not end with "/"; {fix}')
    for token in ns[1:].split('/'):
        if token[0].isdigit():
            raise TopicNameError(
                f'namespace {ns!r}: token {token!r} starts with a digit, which ROS 2 '
                f'forbids; {fix}'
            )
    return ns


def join_topic(namespace: str, topic: str) -> str:
    """``topic`` under ``namespace``: an absolute topic stays as it is; the root (or an empty)
    namespace gives ``/topic``. Not validated (a bag's namespace is taken as recorded)."""
    if topic.startswith('/'):
        return topic
    return f'/{topic}' if namespace in ('', '/') else f'{namespace}/{topic}'


@dataclass(frozen=True)
class Topics:
    """Full topic names under ``namespace`` (validated; :class:`TopicNameError` if invalid)."""

    namespace: str = DEFAULT_NAMESPACE

    def __post_init__(self) -> None:
        validate_namespace(self.namespace)

    def full(self, key: str) -> str:
        """Full name of the topic ``key`` (a :data:`TABLE` key, e.g. ``'state'``)."""
        for row in TABLE:
            if row.key == key:
                return self._join(row.topic)
        raise KeyError(f'no topic {key!r}; topics: {", ".join(r.key for r in TABLE)}')

    def _join(self, topic: str) -> str:
        return join_topic(self.namespace, topic)

    @property
    def state(self) -> str:
        """PlantState topic (Float64MultiArray)."""
        return self.full('state')

    @property
    def command(self) -> str:
        """PowertrainCommand topic (Float64MultiArray)."""
        return self.full('command')

    @property
    def plan(self) -> str:
        """PlannedTrajectory topic (Float64MultiArray, transient-local)."""
        return self.full('plan')

    @property
    def soc(self) -> str:
        """Battery SOC topic (Float64, fraction)."""
        return self.full('soc')

    @property
    def speed(self) -> str:
        """Vehicle speed topic (Float64, m/s)."""
        return self.full('speed')

    @property
    def route_done(self) -> str:
        """End-of-route flag topic (Bool, transient-local)."""
        return self.full('route_done')

    @property
    def clock(self) -> str:
        """``/clock`` (global)."""
        return CLOCK_TOPIC

    def all(self) -> dict[str, str]:
        """Every topic key -> full name."""
        return {row.key: self._join(row.topic) for row in TABLE}

    def table(self) -> tuple[TopicRow, ...]:
        """:data:`TABLE` with full names in ``topic``."""
        return tuple(replace(row, topic=self._join(row.topic)) for row in TABLE)


def markdown_table(namespace: str = DEFAULT_NAMESPACE) -> str:
    """The topic table as Markdown (topic, type, schema, QoS, publisher, subscribers, rate,
    description), with full names under ``namespace``."""
    rows = Topics(namespace).table()
    out = [
        '| topic | type | schema | QoS | publisher | subscribers | rate | description |',
        '|---|---|---|---|---|---|---|---|',
    ]
    for r in rows:
        schema = f'`{r.schema}`' if r.schema else '-'
        out.append(
            f'| `{r.topic}` | `{r.msg_type}` | {schema} | `{r.qos}`: {r.qos_summary} | '
            f'{r.publisher} | {r.subscribers} | {r.rate} | {r.description} |'
        )
    return '\n'.join(out) + '\n'


def compact_markdown_table(namespace: str = DEFAULT_NAMESPACE) -> str:
    """The short topic table of the README (topic, type, schema, QoS in words, publishing
    node), with full names under ``namespace``; :func:`markdown_table` is the full one."""
    rows = Topics(namespace).table()
    out = ['| topic | type | schema | QoS | publisher |', '|---|---|---|---|---|']
    for r in rows:
        schema = f'`{r.schema}`' if r.schema else '-'
        node = r.publisher.split('(', 1)[-1].rstrip(')')
        out.append(f'| `{r.topic}` | `{r.msg_type}` | {schema} | {r.qos_summary} | {node} |')
    return '\n'.join(out) + '\n'
