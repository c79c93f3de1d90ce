"""QoS profiles of every topic, in one place (imports ``rclpy.qos`` only).

Use :func:`qos_for` (a fresh copy per call) or the module constants (do not mutate them)::

    node.create_publisher(Float64MultiArray, topics.state, qos_for('state'))

* ``STATE_QOS``: reliable, keep-last 1000, volatile. One message per plant sub-step;
  reliable so the recorder and the planner see every step. A reliable keep-last writer
  never blocks: a reader that falls more than ``depth`` samples behind loses the oldest. The
  plant runs NEDC at over 100x real time (40 messages per control step), so the depth covers
  100 control steps, about one second of wall time, of a recorder held up by the scheduler
  (a depth of 50 did lose messages on a loaded 2-core machine). Volatile: a late joiner
  gets no old states.
* ``COMMAND_QOS``: reliable, keep-last 1000, volatile. One message per control step, but in
  lockstep NEDC runs at over 100 steps per second of wall time, and a reader that has not
  matched the writer yet (a recorder discovered late) gets what it missed only by the
  writer's repair, up to Fast DDS's 3 s heartbeat later: 50 would cover half a second of
  it, 1000 covers the whole. The plant keeps at most ``max_lookahead_steps`` of them, so the
  depth does not grow its memory. Volatile: a late joiner must not act on old commands.
* ``PLAN_QOS`` / ``LATCHED_QOS``: reliable, keep-last 1, transient-local ("latched"): the plan
  and the end-of-route flag are published once, a late subscriber (the recorder, a tool)
  still gets the last one. A subscriber must also ask for transient-local to get it.
* ``CLOCK_QOS`` (publisher of ``/clock``): reliable, keep-last 1000 (as the state), volatile.
  rclpy's TimeSource (and rclcpp's ClockQoS) *subscribe* to ``/clock`` best-effort, keep-last 1; a
  reliable publisher is compatible with best-effort and reliable subscribers alike, while a
  best-effort publisher would not match a reliable subscriber. The rosbag2 recorder adapts
  its subscription to the publishers' offered QoS, so a reliable ``/clock`` is recorded
  without drops. ``CLOCK_SUB_QOS`` is the subscriber side that TimeSource uses.
"""

from __future__ import annotations

import copy

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .topics import TABLE

__all__ = [
    'STATE_DEPTH',
    'COMMAND_DEPTH',
    'STATE_QOS',
    'COMMAND_QOS',
    'PLAN_QOS',
    'LATCHED_QOS',
    'CLOCK_QOS',
    'CLOCK_SUB_QOS',
    'PROFILES',
    'qos_for',
    'describe',
]

STATE_DEPTH = 1000
"""Keep-last depth of the per-sub-step topics (state, soc, speed, /clock), in messages."""

COMMAND_DEPTH = 1000
"""Keep-last depth of the command topic (one message per control step), in messages."""


def _profile(
    depth: int, reliability: ReliabilityPolicy, durability: DurabilityPolicy
) -> QoSProfile:
    return QoSProfile(  # type: ignore[no-untyped-call]  # rclpy's constructor is unannotated
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=reliability,
        durability=durability,
    )


STATE_QOS = _profile(STATE_DEPTH, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
"""PlantState, soc, speed: reliable, keep-last 1000, volatile."""

COMMAND_QOS = _profile(COMMAND_DEPTH, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
"""PowertrainCommand: reliable, keep-last 1000, volatile."""

PLAN_QOS = _profile(1, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
"""PlannedTrajectory: reliable, keep-last 1, transient-local (published once)."""

LATCHED_QOS = _profile(1, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
"""route_done: reliable, keep-last 1, transient-local."""

CLOCK_QOS = _profile(STATE_DEPTH, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
"""/clock publisher: reliable, keep-last 1000, volatile (see the module docstring)."""

CLOCK_SUB_QOS = _profile(1, ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)
"""/clock subscriber as rclpy's TimeSource makes it: best-effort, keep-last 1, volatile."""

PROFILES: dict[str, QoSProfile] = {
    'STATE_QOS': STATE_QOS,
    'COMMAND_QOS': COMMAND_QOS,
    'PLAN_QOS': PLAN_QOS,
    'LATCHED_QOS': LATCHED_QOS,
    'CLOCK_QOS': CLOCK_QOS,
    'CLOCK_SUB_QOS': CLOCK_SUB_QOS,
}
"""Profiles by the name :data:`hev_msgs_py.topics.TABLE` uses."""


def qos_for(key: str) -> QoSProfile:
    """A copy of the profile of topic ``key`` (``'state'``, ``'plan'``, ... , ``'clock'``)."""
    for row in TABLE:
        if row.key == key:
            return copy.copy(PROFILES[row.qos])
    raise KeyError(f'no topic {key!r}; topics: {", ".join(r.key for r in TABLE)}')


def describe(profile: QoSProfile) -> str:
    """``'reliable, keep-last 1000, volatile'``: the profile in the words of the topic table."""
    reliability = {
        ReliabilityPolicy.RELIABLE: 'reliable',
        ReliabilityPolicy.BEST_EFFORT: 'best-effort',
    }.get(profile.reliability, profile.reliability.name.lower())
    if profile.history == HistoryPolicy.KEEP_LAST:
        history = f'keep-last {profile.depth}'
    else:
        history = profile.history.name.lower().replace('_', '-')
    durability = {
        DurabilityPolicy.VOLATILE: 'volatile',
        DurabilityPolicy.TRANSIENT_LOCAL: 'transient-local',
    }.get(profile.durability, profile.durability.name.lower())
    return f'{reliability}, {history}, {durability}'
