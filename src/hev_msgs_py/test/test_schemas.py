"""Schemas: field orders, round trips, every rejection, modes and clutches."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import sample_command, sample_plan, sample_state, samples

from hev_msgs_py import schemas as S
from hev_msgs_py.errors import (
    BadValue,
    NonFinite,
    SchemaError,
    WrongLayout,
    WrongLength,
    WrongSchema,
    WrongVersion,
)
from hev_msgs_py.schemas import (
    PLAN_COLUMNS,
    PLAN_POINT,
    PLANNED_TRAJECTORY,
    PLANT_STATE,
    POWERTRAIN_COMMAND,
    Mode,
    PlannedTrajectory,
    PlanPoint,
    PlantState,
    PowertrainCommand,
    clutches_of,
    decode,
    encode,
    mode_from_clutches,
)

CMD = POWERTRAIN_COMMAND.label


def cmd_data(**over: float) -> list[float]:
    """Wire data of the sample command with some fields replaced (no validation)."""
    values = dict(zip(POWERTRAIN_COMMAND.field_names, sample_command().values()))
    values.update(over)
    return [float(v) for v in values.values()]


# ---------------------------------------------------------------- field orders (the contract)


def test_field_orders_are_the_documented_ones() -> None:
    assert PLANT_STATE.field_names == (
        'time_s', 'v_m_s', 'omega_e_rad_s', 'omega_g_rad_s', 'omega_m_rad_s', 'tau_e_nm',
        'tau_g_nm', 'tau_m_nm', 'tau_b_nm', 'soc', 'p_batt_w', 'fuel_rate_g_s', 'fuel_g',
        'mode', 'u_c1', 'u_c2', 'clutch_loss_j', 'step_index', 'rejected_commands',
        'missed_commands', 'rejected_bad_schema', 'rejected_nonfinite', 'rejected_bad_clutch',
        'rejected_torque_limit', 'rejected_stale_step',
    )
    assert POWERTRAIN_COMMAND.field_names == (
        'step_index', 'u_c1', 'u_c2', 'tau_e_nm', 'omega_e_ref_rad_s', 'tau_g_nm', 'tau_m_nm',
        'tau_b_nm',
    )
    assert PLANNED_TRAJECTORY.field_names == (
        'n_steps', 'dt_s', 'case_code', 'model_code', 'soc0', 'total_cost_g',
    )
    assert PLAN_COLUMNS == (
        'time_s', 'mode', 'tau_e_nm', 'omega_e_rad_s', 'tau_m_nm', 'tau_g_nm', 'tau_b_nm',
        'soc', 'cost_g', 'v_m_s',
    )
    assert PLANNED_TRAJECTORY.row_schema is PLAN_POINT


def test_labels_and_registry() -> None:
    assert PLANT_STATE.label == 'hev_msgs_py/PlantState@1'
    assert CMD == 'hev_msgs_py/PowertrainCommand@1'
    assert PLANNED_TRAJECTORY.label == 'hev_msgs_py/PlannedTrajectory@1'
    assert PLAN_POINT.label == 'hev_msgs_py/PlanPoint@1'
    assert set(S.SCHEMAS) == {
        'hev_msgs_py/PlantState', 'hev_msgs_py/PowertrainCommand', 'hev_msgs_py/PlanPoint',
        'hev_msgs_py/PlannedTrajectory',
    }
    for schema in S.SCHEMAS.values():
        assert schema.record_type.SCHEMA is schema
        assert S.schema_of(schema.record_type) is schema
        assert all(f.unit and f.description for f in schema.fields)
        assert len(set(schema.field_names)) == schema.n_fields
        assert schema.markdown_table().count('\n|') == schema.n_fields + 2
    assert S.parse_label('hev_msgs_py/PlantState@12') == ('hev_msgs_py/PlantState', 12)


def test_field_metadata() -> None:
    assert PLANT_STATE.field('mode').enum is Mode
    assert PLANT_STATE.field('mode').allowed == (0, 1, 2)
    assert PLANT_STATE.field('u_c1').allowed == (0, 1)
    assert PLANT_STATE.field('step_index').integer
    assert not PLANT_STATE.field('soc').integer
    assert POWERTRAIN_COMMAND.field('tau_b_nm').minimum == 0.0
    with pytest.raises(KeyError, match='no field'):
        PLANT_STATE.index('nope')
    assert S.REJECTION_COUNTERS == (
        'rejected_bad_schema', 'rejected_nonfinite', 'rejected_bad_clutch',
        'rejected_torque_limit', 'rejected_stale_step',
    )


# ---------------------------------------------------------------- round trips


@pytest.mark.parametrize('record', samples(), ids=lambda r: type(r).__name__)
def test_encode_decode_round_trip(record: S.Record) -> None:
    label, data = encode(record)
    assert label == record.SCHEMA.label
    assert isinstance(data, list) and all(type(x) is float for x in data)
    assert decode(label, data) == record
    assert decode(label, data, record.SCHEMA) == record
    assert decode(label, data, type(record)) == record
    assert decode(label, np.asarray(data), type(record)) == record
    assert decode(label, tuple(data), type(record)) == record


def test_records_are_frozen_typed_and_coerced() -> None:
    st = sample_state(mode=2.0, u_c1=0.0, u_c2=np.float64(1.0), step_index=np.int64(12))
    assert st.mode is Mode.SPLIT and type(st.u_c2) is int and type(st.step_index) is int
    assert type(st.soc) is float
    with pytest.raises(dataclasses.FrozenInstanceError):
        st.soc = 0.5  # type: ignore[misc]
    assert hash(st) == hash(sample_state())
    assert dataclasses.replace(st, soc=0.5).soc == 0.5
    cmd = PowertrainCommand.for_mode(Mode.SPLIT, step_index=4, tau_m_nm=3.0)
    assert (cmd.u_c1, cmd.u_c2, cmd.mode) == (0, 1, Mode.SPLIT)


def test_plan_helpers() -> None:
    plan = sample_plan(7)
    assert len(plan) == plan.n_steps == 7
    assert plan.points.shape == (7, 10) and not plan.points.flags.writeable
    np.testing.assert_array_equal(plan.modes, np.arange(7) % 3)
    np.testing.assert_array_equal(plan.column('v_m_s'), 2.0 * np.arange(7))
    p3 = plan.point(3)
    assert isinstance(p3, PlanPoint) and p3.mode is Mode.EV and p3.time_s == 3.0
    again = PlannedTrajectory.from_points(
        [plan.point(k) for k in range(7)], dt_s=1.0, case_code=3, model_code=1, soc0=0.6,
        total_cost_g=42.5,
    )
    assert again == plan
    assert plan != sample_plan(6)
    label, data = encode(plan)
    assert len(data) == 6 + 7 * 10
    assert data[:6] == [7.0, 1.0, 3.0, 1.0, 0.6, 42.5]
    assert data[6 + 10 * 2 + 1] == 2.0  # row 2, column 'mode'
    wire = S.to_wire(plan)
    assert [(d.label, d.size, d.stride) for d in wire.dims] == [
        (PLANNED_TRAJECTORY.label, 7, 70), (PLAN_POINT.label, 10, 10),
    ]
    assert wire.data_offset == 6


# ---------------------------------------------------------------- rejections


def _raises(exc: type[SchemaError], label: object, data: object, *names: str,
            schema: object = PowertrainCommand) -> SchemaError:
    with pytest.raises(exc) as info:
        decode(label, data, schema)  # type: ignore[call-overload]
    err = info.value
    assert type(err) is exc
    assert isinstance(err, ValueError) and isinstance(err, SchemaError)
    for name in names:
        assert name in str(err), f'{name!r} not in {err}'
    return err


def test_wrong_label_and_other_schema() -> None:
    _raises(WrongSchema, 'hev_msgs_py/PlantState@1', cmd_data(), 'PlantState',
            'layout.dim[0].label', CMD)
    _raises(WrongSchema, 'PowertrainCommand', cmd_data(), 'PowertrainCommand', 'label')
    _raises(WrongSchema, 'hev_msgs_py/PowertrainCommand@1\n', cmd_data(), 'label')
    _raises(WrongSchema, 'hev_msgs_py/PowertrainCommand@v1', cmd_data(), 'label')
    _raises(WrongSchema, None, cmd_data(), 'label')
    _raises(WrongSchema, 'other_pkg/Thing@1', cmd_data(), 'other_pkg/Thing@1', schema=None)


def test_other_version() -> None:
    err = _raises(WrongVersion, 'hev_msgs_py/PowertrainCommand@2', cmd_data(),
                  'hev_msgs_py/PowertrainCommand@2', 'version 2', 'layout.dim[0].label')
    assert isinstance(err, WrongSchema)
    _raises(WrongVersion, 'hev_msgs_py/PlantState@7', [0.0] * 25, 'version 7', schema=None)


def test_wrong_length_names_the_missing_fields() -> None:
    err = _raises(WrongLength, CMD, cmd_data()[:-2], 'tau_m_nm', 'tau_b_nm', '6 values')
    assert err.field == 'data' and err.value == 6
    _raises(WrongLength, CMD, cmd_data() + [0.0], 'extra', 'tau_b_nm')
    _raises(WrongLength, CMD, [], 'step_index')
    plan_label, plan_data = encode(sample_plan(4))
    _raises(WrongLength, plan_label, plan_data[:-1], 'n_steps = 4', '46 values',
            schema=PlannedTrajectory)
    _raises(WrongLength, plan_label, plan_data[:3], 'soc0', schema=PlannedTrajectory)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize('field', POWERTRAIN_COMMAND.field_names)
def test_non_finite_in_any_command_field(field: str, bad: float) -> None:
    err = _raises(NonFinite, CMD, cmd_data(**{field: bad}), f"'{field}'", CMD)
    value = float(err.value)  # type: ignore[arg-type]
    assert err.field == field and (math.isnan(value) if math.isnan(bad) else value == bad)


def test_non_finite_in_state_and_plan_rows() -> None:
    data = list(sample_state().values())
    data[PLANT_STATE.index('soc')] = math.nan
    _raises(NonFinite, PLANT_STATE.label, data, "'soc'", schema=PlantState)
    label, pdata = encode(sample_plan(4))
    pdata[6 + 10 * 2 + PLAN_POINT.index('omega_e_rad_s')] = math.inf
    err = _raises(NonFinite, label, pdata, 'row 2', "'omega_e_rad_s'", schema=None)
    assert err.row == 2


@pytest.mark.parametrize('pair', [(1, 0), (2, 0), (0, 2), (0.5, 1), (-1, 0)])
def test_bad_clutch_pair(pair: tuple[float, float]) -> None:
    named = 'u_c2' if pair == (0, 2) else 'u_c1'
    err = _raises(BadValue, CMD, cmd_data(u_c1=pair[0], u_c2=pair[1]), named)
    assert named in err.field.split(',')
    assert S.rejection_counter(err) == 'rejected_bad_clutch'


def test_clutch_pair_message_names_both_fields_and_the_fix() -> None:
    err = _raises(BadValue, CMD, cmd_data(u_c1=1, u_c2=0), 'u_c1', 'u_c2', '(1, 0)', 'EV',
                  'parallel', 'power-split')
    assert err.field == 'u_c1,u_c2' and err.value == (1, 0)


def test_negative_brake() -> None:
    err = _raises(BadValue, CMD, cmd_data(tau_b_nm=-0.5), "'tau_b_nm'", '-0.5', '>= 0')
    assert err.field == 'tau_b_nm' and err.value == -0.5
    assert S.rejection_counter(err) == 'rejected_bad_schema'
    label, pdata = encode(sample_plan(3))
    pdata[6 + 10 * 1 + PLAN_POINT.index('tau_b_nm')] = -1.0
    _raises(BadValue, label, pdata, 'row 1', 'tau_b_nm', schema=PlannedTrajectory)


def test_bad_integer_and_enum_values() -> None:
    _raises(BadValue, CMD, cmd_data(step_index=2.5), "'step_index'", '2.5', 'integer')
    _raises(BadValue, CMD, cmd_data(step_index=-1), "'step_index'", '>= 0')
    _raises(BadValue, CMD, cmd_data(step_index=2.0**60), "'step_index'")
    data = list(sample_state().values())
    data[PLANT_STATE.index('mode')] = 3.0
    _raises(BadValue, PLANT_STATE.label, data, "'mode'", '3', schema=PlantState)
    data[PLANT_STATE.index('mode')] = 1.0  # parallel, but the clutches say power-split
    _raises(BadValue, PLANT_STATE.label, data, 'mode', 'u_c1', 'u_c2', schema=PlantState)
    data = list(sample_state().values())
    data[PLANT_STATE.index('soc')] = 1.25
    _raises(BadValue, PLANT_STATE.label, data, "'soc'", '<= 1', schema=PlantState)
    label, pdata = encode(sample_plan(5))
    pdata[6 + 10 * 4 + 1] = 1.5
    _raises(BadValue, label, pdata, 'row 4', "'mode'", schema=PlannedTrajectory)
    pdata = encode(sample_plan(5))[1]
    pdata[0] = 0.0
    _raises(BadValue, label, pdata, "'n_steps'", schema=PlannedTrajectory)
    pdata = encode(sample_plan(5))[1]
    pdata[1] = 0.0
    _raises(BadValue, label, pdata, "'dt_s'", '> 0', schema=PlannedTrajectory)


def test_data_that_is_not_numbers() -> None:
    _raises(WrongLayout, CMD, 'abcdefgh', 'data')
    _raises(WrongLayout, CMD, [[0.0] * 8], 'data', '1-D')
    _raises(WrongLayout, CMD, ['0'] * 8, 'data')
    _raises(WrongLayout, CMD, [0.0] * 7 + [1j], 'data')
    _raises(WrongLayout, CMD, 3.0, 'data')
    _raises(NonFinite, CMD, [0] * 7 + [10**400], 'data')


def test_records_validate_on_construction() -> None:
    with pytest.raises(BadValue, match="'tau_b_nm' = -1.0"):
        sample_command(tau_b_nm=-1.0)
    with pytest.raises(BadValue, match=r'u_c1, u_c2\) = \(1, 0\)'):
        sample_command(u_c1=1, u_c2=0)
    with pytest.raises(NonFinite, match="'v_m_s' = nan"):
        sample_state(v_m_s=math.nan)
    with pytest.raises(BadValue, match="'tau_e_nm' = '1.0'"):
        sample_command(tau_e_nm='1.0')
    with pytest.raises(WrongLength, match='points'):
        PlannedTrajectory(n_steps=3, dt_s=1.0, case_code=0, model_code=0, soc0=0.5,
                          total_cost_g=0.0, points=np.zeros((2, 10)))
    with pytest.raises(WrongLayout, match='columns'):
        PlannedTrajectory.from_columns(dt_s=1.0, case_code=0, model_code=0, soc0=0.5,
                                       total_cost_g=0.0, time_s=[0.0])


def test_rejection_counter_mapping() -> None:
    def err(label: str, data: list[float]) -> SchemaError:
        with pytest.raises(SchemaError) as info:
            decode(label, data, PowertrainCommand)
        return info.value

    assert S.rejection_counter(err('x', cmd_data())) == 'rejected_bad_schema'
    assert S.rejection_counter(err(CMD, cmd_data()[:3])) == 'rejected_bad_schema'
    assert S.rejection_counter(err(CMD, cmd_data(tau_e_nm=math.nan))) == 'rejected_nonfinite'
    assert S.rejection_counter(err(CMD, cmd_data(u_c2=3))) == 'rejected_bad_clutch'
    assert set(S.REJECTION_COUNTERS) >= {'rejected_bad_schema', 'rejected_nonfinite',
                                         'rejected_bad_clutch'}


# ---------------------------------------------------------------- modes and clutches


def test_modes_and_clutches() -> None:
    assert [int(m) for m in Mode] == [0, 1, 2]
    assert clutches_of(Mode.EV) == (0, 0)
    assert clutches_of(Mode.PARALLEL) == (1, 1)
    assert clutches_of(Mode.SPLIT) == (0, 1)
    assert clutches_of(2) == (0, 1)
    for mode in Mode:
        assert mode_from_clutches(*clutches_of(mode)) is mode
    assert mode_from_clutches(1.0, np.float64(1.0)) is Mode.PARALLEL
    with pytest.raises(BadValue, match=r'u_c1, u_c2\) = \(1, 0\)'):
        mode_from_clutches(1, 0)
    with pytest.raises(BadValue, match="'u_c2' = 0.5"):
        mode_from_clutches(0, 0.5)
    with pytest.raises(BadValue, match="'mode' = 3"):
        clutches_of(3)
    with pytest.raises(BadValue, match="'mode'"):
        clutches_of('EV')
