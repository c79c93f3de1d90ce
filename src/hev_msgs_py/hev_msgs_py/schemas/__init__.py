"""Message schemas carried on ``std_msgs/Float64MultiArray`` (ROS-free; numpy only).

Every field that crosses a topic of the HEV node graph is defined here, once. A message is a
``Float64MultiArray`` whose layout names the schema and whose ``data`` holds the fields in the
documented order:

* flat schemas (PlantState, PowertrainCommand, PlanPoint)::

      layout.dim[0] = (label='hev_msgs_py/PlantState@1', size=n_fields, stride=n_fields)
      layout.data_offset = 0
      data = [field_0, field_1, ...]

* the planned trajectory, a proper 2-D array (rows = steps, columns = PlanPoint fields) with a
  header in the front padding that ``data_offset`` provides for::

      layout.dim[0] = (label='hev_msgs_py/PlannedTrajectory@1', size=n_steps, stride=n_steps*10)
      layout.dim[1] = (label='hev_msgs_py/PlanPoint@1',          size=10,      stride=10)
      layout.data_offset = 6
      data = [n_steps, dt_s, case_code, model_code, soc0, total_cost_g,  row_0..., row_1..., ...]

  so that element (k, j) is ``data[6 + 10*k + j]`` as the MultiArrayLayout convention says.

A label is ``<package>/<Name>@<version>``. A decoder accepts only its own name and version;
integers, flags and enums travel as exact float64 values (|n| <= 2**53).

:func:`encode` turns a record into ``(label, list[float])``; :func:`decode` turns a label and a
flat sequence back into a record, raising a :class:`~hev_msgs_py.errors.SchemaError` subclass
(:class:`WrongSchema`, :class:`WrongVersion`, :class:`WrongLength`, :class:`WrongLayout`,
:class:`NonFinite`, :class:`BadValue`) whose message names the schema, the field and the value.
Records validate on construction as well, so a record object is always valid.

The ROS side (std_msgs objects) is in :mod:`hev_msgs_py.convert`; :func:`from_multiarray` here
duck-types any object with ``layout.dim[i].label/size/stride``, ``layout.data_offset`` and
``data`` (a std_msgs message, or a message deserialised by ``rosbags``), so bags decode offline
without ROS installed.

The package holds one module per concern; every name of ``__all__`` is importable from
``hev_msgs_py.schemas`` itself:

* :mod:`~hev_msgs_py.schemas.description` - :class:`Field`, :class:`RowCheck`, :class:`Schema`;
* :mod:`~hev_msgs_py.schemas.modes` - :class:`Mode` and the clutch pairs;
* :mod:`~hev_msgs_py.schemas.validation` - the vectorised value checks;
* :mod:`~hev_msgs_py.schemas.records` - :class:`Record`, its field declarations,
  :func:`check_rows`, :data:`SCHEMAS`;
* :mod:`~hev_msgs_py.schemas.messages` - :class:`PlantState`, :class:`PowertrainCommand`;
* :mod:`~hev_msgs_py.schemas.plan` - :class:`PlanPoint`, :class:`PlannedTrajectory` and what
  its header means (:data:`PLAN_MODEL_CODES`, :data:`PLAN_TERMINAL_HALF_WIDTH`);
* :mod:`~hev_msgs_py.schemas.rejections` - the PlantState rejection counters;
* :mod:`~hev_msgs_py.schemas.codec` - labels, :func:`encode`, :func:`decode`;
* :mod:`~hev_msgs_py.schemas.layout` - :class:`Wire`, :func:`to_wire`, :func:`from_multiarray`.
"""

from __future__ import annotations

from .codec import decode, encode, parse_label
from .description import MAX_EXACT_INT, PACKAGE, Field, RowCheck, Schema
from .layout import Dim, Wire, from_multiarray, from_wire, to_wire
from .messages import PLANT_STATE, POWERTRAIN_COMMAND, PlantState, PowertrainCommand
from .modes import CLUTCHES_OF_MODE, Mode, clutches_of, mode_from_clutches
from .plan import (
    PLAN_COLUMNS,
    PLAN_MODEL_CODES,
    PLAN_POINT,
    PLAN_TERMINAL_HALF_WIDTH,
    PLANNED_TRAJECTORY,
    PlannedTrajectory,
    PlanPoint,
)
from .records import SCHEMAS, Record, check_rows, records_from_rows, schema_of
from .rejections import REJECTION_COUNTERS, rejection_counter

__all__ = [
    'PACKAGE',
    'MAX_EXACT_INT',
    'Mode',
    'CLUTCHES_OF_MODE',
    'mode_from_clutches',
    'clutches_of',
    'Field',
    'RowCheck',
    'Schema',
    'Record',
    'PlantState',
    'PowertrainCommand',
    'PlanPoint',
    'PlannedTrajectory',
    'PLANT_STATE',
    'POWERTRAIN_COMMAND',
    'PLAN_POINT',
    'PLANNED_TRAJECTORY',
    'PLAN_COLUMNS',
    'PLAN_MODEL_CODES',
    'PLAN_TERMINAL_HALF_WIDTH',
    'SCHEMAS',
    'REJECTION_COUNTERS',
    'rejection_counter',
    'parse_label',
    'schema_of',
    'encode',
    'decode',
    'Dim',
    'Wire',
    'to_wire',
    'from_wire',
    'from_multiarray',
    'check_rows',
    'records_from_rows',
]
