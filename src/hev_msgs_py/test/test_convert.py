"""std_msgs conversion, and CDR through rclpy.serialization and rosbags' Jazzy typestore."""

from __future__ import annotations

import array
import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from conftest import sample_command, sample_plan, sample_state, samples
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import Bool, Float64, Float64MultiArray, MultiArrayDimension

from hev_msgs_py.convert import bool_msg, float64_msg, float64_value, from_msg, to_msg
from hev_msgs_py.errors import BadValue, NonFinite, WrongLayout, WrongSchema, WrongVersion
from hev_msgs_py.schemas import (
    PLAN_POINT,
    PLANNED_TRAJECTORY,
    PLANT_STATE,
    Mode,
    PlannedTrajectory,
    PlantState,
    PowertrainCommand,
    Record,
    from_multiarray,
)

TYPENAME = 'std_msgs/msg/Float64MultiArray'


@pytest.fixture(scope='module')
def typestore() -> Any:
    return get_typestore(Stores.ROS2_JAZZY)


@pytest.mark.parametrize('record', samples(), ids=lambda r: type(r).__name__)
def test_to_msg_from_msg_round_trip(record: Record) -> None:
    msg = to_msg(record)
    assert isinstance(msg, Float64MultiArray)
    assert msg.layout.dim[0].label == record.SCHEMA.label
    assert isinstance(msg.data, array.array) and msg.data.typecode == 'd'
    assert from_msg(msg, type(record)) == record
    assert from_msg(msg, record.SCHEMA) == record


def test_flat_layout() -> None:
    msg = to_msg(sample_state())
    dims = [(d.label, d.size, d.stride) for d in msg.layout.dim]
    assert dims == [(PLANT_STATE.label, 25, 25)]
    assert msg.layout.data_offset == 0 and len(msg.data) == 25


def test_plan_is_a_2d_array_with_header_in_the_offset() -> None:
    plan = sample_plan(4)
    msg = to_msg(plan)
    dims = [(d.label, d.size, d.stride) for d in msg.layout.dim]
    assert dims == [(PLANNED_TRAJECTORY.label, 4, 40), (PLAN_POINT.label, 10, 10)]
    off = msg.layout.data_offset
    assert off == 6
    grid = np.asarray(msg.data)[off:].reshape(msg.layout.dim[0].size, msg.layout.dim[1].size)
    np.testing.assert_array_equal(grid, plan.points)


def test_from_msg_rejects_bad_layouts() -> None:
    msg = to_msg(sample_command())
    with pytest.raises(WrongSchema, match='PlantState'):
        from_msg(msg, PlantState)
    msg.layout.dim[0].label = 'hev_msgs_py/PowertrainCommand@3'
    with pytest.raises(WrongVersion):
        from_msg(msg, PowertrainCommand)
    msg = to_msg(sample_command())
    msg.layout.dim[0].size = 7
    with pytest.raises(WrongLayout, match=r'layout.dim\[0\].size'):
        from_msg(msg, PowertrainCommand)
    msg = to_msg(sample_command())
    msg.layout.data_offset = 1
    with pytest.raises(WrongLayout, match='data_offset'):
        from_msg(msg, PowertrainCommand)
    msg = to_msg(sample_command())
    msg.layout.dim.append(MultiArrayDimension(label='x', size=1, stride=1))
    with pytest.raises(WrongLayout, match='layout.dim'):
        from_msg(msg, PowertrainCommand)
    msg = to_msg(sample_command())
    msg.layout.dim = []
    with pytest.raises(WrongSchema, match='layout.dim'):
        from_msg(msg, PowertrainCommand)
    msg = to_msg(sample_plan(3))
    msg.layout.dim[1].label = 'columns'
    with pytest.raises(WrongLayout, match=r'layout.dim\[1\].label'):
        from_msg(msg, PlannedTrajectory)
    with pytest.raises(WrongLayout, match='layout'):
        from_msg(object(), PlantState)


def test_from_msg_rejects_bad_values() -> None:
    msg = to_msg(sample_command())
    data = list(msg.data)
    data[-1] = -3.0
    msg.data = data
    with pytest.raises(BadValue, match="'tau_b_nm' = -3.0"):
        from_msg(msg, PowertrainCommand)


