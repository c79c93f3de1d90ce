"""Plant node: integrates the powertrain and publishes speeds, SoC and ``/clock``.

Executable ``plant`` (``ros2 run hev_sim_node plant``)::

    plant --ros-args -p route:=nedc -p pacing:=lockstep -p soc0:=0.6

The physics is :class:`hev_sim_node.model.simulation.Powertrain`; command handling is
:class:`hev_sim_node.plant.plant_core.PlantCore`. This node wires parameters, topics and timers.

The node and its topics sit in ``/hev``; ``--ros-args -r __ns:=/car1`` moves both. ``plant
--help`` lists the parameters (declared read-only with ranges in
:data:`hev_sim_node.plant.node_params.PLANT`, validated there):

* ``vehicle_file`` (str, '' = the built-in paper prototype), ``route`` (str, 'nedc',
  'japan_10_15' or a CSV path), ``soc0`` (0.6), ``coefficients`` ('consistent' | 'paper');
* ``namespace`` ('': deprecated alias of ``-r __ns:=``), ``control_dt_s`` (1.0),
  ``state_rate_hz`` (10.0, simulated time);
* ``pacing``: 'lockstep' (as fast as possible: each control step waits for its command, at
  most ``lockstep_timeout_s``, then holds the last one and counts a miss) or 'realtime'
  (``real_time_factor`` x real time, the latest command held; the schedule starts when the
  command for step 0 is there, or after ``lockstep_start_timeout_s``);
* ``lockstep_timeout_s`` (10.0, wall time): how long a lockstep step waits for its command.
  Only time the plant itself spends waiting counts: a gap of more than ``STALL_S`` between
  two looks at its subscription (the plant descheduled on a busy machine) counts as
  ``STALL_S``, and before a miss is counted everything the middleware already holds is
  taken. The default covers a controller held up by the scheduler and a sample that Fast
  DDS repairs only at its next heartbeat (every 3 s: a message sent while discovery is still
  matching), so a slow machine makes a lockstep run slower, never different; a short value
  (0.1-1 s) suits a controller you expect to die (the fault tests);
* ``lockstep_start_timeout_s`` (10.0, wall time): the same for the route's first step (step
  0, and the start of the real-time schedule), whose command comes while discovery is still
  matching the controller's endpoints (a repair at the next heartbeat, 3 s): a short
  ``lockstep_timeout_s`` for a controller expected to die does not turn a slow start into a
  miss;
* ``late_grace_s`` (1.0, wall time; real-time pacing only): a command for the step just left
  that arrives within this long after the step ended is accepted as late (counted in
  ``late_commands``, acting from the next sub-step) instead of being rejected as stale; its
  step still counts a miss. 0 turns it off;
* ``hold_timeout_s`` (3.0, simulated): without any accepted command for that long the plant
  applies the safe command (EV, no machine torque, braking to standstill);
* ``max_lookahead_steps`` (10): commands are kept for the current step and the next ones up
  to this many steps ahead (one per step, the last received wins); others are rejected as
  stale, so a controller flooding the topic cannot grow the plant's memory;
* ``min_subscribers`` (0), ``min_clock_subscribers`` (0): wait (at most ``start_timeout_s``
  of wall time) until the state and ``/clock`` publishers have matched that many
  subscriptions and the command subscription has matched a publisher before starting (the
  launcher asks for the recorder and the planner);
* ``exit_when_done`` (True): leave after the route, once ``route_done`` is published;
* ``summary_file`` (''): a JSON file for the run's totals: real-time factor, counts
  (``missed_commands``, ``rejected``, ``late_commands``, ``safe_steps``), the lag
  (``command_latency_s``: wall time from a boundary state to the first accepted command of
  that step, max and mean, commands sent before their state not counted;
  ``lockstep_stalls``: the plant's own gaps beyond ``STALL_S``; ``realtime_max_lag_s`` and
  ``realtime_given_up_s``) and ``timing_s`` (integrate, publish, wait).

The plant is the ``/clock`` source; it publishes, per sub-step, ``/clock`` and the
PlantState, and plain ``std_msgs/Float64`` SoC and vehicle speed per sub-step with real-time
pacing and per control step in lockstep (each is a field of every state, so nothing is
lost; in lockstep they were 45 % of the messages the recorder takes): exactly
``n_steps * substeps + 1``
states per route (the initial one and one per sub-step), whatever the controllers do. It
never publishes in answer to a command, and it never repeats a state: a controller that
missed one (or joins late) answers the next step boundary while the plant holds the last
command and then applies the safe command. Remapping ``/clock`` (``-r /clock:=/ns/clock``)
gives a vehicle its own simulation time (several vehicles on one ROS domain).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool, Float64, Float64MultiArray

from hev_msgs_py.convert import bool_msg, from_msg, rows_to_msgs, to_msg
from hev_msgs_py.errors import SchemaError
from hev_msgs_py.qos import CLOCK_QOS, COMMAND_QOS, LATCHED_QOS, STATE_QOS
from hev_msgs_py.schemas import REJECTION_COUNTERS, PlantState, PowertrainCommand
from hev_msgs_py.topics import DEFAULT_NAMESPACE, Topics

from ..model.cycles import get_cycle
from ..errors import HevModelError
from .node_params import PLANT, substeps_of
from ..model.params import load_vehicle_params
from .plant_core import PlantCore
from .ros_executor import declare_parameters, node_topic_namespace, run_node
from ..model.vehicle_check import check_components

__all__ = ['PlantNode', 'main']

MAX_CATCH_UP = 10
"""Real-time pacing: most sub-steps one timer tick runs to catch up with the schedule."""
MAX_LAG_S = 0.5
"""Real-time pacing: wall-time lag behind the schedule beyond which the plant gives up."""
MAX_TICK_S = 0.02
"""Real-time pacing: longest timer period (the schedule, not the timer, sets the pace)."""
STALL_S = 0.1
"""Lockstep: a gap between two looks for the command longer than this (the plant itself did
not run) counts as this much of ``lockstep_timeout_s``."""
DRAIN_EVENTS = 200
"""Lockstep: events taken from the executor, at most, before a miss is counted."""
ACK_TIMEOUT_S = 30.0
"""After the route: wall time, at most, to wait until every subscriber acknowledged (a
recorder on a busy machine can be seconds behind; what the plant's writers hold when it
leaves is lost to it). The wait ends early once no subscriber is left."""
LATENCY_STEPS = 32
"""Boundary-state publication times kept for the command latency (steps)."""

_TIME, _V, _SOC = (PlantState.SCHEMA.index(n) for n in ('time_s', 'v_m_s', 'soc'))


class PlantNode(Node):
    """Thin ROS wrapper around :class:`PlantCore`."""

    def __init__(self) -> None:
        super().__init__('plant', namespace=DEFAULT_NAMESPACE)   # -r __ns:=/NS moves it
        cfg = declare_parameters(self, PLANT)        # read-only, validated (node_params.py)
        self.pacing = str(cfg['pacing'])
        rate, dt = cfg['state_rate_hz'], cfg['control_dt_s']
        substeps = substeps_of(rate, dt)
        self.rtf = cfg['real_time_factor']
        params = load_vehicle_params(cfg['vehicle_file'] or None)
        cycle = get_cycle(cfg['route'], dt_s=dt)
        try:
            self.core = PlantCore(params, cycle, cfg['soc0'], dt, substeps,
                                  cfg['coefficients'], cfg['hold_timeout_s'],
                                  max_lookahead_steps=cfg['max_lookahead_steps'])
        except ValueError as exc:
            raise HevModelError(str(exc)) from None
        check_components(self.core.powertrain.components)
        self.topics = Topics(node_topic_namespace(self, cfg['namespace']))
        # the name after remapping (-r /clock:=/ns/clock), for the log
        self.clock_topic = self.resolve_topic_name(self.topics.clock)
        self.lockstep_timeout_s = cfg['lockstep_timeout_s']
        self.lockstep_start_timeout_s = cfg['lockstep_start_timeout_s']
        self.late_grace_s = cfg['late_grace_s']
        self.min_subscribers = cfg['min_subscribers']
        self.min_clock_subscribers = cfg['min_clock_subscribers']
        self.start_timeout_s = cfg['start_timeout_s']
        self.exit_when_done = cfg['exit_when_done']
        self.summary_file = cfg['summary_file']

        self.pub_clock = self.create_publisher(Clock, self.topics.clock, CLOCK_QOS)
        self.pub_state = self.create_publisher(Float64MultiArray, self.topics.state, STATE_QOS)
        self.pub_soc = self.create_publisher(Float64, self.topics.soc, STATE_QOS)
        self.pub_speed = self.create_publisher(Float64, self.topics.speed, STATE_QOS)
        self.pub_done = self.create_publisher(Bool, self.topics.route_done, LATCHED_QOS)
        self.sub_cmd = self.create_subscription(Float64MultiArray, self.topics.command,
                                                self._on_command, COMMAND_QOS)
        self.published = {'state': 0, 'clock': 0, 'soc': 0, 'speed': 0}
        self.timing = {'integrate_s': 0.0, 'publish_s': 0.0}
        # lockstep: SoC and speed at the control rate (each equals a field of every state,
        # and the state carries every sub-step); real-time pacing: with every state
        self.scalars_every_substep = self.pacing == 'realtime'
        self.steps_waited = 0                        # lockstep: steps whose command came late
        self._waiting = False
        self._schedule_started = False               # real-time pacing: first command there
        self.timing = {'integrate_s': 0.0, 'publish_s': 0.0, 'wait_s': 0.0}
        self._spin_executor: Executor | None = None  # set by _spin (lockstep drains it)
        # lockstep: time waited for the current step's command (stalls capped), last look
        self._waited_s = 0.0
        self._t_look = 0.0
        self.stalls = {'count': 0, 'wall_s': 0.0}    # lockstep: the plant's own stalls
        # wall time each recent boundary state went out (command latency, late grace)
        self._boundary_wall: dict[int, float] = {}
        self.latency = {'n': 0, 'sum_s': 0.0, 'max_s': 0.0, 'max_step': -1}
        self._latency_step = -1
        self.max_lag_s = 0.0                         # real-time pacing: worst lag seen
        self.started = False
        self._ready_since: float | None = None
        self.finished = False
        self.t_start_wall = time.monotonic()
        self.wall_run_s = 0.0
        self.behind_s = 0.0                          # real-time pacing: wall time given up
        self._t_run0 = 0.0
        # lockstep runs from main()'s loop; real-time pacing from a wall timer
        # (ticks at least every 20 ms, so a sub-step starts at most that late even at 1x)
        self.timer = None if self.pacing == 'lockstep' else \
            self.create_timer(min(dt / substeps / self.rtf, MAX_TICK_S), self.tick)
        self.get_logger().info(
            f'plant: route {cycle.name} ({self.core.n_steps} steps of {dt:g} s), '
            f'{self.pacing} pacing, {rate:g} Hz state, namespace {self.topics.namespace}, '
            f'clock {self.clock_topic}')

    # ------------------------------------------------------------------ callbacks
    def _on_command(self, msg: Float64MultiArray) -> None:
        try:
            cmd = from_msg(msg, PowertrainCommand)
        except SchemaError as exc:
            reason = self.core.reject(exc)
            self.get_logger().warning(f'command rejected ({reason}): {exc}',
                                      throttle_duration_sec=1.0)
            return
        core = self.core
        k = cmd.step_index
        now = time.monotonic()
        # real-time pacing: the step just left, within the grace time after its end
        left_at = self._boundary_wall.get(core.step_index)
        late_ok = (self.pacing == 'realtime' and k == core.step_index - 1
                   and left_at is not None and now - left_at <= self.late_grace_s)
        reason = core.offer(cmd, late_ok=late_ok)
        if reason is None and k > self._latency_step and k in self._boundary_wall:
            # the first accepted command of each step: wall time after its boundary state
            self._latency_step = k
            lat = now - self._boundary_wall[k]
            self.latency['n'] += 1
            self.latency['sum_s'] += lat
            if lat > self.latency['max_s']:
                self.latency['max_s'], self.latency['max_step'] = lat, k
        if reason is not None:
            self.get_logger().warning(f'command for step {cmd.step_index} rejected ({reason})',
                                      throttle_duration_sec=1.0)

    def _ready(self) -> bool:
        # matched endpoints, not the graph's view: the graph (ros_discovery_info) can list a
        # publisher whose writer this subscription has not matched yet, and what it sends
        # until then arrives only seconds later, by the writer's repair
        subs = self.pub_state.get_subscription_count()
        clock_subs = self.pub_clock.get_subscription_count()
        pubs = self.sub_cmd.get_publisher_count()
        if subs >= self.min_subscribers and clock_subs >= self.min_clock_subscribers \
                and pubs >= 1:
            # the other side of each match may lag this one: settle
            if self._ready_since is None:
                self._ready_since = time.monotonic()
            return time.monotonic() - self._ready_since >= 0.5
        self._ready_since = None
        if time.monotonic() - self.t_start_wall > self.start_timeout_s:
            self.get_logger().warning(f'starting without waiting further: {subs} state '
                                      f'subscriber(s), {pubs} command publisher(s)')
            return True
        return False

    def tick(self) -> None:
        """Advance whatever is due (called by the timer or by main()'s lockstep loop)."""
        if self.finished:
            return
        if not self.started:
            if not self._ready():
                return
            self.started = True
            self._t_run0 = time.monotonic()
            self._publish(self.core.state_message())
            self._boundary_wall[0] = self._t_look = time.monotonic()
            return
        if self.core.done:
            self._finish()
            return
        if self.pacing == 'lockstep':
            self._tick_lockstep()
        else:
            if not self._schedule_started:
                # the schedule starts once the controller answered the initial state (at
                # most lockstep_start_timeout_s): a command that discovery still holds back would
                # otherwise come after its step, at 50x for the first 25 steps
                if not self.core.has_command_for(0) and \
                        time.monotonic() - self._boundary_wall.get(0, 0.0) \
                        < self.lockstep_start_timeout_s:
                    return
                self._schedule_started = True
                self._t_run0 = time.monotonic()
            self._tick_realtime()
            if self.core.done:
                self._finish()                       # now, not a tick later

    def can_step(self) -> bool:
        """Lockstep: the next tick runs a step (its command is here) or ends the route."""
        core = self.core
        return self.started and not self.finished and (core.done
                                                         or core.has_command_for(core.step_index))

    def _tick_lockstep(self) -> None:
        """Run the step once its command is here; without one, wait at most
        ``lockstep_timeout_s`` of the plant's own waiting (see the module docstring)."""
        core = self.core
        k = core.step_index
        now = time.monotonic()
        gap = now - self._t_look
        self._t_look = now
        if gap > STALL_S:
            self.stalls['count'] += 1
            self.stalls['wall_s'] += gap
        self.timing['wait_s'] += gap
        if not core.has_command_for(k):
            self._waited_s += min(gap, STALL_S)
            if not self._waiting:
                self._waiting = True
                self.steps_waited += 1
            limit_s = self.lockstep_start_timeout_s if k == 0 else self.lockstep_timeout_s
            if self._waited_s < limit_s:
                return
            self._drain(k)                           # what the middleware already holds
        waited_s = self._waited_s
        self._waiting = False
        missed, safe = core.counters.missed_commands, core.counters.safe_steps
        core.begin_step()
        if core.counters.missed_commands != missed:
            what = 'safe command' if core.counters.safe_steps != safe else 'holding the last one'
            self.get_logger().warning(f'step {k}: no valid command for it (waited '
                                      f'{waited_s:.2f} s); {what}', throttle_duration_sec=1.0)
        self._run(core.advance_step)
        self._waited_s = 0.0
        self._t_look = time.monotonic()
        self._boundary_wall[core.step_index] = self._t_look
        self._boundary_wall.pop(core.step_index - LATENCY_STEPS, None)

    def _drain(self, k: int) -> None:
        """Take the events the executor already holds (bounded) until the command of step
        ``k`` is here: a command delivered while the plant was busy is not a miss."""
        if self._spin_executor is None:
            return
        for _ in range(DRAIN_EVENTS):
            if self.core.has_command_for(k):
                return
            self._spin_executor.spin_once(timeout_sec=0.0)

    def _tick_realtime(self) -> None:
        """Run the sub-steps whose wall time has come. The schedule is kept from the start: a
        late tick is made up by the next ones (at most MAX_CATCH_UP sub-steps per tick); a
        lag beyond MAX_LAG_S of wall time is given up, logged and reported."""
        core = self.core
        sub_wall_s = core.control_dt_s / core.substeps / self.rtf
        done = core.step_index * core.substeps + core.substep_index
        lag_s = time.monotonic() - self._t_run0 - done * sub_wall_s
        self.max_lag_s = max(self.max_lag_s, lag_s)
        if lag_s > MAX_LAG_S:
            self.behind_s += lag_s - MAX_LAG_S
            self._t_run0 += lag_s - MAX_LAG_S
            self.get_logger().warning(f'real-time pacing: {lag_s:.2f} s of wall time behind at '
                                      f't = {core.state.time_s:g} s (the machine is too slow '
                                      f'for real_time_factor {self.rtf:g}); the lag beyond '
                                      f'{MAX_LAG_S:g} s is not made up',
                                      throttle_duration_sec=5.0)
            lag_s = MAX_LAG_S
        due = done + min(MAX_CATCH_UP, int(lag_s / sub_wall_s + 1e-9))
        for _ in range(due - done):
            if core.done:
                return
            core.apply_latest()
            if self._run(lambda: [core.advance_substep()]) and core.at_step_boundary:
                core.end_step()
                self._boundary_wall[core.step_index] = time.monotonic()
                self._boundary_wall.pop(core.step_index - LATENCY_STEPS, None)

    def _run(self, advance) -> bool:
        """Integrate with ``advance`` and publish its states (a failed step runs again at once
        on the safe command, :meth:`PlantCore.run_or_safe`); False, the state kept, when it
        fails on the safe command too."""
        core = self.core
        t0 = time.perf_counter()
        try:
            # one vectorised validation of the step's states (a NaN is caught here, before
            # anything is sent), then clock, state, SoC and speed per state
            rows, msgs, advance_s, error = core.run_or_safe(
                advance, lambda r: rows_to_msgs(PlantState, r))
        except (HevModelError, ValueError, RuntimeError) as exc:
            self.get_logger().error(f'step {core.step_index} failed, on the safe command too '
                                    f'({exc})')
            return False
        if error is not None:
            self.get_logger().error(f'step {core.step_index} failed ({error}); '
                                    'run on the safe command')
        self.timing['integrate_s'] += advance_s
        last = len(msgs) - 1
        every = self.scalars_every_substep
        for i, (row, msg) in enumerate(zip(rows.tolist(), msgs)):
            self._send(row[_TIME], row[_SOC], row[_V], msg, every or i == last)
        self.timing['publish_s'] += time.perf_counter() - t0 - advance_s
        return True

    def _publish(self, state_msg) -> None:
        """Publish one PlantState record (the initial state) with its clock, SoC and speed."""
        self._send(state_msg.time_s, state_msg.soc, state_msg.v_m_s, to_msg(state_msg))

    def _send(self, time_s: float, soc: float, v_m_s: float, msg: Float64MultiArray,
              scalars: bool = True) -> None:
        c = Clock()
        ns = int(round(time_s * 1e9))
        c.clock.sec, c.clock.nanosec = divmod(ns, 1_000_000_000)
        self.pub_clock.publish(c)
        self.published['clock'] += 1
        self.pub_state.publish(msg)
        self.published['state'] += 1
        if scalars:
            self.pub_soc.publish(Float64(data=soc))
            self.pub_speed.publish(Float64(data=v_m_s))
            self.published['soc'] += 1
            self.published['speed'] += 1

    def _finish(self) -> None:
        self.finished = True
        self.wall_run_s = time.monotonic() - self._t_run0
        self.pub_done.publish(bool_msg(True))
        s = self.core.state
        c = self.core.counters
        sim_s = self.core.n_steps * self.core.control_dt_s
        lat = self.latency
        if self.summary_file:
            summary = {'route_s': sim_s, 'wall_s': round(self.wall_run_s, 3),
                       'real_time_factor': sim_s / max(self.wall_run_s, 1e-9),
                       'published': dict(self.published), 'fuel_g': s.fuel_g, 'soc': s.soc,
                       'clutch_loss_j': s.clutch_loss_j, 'missed_commands': c.missed_commands,
                       'rejected_commands': c.rejected_commands,
                       'rejected': {name: getattr(c, name) for name in REJECTION_COUNTERS},
                       'accepted_commands': c.accepted_commands,
                       'clamped_commands': c.clamped_commands, 'safe_steps': c.safe_steps,
                       'engine_starts': c.engine_starts,
                       'abandoned_steps': c.abandoned_steps,
                       'late_commands': c.late_commands,
                       'pending_max': c.pending_max, 'n_steps': self.core.n_steps,
                       'steps_waited': self.steps_waited,
                       'commands_mid_step': c.commands_mid_step,
                       'substeps': self.core.substeps,
                       'pacing': self.pacing, 'realtime_given_up_s': round(self.behind_s, 3),
                       'realtime_max_lag_s': round(self.max_lag_s, 4),
                       'lockstep_timeout_s': self.lockstep_timeout_s,
                       'lockstep_start_timeout_s': self.lockstep_start_timeout_s,
                       'late_grace_s': self.late_grace_s,
                       'lockstep_stalls': {'count': self.stalls['count'],
                                           'wall_s': round(self.stalls['wall_s'], 3)},
                       'command_latency_s': {
                           'n': lat['n'], 'max': round(lat['max_s'], 4),
                           'max_step': lat['max_step'],
                           'mean': round(lat['sum_s'] / lat['n'], 5) if lat['n'] else 0.0},
                       'timing_s': {k: round(v, 3) for k, v in self.timing.items()}}
            path = Path(self.summary_file)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(summary, indent=2) + '\n')
        self.get_logger().info(
            f'route done: {sim_s:g} s simulated in {self.wall_run_s:.2f} s wall '
            f'({sim_s / max(self.wall_run_s, 1e-9):.1f}x real time); fuel {s.fuel_g:.2f} g, '
            f'SoC {s.soc:.4f}; published {self.published}; missed {c.missed_commands}, '
            f'rejected {c.rejected_commands}, late {c.late_commands}, safe steps '
            f'{c.safe_steps}; command latency max {lat["max_s"]:.3f} s (step '
            f'{lat["max_step"]})')


