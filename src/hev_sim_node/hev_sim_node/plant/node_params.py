"""The parameters of the graph's nodes: one declaration, one validation, one ``--help`` (ROS-free).

Every node (plant, planner, recorder, replay) describes its ROS parameters as a
:class:`NodeSpec` of :class:`ParamSpec` (name, default, description, range or choices, the
error text). :meth:`NodeSpec.validate` checks a mapping of values without ROS (the unit tests
call it); :func:`hev_sim_node.plant.ros_executor.declare_parameters` declares the same specs as
read-only ROS parameters with descriptors and ranges and validates through it;
:meth:`NodeSpec.usage` is what ``--help`` prints. A bad value raises
:class:`NodeParameterError` whose message names the parameter and the value.

The specs of the plant, the recorder and replay are here; the planner's are in
``hev_dp_planner.control.planner_params`` (they name the DP's formulations).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from hev_msgs_py.topics import DEFAULT_NAMESPACE, validate_namespace

from ..errors import HevModelError
from .plant_core import MAX_LOOKAHEAD_STEPS

__all__ = [
    'NodeParameterError',
    'ParamSpec',
    'NodeSpec',
    'wants_help',
    'topic_namespace',
    'substeps_of',
    'PLANT',
    'RECORDER',
    'REPLAY',
    'NAMESPACE_ALIAS',
    'VEHICLE_FILE',
    'ROUTE',
    'NAMESPACE',
]

INT_MAX = 2**63 - 1
FLOAT_MAX = sys.float_info.max

KINDS = ('bool', 'int', 'float', 'str', 'str[]')


class NodeParameterError(HevModelError, ValueError):
    """A node parameter has a bad value; the message names the parameter and the value."""


@dataclass(frozen=True)
class ParamSpec:
    """One read-only node parameter.

    Attributes:
        name: the ROS parameter name.
        default: its default; its type sets the kind (``()`` is an unset string array).
        description: one line for the descriptor and ``--help``.
        low, high: the allowed range (numbers), None for unbounded.
        low_open, high_open: the bound itself is excluded.
        choices: the allowed strings.
        rule: the error text after ``name = value:``; made from the range when empty.
        check: a further check of the value, raising ValueError with its own message.
        dynamic_typing: an integer is accepted for a float (``-p rate:=0``).
    """

    name: str
    default: bool | int | float | str | tuple[str, ...]
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] = ()
    rule: str = ''
    check: Callable[[Any], object] | None = None
    dynamic_typing: bool = False

    @property
    def kind(self) -> str:
        """'bool', 'int', 'float', 'str' or 'str[]'."""
        d = self.default
        if isinstance(d, bool):
            return 'bool'
        if isinstance(d, int):
            return 'int'
        if isinstance(d, float):
            return 'float'
        if isinstance(d, str):
            return 'str'
        return 'str[]'

    def constraint(self) -> str:
        """The allowed values in words (``in (0, 3600]``, ``one of 'a', 'b'``), or ''."""
        if self.choices:
            return 'one of ' + ', '.join(repr(c) for c in self.choices)
        if self.low is None and self.high is None:
            return ''
        lo = '-inf' if self.low is None else f'{self.low:g}'
        hi = 'inf' if self.high is None else f'{self.high:g}'
        return f"in {'(' if self.low_open else '['}{lo}, {hi}{')' if self.high_open else ']'}"

    def _fail(self, value: object, why: str = '') -> NodeParameterError:
        text = why or self.rule or f'must be {self.constraint()}'
        return NodeParameterError(f'{self.name} = {value!r}: {text}')

    def type_fits(self, value: object) -> bool:
        """Whether ``value`` has this parameter's type (an int fits a float)."""
        kind = self.kind
        if kind == 'bool':
            return isinstance(value, bool)
        if kind == 'int':
            return isinstance(value, int) and not isinstance(value, bool)
        if kind == 'float':
            return isinstance(value, (int, float)) and not isinstance(value, bool)
        if kind == 'str':
            return isinstance(value, str)
        return isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value)

    def validate(self, value: object) -> Any:
        """``value`` checked and normalised (a float for a float, a tuple for a string array).

        Raises:
            NodeParameterError: wrong type, outside the range, not one of the choices, or
                refused by ``check``.
        """
        if not self.type_fits(value):
            names = {'bool': 'true or false', 'int': 'an integer', 'float': 'a number',
                     'str': 'a string', 'str[]': 'a list of strings'}
            raise self._fail(value, f'must be {names[self.kind]}')
        out: Any = value
        if self.kind == 'float':
            out = float(value)  # type: ignore[arg-type]
            if not math.isfinite(out):
                raise self._fail(value, self.rule or 'must be a finite number')
        if self.kind == 'str[]':
            out = tuple(value)  # type: ignore[arg-type]
        if self.kind in ('int', 'float'):
            x = float(out)
            if self.low is not None and (x < self.low or (self.low_open and x == self.low)):
                raise self._fail(value)
            if self.high is not None and (x > self.high or (self.high_open and x == self.high)):
                raise self._fail(value)
        if self.check is not None:
            try:
                self.check(out)
            except ValueError as exc:
                raise NodeParameterError(' '.join(str(exc).split())) from None
        if self.choices and out not in self.choices:
            raise self._fail(value, self.rule or f'use {self.constraint()}')
        return out

    def help_line(self) -> str:
        """``name (kind, default D, in [a, b]): description``."""
        default = list(self.default) if isinstance(self.default, tuple) else self.default
        shown = 'unset' if default == [] else repr(default)
        extra = self.constraint()
        return (f'  {self.name} ({self.kind}, default {shown}'
                f'{", " + extra if extra else ""}): {self.description}')


