"""The node parameters without ROS: one spec per node (the plant, recorder and replay of
hev_sim_node, the planner here), one validation, one --help text."""

from __future__ import annotations

import pytest

from hev_sim_node.plant.node_params import (PLANT, RECORDER, REPLAY, NodeParameterError, ParamSpec,
                                            substeps_of, topic_namespace, wants_help)

from hev_dp_planner.control.planner_params import PLANNER

SPECS = (PLANT, PLANNER, RECORDER, REPLAY)


@pytest.mark.parametrize('spec', SPECS, ids=lambda s: s.prog)
def test_defaults_are_valid_and_every_parameter_is_described(spec):
    values = dict(spec.defaults())
    if spec is REPLAY:
        values['bag'] = 'some/bag'              # the one required parameter
    assert spec.validate(values).keys() == values.keys()
    for p in spec.params:
        assert p.description, p.name
        assert p.kind in ('bool', 'int', 'float', 'str', 'str[]')
        if p.kind in ('int', 'float'):
            assert p.low is not None and p.high is not None, f'{spec.prog}.{p.name}: no range'
    text = spec.usage()
    assert text.startswith(f'usage: {spec.prog} ')
    for p in spec.params:
        assert f'  {p.name} (' in text


@pytest.mark.parametrize('spec, name, value, fragments', [
    (PLANT, 'pacing', 'fast', ["pacing = 'fast'", 'lockstep']),
    (PLANT, 'max_lookahead_steps', 0, ['max_lookahead_steps = 0', 'integer >= 1']),
    (PLANT, 'soc0', 1.5, ['soc0 = 1.5', '[0, 1]']),
    (PLANT, 'lockstep_timeout_s', -1.0, ['lockstep_timeout_s = -1.0', '>= 0']),
    (PLANT, 'lockstep_timeout_s', float('nan'), ['lockstep_timeout_s = nan', 'finite']),
    (PLANT, 'real_time_factor', 0.0, ['real_time_factor = 0.0', 'positive']),
    (PLANT, 'namespace', 'hev', ["'hev'", 'must start with "/"']),
    (PLANT, 'min_subscribers', True, ['min_subscribers = True', 'an integer']),
    (PLANNER, 'case', 9, ['case = 9', 'cases 1-4']),
    (PLANNER, 'min_subscribers', 0, ['min_subscribers = 0', 'at least 1']),
    (PLANNER, 'soc0', 1.5, ['soc0 = 1.5', 'outside the SoC bounds']),
    (PLANNER, 'early_steps', 10, ['early_steps = 10', '0..9']),
    (PLANNER, 'formulation', 'fast', ["formulation = 'fast'", 'drivable']),
    (RECORDER, 'storage', 'rosbag1', ["storage 'rosbag1'", 'mcap']),
    (RECORDER, 'flush_period_s', 0, ['flush_period_s = 0', '(0, 3600)']),
    (RECORDER, 'flush_sim_period_s', 'x', ["flush_sim_period_s = 'x'", 'a number']),
    (REPLAY, 'bag', '', ['bag', 'required']),
    (REPLAY, 'rate', -1, ['rate = -1', '>= 0']),
])
def test_a_bad_value_names_the_parameter_and_the_value(spec, name, value, fragments):
    values = {**spec.defaults(), **({'bag': 'b'} if spec is REPLAY else {}), name: value}
    with pytest.raises(NodeParameterError) as err:
        spec.validate(values)
    for fragment in fragments:
        assert fragment in str(err.value), (fragment, str(err.value))


def test_an_unknown_parameter_is_an_error():
    with pytest.raises(NodeParameterError, match='unknown parameter'):
        PLANT.validate({'pacing_typo': 'lockstep'})


def test_normalised_values():
    p = ParamSpec('rate', 1.0, 'r', 0.0, 10.0, dynamic_typing=True)
    assert p.validate(2) == 2.0 and isinstance(p.validate(2), float)
    assert ParamSpec('topics', (), 't').validate(['a', 'b']) == ('a', 'b')
    assert ParamSpec('x', 1.0, 'x', 0.0, 1.0, low_open=True).constraint() == 'in (0, 1]'


def test_plant_state_rate_must_divide_the_control_step():
    assert substeps_of(10.0, 1.0) == 10
    with pytest.raises(NodeParameterError, match='state_rate_hz = 2.5'):
        PLANT.validate({'state_rate_hz': 2.5, 'control_dt_s': 1.0})


def test_help_and_namespace_rules():
    assert wants_help(['--help']) and wants_help(['-h', '--ros-args', '-p', 'x:=1'])
    assert not wants_help(['--ros-args', '-p', 'x:=1', '--help'])     # a ROS argument
    assert not wants_help([])
    assert topic_namespace('', '/car1') == '/car1'
    assert topic_namespace('/old', '/car1') == '/old'                # the deprecated alias
