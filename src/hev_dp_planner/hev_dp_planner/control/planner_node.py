"""Planner node: solves the DP for the route, publishes the plan once and a command per step.

Executable ``planner`` (``ros2 run hev_dp_planner planner``)::

    planner --ros-args -p route:=nedc -p case:=2 -p model:=exact -p use_sim_time:=true

At start the node solves problem (38)-(39) for the route (:func:`plan_route`), publishes the
planned trajectory once on ``<ns>/plan`` (transient-local, so late subscribers get it), and
only then creates its command publisher. For every plant state at a step boundary it
publishes the command of that step on ``<ns>/command`` (:class:`PlannerCore`: mode and engine
operating point from the policy at the measured SoC, torques from the demand-torque
inversion at the measured speeds). It answers only step-boundary states. With
``early_steps`` (3, the default) it keeps the commands for steps k + 1 .. k + 3 sent
ahead: each computed at the state the plant will reach (:class:`PlantPredictor`: the
plant's own rules and integrator from the state before with the command before, exact to
the last bit when the plant runs those commands); the plant keeps them until their step
begins, so it never waits for one in lockstep nor starts a step on the previous command in
real time, and a stall of up to two steps of wall time costs no command. A boundary state
whose command went out ahead gets nothing more than the next one of the chain; when it is
not the predicted one (counted as missed) the chain is computed again from it and sent again
(the plant keeps the last one received for a step). With ``early_steps`` 0 each boundary
state gets the command for its own step only:

* a state identical to the one last answered (the plant asked again) gets the same command
  again; any other state gets a fresh command computed from it;
* a state whose time is below the latest state seen (the plant restarted: its state and
  ``/clock`` went back) drops the cached command and is logged as a re-synchronisation; the
  planner then joins the restarted plant (below) at its step 0 (or wherever it is), after
  settling its command publisher afresh;
* a planner started (or restarted) while the plant is mid-route answers the next boundary
  state it receives: the policy at that step and the measured SoC (logged as "joining at
  step k"). A command published before a subscriber has matched the planner's new
  publisher is lost to that subscriber (the topic is volatile; discovery runs both ways
  independently), so the planner commands only once at least ``min_subscribers`` (and every
  subscription to the command topic it knows of: the plant's, the recorder's) have matched
  its publisher for ``SETTLE_S`` (``SETTLE_MAX_S`` when a known one never matches). Discovery
  of the graph is itself gradual, so "every one it knows of" can be the plant alone while the
  recorder is not discovered yet: the launcher therefore asks for the two it starts. After
  ``match_timeout_s`` of wall time without them the planner commands with whoever matched
  and says so. The floor holds until it is first met: a subscriber that leaves later (a
  recorder stopped) does not stop the commands; a restarted plant (a re-synchronisation)
  sets it again. Boundary states that arrive before are held, the latest one is answered then.
  If no later state follows the joining command within ``JOIN_RESEND_S``, it is sent once
  more (not at the plant's first state: a plant starts only once its command subscription
  has matched a publisher).

The node and its topics sit in ``/hev``; ``--ros-args -r __ns:=/car1`` moves both (the
``namespace`` parameter is a deprecated alias). ``planner --help`` lists the parameters,
declared read-only with ranges in :data:`hev_dp_planner.control.planner_params.PLANNER`:
``vehicle_file`` ('' = built-in), ``route`` ('nedc'), ``case`` (2), ``model``
('exact' | 'baseline'), ``soc0`` (0.6), ``summary_file`` ('': a JSON
file for the plan's totals), ``exit_when_done`` (False), ``min_subscribers`` (1: matched
command subscriptions to wait for), ``match_timeout_s`` (10.0), ``early_steps`` (3),
``formulation`` ('drivable' | 'paper'), ``switch_penalty_g`` (0.0), ``speed_band_rpm``
(150: the engine-speed state of the drivable DP; 0: the mode alone), ``infeasible``
('error' | 'best-effort'), ``drift_correction`` (True: hold the terminal window in
closed loop).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Bool, Float64MultiArray

from hev_msgs_py.convert import from_msg, to_msg
from hev_msgs_py.errors import SchemaError
from hev_msgs_py.qos import COMMAND_QOS, LATCHED_QOS, PLAN_QOS, STATE_QOS
from hev_msgs_py.schemas import PlannedTrajectory, PlantState, PowertrainCommand
from hev_msgs_py.topics import DEFAULT_NAMESPACE, Topics

from hev_sim_node.model.components import load_components
from hev_sim_node.model.cycles import DriveCycle, get_cycle
from hev_sim_node.errors import HevModelError
from hev_sim_node.plant.node_params import NodeSpec
from hev_sim_node.model.params import VehicleParams, load_vehicle_params
from hev_sim_node.plant.ros_executor import declare_parameters, node_topic_namespace, run_node
from hev_sim_node.model.vehicle_check import check_components

from hev_dp_planner.errors import DPError
from hev_dp_planner.control.planner_core import PlannerCore, plan_message
from hev_dp_planner.control.planner_params import PLANNER
from hev_dp_planner.plan.planning import PlanResult, plan_route
from hev_dp_planner.control.predictor import PlantPredictor, same_physical_state

__all__ = ['PlannerNode', 'main']

JOIN_RESEND_S = 0.3
"""Wall time after the joining command without a later state before it is sent again."""
SETTLE_S = 0.5
"""Wall time every known command subscription must have been matched before commanding."""
SETTLE_MAX_S = 2.0
"""... or this long with at least one matched (a subscription that never matches)."""
ACK_TIMEOUT_S = 5.0
"""At the route's end: wall time, at most, for every command to be acknowledged."""
_N_STATE_FIELDS = PlantState.SCHEMA.n_fields
_I_TIME = PlantState.SCHEMA.index('time_s')
_I_STEP = PlantState.SCHEMA.index('step_index')