def _namespace_or_empty(value: str) -> None:
    if value:
        validate_namespace(value)


NAMESPACE_ALIAS = (
    'deprecated alias of the standard remap --ros-args -r __ns:=/NS; '
    "'' = the node's namespace")

VEHICLE_FILE = ParamSpec('vehicle_file', '', "vehicle YAML ('' = the built-in paper prototype)")
ROUTE = ParamSpec('route', 'nedc', "'nedc', 'japan_10_15' or a route CSV")
NAMESPACE = ParamSpec('namespace', '', NAMESPACE_ALIAS, check=_namespace_or_empty)
"""The parameters the plant and the controllers share (the deprecated ``namespace`` alias of
``-r __ns:=``)."""


@dataclass(frozen=True)
class NodeSpec:
    """The parameters of one node executable, and what ``--help`` says about it."""

    prog: str
    summary: str
    params: tuple[ParamSpec, ...]
    cross_check: Callable[[Mapping[str, Any]], None] | None = None
    example: str = ''
    notes: tuple[str, ...] = field(default=())
    namespace: str = DEFAULT_NAMESPACE
    """The node's namespace without a remap."""

    def __post_init__(self) -> None:
        names = [p.name for p in self.params]
        if len(set(names)) != len(names):
            raise ValueError(f'{self.prog}: a parameter is declared twice in {names}')

    def spec(self, name: str) -> ParamSpec:
        """The spec of parameter ``name`` (KeyError if there is none)."""
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(name)

    def defaults(self) -> dict[str, Any]:
        """Every parameter at its default."""
        return {p.name: p.default for p in self.params}

    def validate(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """Every parameter of ``values`` (the defaults for the missing ones) checked, then the
        checks between parameters. Raises :class:`NodeParameterError`; an unknown name too."""
        unknown = sorted(set(values) - {p.name for p in self.params})
        if unknown:
            raise NodeParameterError(f'{self.prog}: unknown parameter(s) {unknown}; known: '
                                     f'{[p.name for p in self.params]}')
        out = {p.name: p.validate(values.get(p.name, p.default)) for p in self.params}
        if self.cross_check is not None:
            self.cross_check(out)
        return out

    def usage(self) -> str:
        """The text of ``PROG --help``."""
        lines = [f'usage: {self.prog} [-h] [--ros-args [-r __ns:=/NS] [-p NAME:=VALUE ...] '
                 '[--params-file FILE]]', '', self.summary.strip(), '']
        if self.example:
            lines += ['example:', f'  {self.example}', '']
        lines.append('parameters (read-only ROS parameters; a bad value exits 2 with one line):')
        lines += [p.help_line() for p in self.params]
        lines += ['', 'standard ROS arguments: -r __ns:=/NS puts the node and its topics in '
                  f'/NS (default {self.namespace}), -r __node:=NAME renames the node, '
                  '-p use_sim_time:=true follows /clock.']
        lines += list(self.notes)
        return '\n'.join(lines) + '\n'


def wants_help(argv: Sequence[str]) -> bool:
    """``-h`` or ``--help`` among the program's own arguments (before ``--ros-args``)."""
    own = list(argv)
    if '--ros-args' in own:
        own = own[:own.index('--ros-args')]
    return '-h' in own or '--help' in own


def topic_namespace(alias: str, node_namespace: str) -> str:
    """The namespace of a node's topics: the deprecated ``namespace`` parameter when set,
    else the node's own (``-r __ns:=``, default ``/hev``)."""
    return validate_namespace(alias or node_namespace)


def substeps_of(state_rate_hz: float, control_dt_s: float) -> int:
    """Sub-steps per control step; NodeParameterError unless the rate is a multiple of
    ``1 / control_dt_s``."""
    substeps = int(round(state_rate_hz * control_dt_s))
    if substeps < 1 or abs(substeps - state_rate_hz * control_dt_s) > 1e-9:
        raise NodeParameterError(
            f'state_rate_hz = {state_rate_hz!r}: must be a positive multiple of '
            f'1/control_dt_s = {1 / control_dt_s:g} Hz')
    return substeps


def _plant_cross(values: Mapping[str, Any]) -> None:
    substeps_of(values['state_rate_hz'], values['control_dt_s'])


def _storage(value: str) -> None:
    from ..bag.bagio import Storage        # numpy and rosbags: only when the recorder checks
    Storage.parse(value)


PLANT = NodeSpec(
    prog='plant',
    summary='Integrates the powertrain of the route in lockstep with its controller (or in '
            'real time) and publishes the state, SoC, speed and /clock.',
    example='plant --ros-args -r __ns:=/car1 -p route:=nedc -p pacing:=lockstep',
    params=(
        VEHICLE_FILE,
        ROUTE,
        ParamSpec('soc0', 0.6, 'initial state of charge', 0.0, 1.0),
        ParamSpec('coefficients', 'consistent', 'model coefficients',
                  choices=('consistent', 'paper')),
        NAMESPACE,
        ParamSpec('control_dt_s', 1.0, 'control step, s', 0.0, 60.0, low_open=True),
        ParamSpec('state_rate_hz', 10.0, 'state rate, Hz of simulated time (a multiple of '
                  '1/control_dt_s)', 0.0, 1000.0, low_open=True),
        ParamSpec('pacing', 'lockstep', 'lockstep (each step waits for its command) or '
                  'realtime', choices=('lockstep', 'realtime'),
                  rule="use 'lockstep' or 'realtime'"),
        ParamSpec('real_time_factor', 1.0, 'realtime pacing: this many times real time',
                  0.0, 1e6, low_open=True, rule='must be positive'),
        ParamSpec('lockstep_timeout_s', 10.0, 'wall time a lockstep step waits for its '
                  'command (the plant\'s own waiting)', 0.0, 86400.0,
                  rule='must be a finite number of seconds >= 0'),
        ParamSpec('lockstep_start_timeout_s', 10.0, 'wall time step 0 (and the start of the '
                  'real-time schedule) waits for its command, while the nodes discover each '
                  'other', 0.0, 86400.0, rule='must be a finite number of seconds >= 0'),
        ParamSpec('late_grace_s', 1.0, 'realtime: wall time a late command is still accepted',
                  0.0, 3600.0, rule='must be a finite number of seconds >= 0'),
        ParamSpec('hold_timeout_s', 3.0, 'simulated s without a command before the safe '
                  'command', 0.0, 86400.0),
        ParamSpec('max_lookahead_steps', MAX_LOOKAHEAD_STEPS,
                  'commands kept at most this many steps ahead', 1, 100000,
                  rule='must be an integer >= 1 (at most 100000)'),
        ParamSpec('min_subscribers', 0, 'state subscriptions to wait for before starting',
                  0, 10000),
        ParamSpec('min_clock_subscribers', 0, '/clock subscriptions to wait for', 0, 10000),
        ParamSpec('start_timeout_s', 120.0, 'wall time to wait for them at start', 0.0,
                  86400.0),
        ParamSpec('exit_when_done', True, 'exit after the route'),
        ParamSpec('summary_file', '', "JSON file for the run's totals ('' = none)"),
    ),
    cross_check=_plant_cross,
)

RECORDER = NodeSpec(
    prog='recorder',
    summary="Records every topic of its namespace and /clock into a rosbag2 bag until SIGINT "
            'or SIGTERM, which close the bag cleanly.',
    example='recorder --ros-args -r __ns:=/car1 -p output:=out/bags/car1 -p storage:=mcap',
    params=(
        ParamSpec('namespace', '', 'the namespace whose topics are recorded; ' + NAMESPACE_ALIAS,
                  check=_namespace_or_empty),
        ParamSpec('output', '', "bag folder; '' = out/bags/run_<timestamp> under the cwd"),
        ParamSpec('storage', 'mcap', "'mcap' or 'sqlite3'", check=_storage),
        ParamSpec('overwrite', False, 'replace an existing bag folder'),
        ParamSpec('flush_period_s', 1.0, 'wall-time period of making the bag durable, s',
                  0.0, 3600.0, low_open=True, high_open=True, dynamic_typing=True,
                  rule='must be in (0, 3600) s'),
        ParamSpec('flush_sim_period_s', 0.8, 'simulated-time period of making the bag '
                  'durable, s (0 = off)', 0.0, 3600.0, high_open=True, dynamic_typing=True,
                  rule='must be in [0, 3600) s'),
        ParamSpec('discovery_period_s', 1.0, 'wall-time period of looking for new topics, s',
                  0.0, 3600.0, low_open=True, high_open=True, dynamic_typing=True,
                  rule='must be in (0, 3600) s'),
    ),
)

REPLAY = NodeSpec(
    prog='replay',
    summary='Publishes the messages of a bag back onto their topics in time-stamp order, '
            'then exits.',
    example='replay --ros-args -p bag:=out/bags/run_1 -p rate:=0 -r __ns:=/other',
    namespace='/',
    params=(
        ParamSpec('bag', '', 'bag folder or .mcap/.db3 file (required)',
                  rule='required, e.g. -p bag:=out/bags/run_1',
                  check=lambda v: None if v else _required('bag')),
        ParamSpec('rate', 1.0, 'real-time factor on the recorded time stamps; 0 = as fast as '
                  'possible', 0.0, 1e6, high_open=True, dynamic_typing=True,
                  rule='must be a real-time factor >= 0 (0 = as fast as possible)'),
        ParamSpec('namespace', '', "publish the recorded namespace's topics under this one; "
                  "'' = the node's namespace when remapped (-r __ns:=/NS), else the recorded "
                  'names', check=_namespace_or_empty),
        ParamSpec('publish_clock', True, 'replay /clock (or make one from the bag time stamps)'),
        ParamSpec('topics', (), 'topics to replay (recorded names or table keys); unset = all'),
        ParamSpec('wait_for_subscribers_s', 1.0, 'wait at most this long for a subscriber on '
                  'every topic, s', 0.0, 1e6, high_open=True, dynamic_typing=True,
                  rule='must be a time >= 0 s'),
    ),
)


def _required(name: str) -> None:
    raise NodeParameterError(f'parameter {name}: required, e.g. -p bag:=out/bags/run_1')