def test_float64_and_bool_messages() -> None:
    m = float64_msg(0.625)
    assert isinstance(m, Float64) and m.data == 0.625
    assert float64_value(m) == 0.625
    with pytest.raises(NonFinite, match="std_msgs/Float64: field 'soc' = nan"):
        float64_msg(math.nan, name='soc')
    with pytest.raises(NonFinite):
        float64_value(Float64(data=math.inf))
    with pytest.raises(BadValue):
        float64_msg('1.0')  # type: ignore[arg-type]
    b = bool_msg(True)
    assert isinstance(b, Bool) and b.data is True


@pytest.mark.parametrize('record', samples(), ids=lambda r: type(r).__name__)
def test_cdr_rclpy_and_rosbags_jazzy_typestore(record: Record, typestore: Any) -> None:
    """What a bag stores (CDR of Float64MultiArray) decodes offline to the same record."""
    raw = serialize_message(to_msg(record))
    assert isinstance(raw, bytes)
    # rclpy back
    back = deserialize_message(raw, Float64MultiArray)
    assert from_msg(back, type(record)) == record
    # rosbags, no ROS needed: the same record through the ROS-free duck-typed decoder
    offline = typestore.deserialize_cdr(raw, TYPENAME)
    assert isinstance(offline.data, np.ndarray)
    assert from_multiarray(offline, type(record)) == record
    assert from_msg(offline, record.SCHEMA) == record
    # and rosbags-serialised bytes read by rclpy
    raw2 = typestore.serialize_cdr(offline, TYPENAME)
    assert len(raw2) == len(raw)  # bytes may differ in CDR alignment padding only
    assert from_msg(deserialize_message(bytes(raw2), Float64MultiArray), type(record)) == record


def test_duck_typed_layout_errors_are_schema_errors() -> None:
    fake = SimpleNamespace(layout=SimpleNamespace(dim=[5], data_offset=0), data=[0.0])
    with pytest.raises(WrongLayout):
        from_multiarray(fake, PlantState)
    fake = SimpleNamespace(
        layout=SimpleNamespace(
            dim=[SimpleNamespace(label=PLANT_STATE.label, size=25.0, stride=25)], data_offset=0
        ),
        data=list(sample_state().values()),
    )
    with pytest.raises(WrongLayout, match='size'):
        from_multiarray(fake, PlantState)


def test_rows_to_msgs_equals_to_msg_of_each_record() -> None:
    from hev_msgs_py.convert import rows_to_msgs
    from hev_msgs_py.schemas import records_from_rows
    recs = [sample_state(time_s=float(i), step_index=i, soc=0.5 + 0.01 * i) for i in range(7)]
    rows = np.array([r.values() for r in recs])
    msgs = rows_to_msgs(PlantState, rows)
    assert len(msgs) == 7
    for rec, msg in zip(recs, msgs):
        ref = to_msg(rec)
        assert serialize_message(msg) == serialize_message(ref)
        assert from_msg(msg, PlantState) == rec
    back = records_from_rows(PlantState, rows)
    assert back == recs
    assert all(type(r.mode) is Mode and type(r.step_index) is int for r in back)


@pytest.mark.parametrize('field, value, error', [
    ('soc', float('nan'), NonFinite),
    ('tau_b_nm', -1.0, BadValue),
    ('step_index', 2.5, BadValue),
    ('u_c1', 1.0, BadValue),        # (1, 1) with mode SPLIT: mode does not match the clutches
])
def test_rows_to_msgs_names_the_bad_row_and_field(field: str, value: float, error: type) -> None:
    from hev_msgs_py.convert import rows_to_msgs
    rows = np.array([sample_state(step_index=i).values() for i in range(4)])
    rows[2, PLANT_STATE.index(field)] = value
    with pytest.raises(error) as info:
        rows_to_msgs(PlantState, rows)
    assert info.value.row == 2
    assert field in info.value.field


def test_rows_to_msgs_rejects_a_wrong_shape() -> None:
    from hev_msgs_py.convert import rows_to_msgs
    from hev_msgs_py.errors import WrongLength
    with pytest.raises(WrongLength, match='must be'):
        rows_to_msgs(PlantState, np.zeros((3, PLANT_STATE.n_fields - 1)))
    with pytest.raises(TypeError, match='flat schema'):
        rows_to_msgs(PlannedTrajectory, np.zeros((1, 6)))