class PlannerNode(Node):
    """Thin ROS wrapper around :func:`plan_route` and :class:`PlannerCore`."""

    NODE_NAME = 'planner'
    SPEC: NodeSpec = PLANNER

    def __init__(self) -> None:
        super().__init__(self.NODE_NAME, namespace=DEFAULT_NAMESPACE)  # -r __ns:=/NS moves it
        cfg = declare_parameters(self, self.SPEC)    # read-only, validated (planner_params.py)
        self.topics = Topics(node_topic_namespace(self, cfg['namespace']))
        self.min_subscribers = cfg['min_subscribers']
        self.match_timeout_s = cfg['match_timeout_s']
        params = load_vehicle_params(cfg['vehicle_file'] or None)
        check_components(load_components(params))     # before the DP: a bad curve exits 2
        cycle = get_cycle(cfg['route'], dt_s=1.0)
        self.plan, self.core, plan_msg = self._make_controller(params, cycle, cfg)
        early_steps = cfg['early_steps']
        self.early_steps = early_steps
        self.predictor = PlantPredictor(params, cycle) if early_steps else None
        self._early: dict[int, tuple[PowertrainCommand, PlantState]] = {}
        self.early_sent = 0
        self.early_hits = 0                          # the plant reached the predicted state
        self.early_misses = 0                        # ... it did not: next from the measured
        self.exit_when_done = cfg['exit_when_done']
        self.pub_plan = self.create_publisher(Float64MultiArray, self.topics.plan, PLAN_QOS)
        self.pub_plan.publish(to_msg(plan_msg))
        # the command publisher appears only now: the plant waits for it before starting
        self.pub_cmd = self.create_publisher(Float64MultiArray, self.topics.command, COMMAND_QOS)
        self.sub_state = self.create_subscription(Float64MultiArray, self.topics.state,
                                                  self._on_state, STATE_QOS)
        self.sub_done = self.create_subscription(Bool, self.topics.route_done, self._on_done,
                                                 LATCHED_QOS)
        self.last_command = None
        self._last_answered: tuple[float, ...] | None = None
        self._latest_time_s = -1.0
        self.commands_sent = 0
        self.bad_states = 0
        self.resyncs = 0
        self.resent = 0
        self._join: tuple[PowertrainCommand, float] | None = None
        self._command_topic = self.resolve_topic_name(self.topics.command)
        self._all_matched_since: float | None = None
        self._one_matched_since: float | None = None
        self._waiting_since = time.monotonic()
        self._floor = self.min_subscribers           # 1 once min_subscribers matched
        self._deferred: Float64MultiArray | None = None
        # a wall-clock timer: with use_sim_time a ROS timer would stop with the plant
        self._timer = self.create_timer(
            0.05, self._on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.done = False
        self._done_since: float | None = None        # route_done seen, 'route done' not logged

    def _make_controller(self, params: VehicleParams, cycle: DriveCycle, cfg: dict[str, Any]
                         ) -> tuple[PlanResult, PlannerCore, PlannedTrajectory]:
        """The controller of this node (the hook a node with another controller, the ECMS,
        overrides): the plan (what the command wiring reads: ``problem.dt_s``), the core
        whose ``command(state)`` answers each boundary state, and the plan message published
        once. ``cfg``: the validated parameters of :attr:`SPEC`."""
        case, model = cfg['case'], cfg['model']
        formulation, infeasible = cfg['formulation'], cfg['infeasible']
        log = self.get_logger()
        log.info(f'planner: solving the DP for {cycle.name}, case {case}, model {model}')
        t0 = time.perf_counter()

        def progress(done: int, total: int) -> None:
            if done % max(1, total // 5) == 0:
                log.info(f'  DP backward pass {100 * done // total} %')
        self.plan = plan_route(params, cycle, case, model, cfg['soc0'],
                               progress=progress, formulation=formulation,
                               switch_penalty_g=cfg['switch_penalty_g'],
                               infeasible=infeasible,
                               speed_band_rpm=(cfg['speed_band_rpm']
                                               if formulation == 'drivable' else 0.0))
        for d in self.plan.deficits[:20]:
            log.warning(f'planner: step {d.step} is beyond the vehicle: route '
                        f'{d.route_speed_m_s:.2f} m/s, achievable {d.achievable_speed_m_s:.2f} m/s')
        s = self.plan.summary()
        log.info(f'planner: solved in {time.perf_counter() - t0:.2f} s: total cost '
                 f"{s['total_cost_g']:.2f} g, fuel {s['fuel_g']:.2f} g, {s['km_per_l']:.2f} km/L, "
                 f"SoC {s['soc_initial']:.4f} -> {s['soc_final']:.4f}")
        write_summary(cfg['summary_file'], s)
        core = PlannerCore(self.plan, drift_correction=cfg['drift_correction'])
        return self.plan, core, plan_message(self.plan)

    def _on_state(self, msg: Float64MultiArray) -> None:
        # sub-step states (10 per step) are skipped before the full decode: only a state at a
        # step boundary asks for a command
        data = msg.data
        if len(data) == _N_STATE_FIELDS:
            t, k = data[_I_TIME], data[_I_STEP]
            if t < self._latest_time_s - 1e-9:
                self._resync(t)
            self._latest_time_s = t
            if self._join is not None and t > self._join[0].step_index * \
                    self.plan.problem.dt_s + 1e-9:
                self._join = None                    # the plant ran the joining step
            if abs(t - k * self.plan.problem.dt_s) > 1e-6:
                return
        try:
            state = from_msg(msg, PlantState)
        except SchemaError as exc:
            self.bad_states += 1
            self.get_logger().warning(f'ignoring a state message: {exc}',
                                      throttle_duration_sec=1.0)
            return
        dt = self.plan.problem.dt_s
        if abs(state.time_s - state.step_index * dt) > 1e-6:
            return                                   # a sub-step, not a step boundary
        if not self._ready():
            self._deferred = msg                     # answered once the publisher matched
            return
        self._answer(msg, state)

    def _answer(self, msg: Float64MultiArray, state: PlantState) -> None:
        """Publish the command for the boundary state ``state`` (decoded from ``msg``)."""
        data = msg.data
        k = state.step_index
        last = self.last_command
        answered = tuple(data)
        if last is not None and k == last.step_index and answered == self._last_answered:
            self.pub_cmd.publish(to_msg(last))       # the plant asked again
            return
        early = self._early.pop(k, None)
        for old in [i for i in self._early if i < k]:
            del self._early[old]
        fresh = early is None
        if early is not None:
            # sent already, from the predicted state; the plant has it (or is running it)
            cmd, predicted = early
            if same_physical_state(predicted, state):
                self.early_hits += 1
            else:
                self.early_misses += 1
                fresh = True
        else:
            cmd = self.core.command(state)
            if cmd is None:
                return
            if self.commands_sent == 0 or last is None:
                self.get_logger().info(f'joining at step {k} (t = {state.time_s:g} s), '
                                       f'measured SoC {state.soc:.6f}')
                # a plant starts (t = 0) only once its command subscription has matched a
                # publisher, so a command for its first state is not lost to discovery: no
                # second copy (on a busy machine it would come after step 0 ran, as a stale one)
                self._join = (cmd, time.monotonic()) if state.time_s > 0.0 else None
            self.pub_cmd.publish(to_msg(cmd))
            self.commands_sent += 1
        self.last_command = cmd
        self._last_answered = answered
        if fresh:
            # the commands sent ahead assumed another state: again from the measured one
            # (the plant keeps the last one received for a step)
            self._early.clear()
        self._send_early(state, cmd)

    def _send_early(self, state: PlantState, cmd: PowertrainCommand) -> None:
        """Commands up to ``early_steps`` ahead of ``state``'s step, each from the state the
        plant reaches with the one before (the chain sent already is extended)."""
        if self.predictor is None:
            return
        last_k = max(self._early, default=state.step_index)
        if last_k > state.step_index:
            cmd, state = self._early[last_k]
        while (state.step_index < self.core.n_steps - 1
               and state.step_index < self.last_command.step_index + self.early_steps):
            predicted = self.predictor.predict(state, cmd)
            if predicted is None:
                return
            nxt = self.core.command(predicted)
            if nxt is None:
                return
            self._early[nxt.step_index] = (nxt, predicted)
            self.pub_cmd.publish(to_msg(nxt))
            self.commands_sent += 1
            self.early_sent += 1
            cmd, state = nxt, predicted

    def _ready(self) -> bool:
        """min_subscribers and every known subscription matched for SETTLE_S (SETTLE_MAX_S)."""
        now = time.monotonic()
        return ((self._all_matched_since is not None
                 and now - self._all_matched_since >= SETTLE_S)
                or (self._one_matched_since is not None
                    and now - self._one_matched_since >= SETTLE_MAX_S))

    def _on_timer(self) -> None:
        now = time.monotonic()
        matched = self.pub_cmd.get_subscription_count()
        known = self.count_subscribers(self._command_topic)
        needed = self._floor
        if needed > 1 and (matched >= needed or
                           now - self._waiting_since > self.match_timeout_s):
            if matched < needed:
                self.get_logger().warning(f'{matched} of {needed} command subscriptions '
                                          f'matched after {self.match_timeout_s:g} s: '
                                          'commanding anyway')
            # the floor is for joining; later a subscriber may leave (a recorder stopped)
            self._floor = 1
        if matched >= needed and matched >= known:
            self._all_matched_since = self._all_matched_since or now
        else:
            self._all_matched_since = None
        if matched >= needed:
            self._one_matched_since = self._one_matched_since or now
        else:
            self._one_matched_since = None
        if self._deferred is not None and self._ready():
            msg, self._deferred = self._deferred, None
            self._answer(msg, from_msg(msg, PlantState))
        self._check_join()
        self._check_done()

    def _check_join(self) -> None:
        """Send the joining command once more when no later state followed it."""
        if self._join is None:
            return
        cmd, sent = self._join
        if time.monotonic() - sent >= JOIN_RESEND_S:
            self._join = None
            self.resent += 1
            self.pub_cmd.publish(to_msg(cmd))
            self.get_logger().info(f'no state after the joining command for step '
                                   f'{cmd.step_index}: sent it again')

    def _resync(self, time_s: float) -> None:
        """The plant's time went back (it restarted): forget the cached command."""
        self.resyncs += 1
        was = self.last_command.step_index if self.last_command is not None else None
        self.get_logger().warning(f'plant time went back from {self._latest_time_s:g} s to '
                                  f'{time_s:g} s (plant restarted; last command was for step '
                                  f'{was}): re-synchronising')
        self.last_command = None
        self._last_answered = None
        self._join = None
        self._deferred = None
        self._early.clear()
        self.done = False                            # the new plant's route_done counts
        # the new plant's command subscription may not be matched (nor even listed) yet
        # while its first state is here: settle afresh before joining it, with the floor of
        # min_subscribers again (a recorder started with the new plant counts too)
        self._all_matched_since = self._one_matched_since = None
        self._floor = self.min_subscribers
        self._waiting_since = time.monotonic()

    def _on_done(self, msg: Bool) -> None:
        if msg.data and not self.done:
            self.done = True
            self._done_since = time.monotonic()
            self._check_done()

    def _check_done(self) -> None:
        """Log ``route done`` once every command is in every matched reader's history (a
        recorder stopped after that line has them all; one lost in transport is repaired at
        the writer's next heartbeat), or after ACK_TIMEOUT_S (a reader that died). Polled
        from the timer: the executor is never blocked."""
        if self._done_since is None:
            return
        acked = self.pub_cmd.wait_for_all_acked(Duration(seconds=0))
        if not acked and time.monotonic() - self._done_since < ACK_TIMEOUT_S:
            return
        self._done_since = None
        self.get_logger().info(f'route done: {self.commands_sent} commands sent, '
                               f'{self.resyncs} re-synchronisations, '
                               f'{self.core.sync_steps} engine-synchronisation steps, '
                               f'{self.core.lookups_failed} policy look-ups outside the '
                               f'feasible set; {self.early_sent} commands sent ahead of their '
                               f'step, the plant reached {self.early_hits} predicted states and '
                               f'missed {self.early_misses}; commands '
                               + ('acknowledged' if acked else
                                  f'NOT all acknowledged after {ACK_TIMEOUT_S:g} s'))


def write_summary(path: str, summary: dict[str, Any]) -> None:
    """The controller's totals as JSON at ``path`` (nothing when it is '')."""
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(summary, indent=2) + '\n')


def _spin(node: PlannerNode, executor: Executor) -> None:
    while rclpy.ok() and not (node.done and node.exit_when_done and node._done_since is None):
        executor.spin_once(timeout_sec=0.1)


def main(args: list[str] | None = None) -> int:
    return run_node('planner', PlannerNode, _spin, (HevModelError, DPError, ParameterException),
                    args, spec=PLANNER)


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