PUBLICATION_MODE_ENV = 'RMW_FASTRTPS_PUBLICATION_MODE'


def _spin(node: PlantNode, executor: Executor) -> None:
    lockstep = node.pacing == 'lockstep'
    node._spin_executor = executor
    while rclpy.ok() and not (node.finished and node.exit_when_done):
        if lockstep:
            # the step's command already here (sent ahead): take what is ready and run it
            # at once; otherwise wait for an event (at most 0.5 ms, then look again)
            executor.spin_once(timeout_sec=0.0 if node.can_step() else 0.0005)
            node.tick()
        else:
            executor.spin_once(timeout_sec=0.1)
    if node.finished:
        # the last messages and route_done reach every subscriber: wait until each has
        # acknowledged them (at most ACK_TIMEOUT_S: a subscriber may have died), then 0.2 s
        pubs = [node.pub_clock, node.pub_state, node.pub_soc, node.pub_speed, node.pub_done]
        deadline = time.monotonic() + ACK_TIMEOUT_S
        while rclpy.ok() and pubs and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
            pubs = [p for p in pubs if p.get_subscription_count() > 0
                    and not p.wait_for_all_acked(Duration(seconds=0))]
        end = time.monotonic() + 0.2
        while rclpy.ok() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)


def main(args: list[str] | None = None) -> int:
    # Fast DDS sends the plant's 40 messages per control step from its own thread, so the
    # integration is not held up by delivery to every subscriber (reliable QoS and the
    # history depth are unchanged); set the variable to SYNCHRONOUS to send in the caller
    os.environ.setdefault(PUBLICATION_MODE_ENV, 'ASYNCHRONOUS')
    return run_node('plant', PlantNode, _spin, (HevModelError, ParameterException), args,
                    spec=PLANT)


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
