"""Topic names, their validation, the topic table, and the QoS profiles behind it."""

from __future__ import annotations

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_check_compatible

from hev_msgs_py import qos
from hev_msgs_py.errors import TopicNameError
from hev_msgs_py.schemas import SCHEMAS
from hev_msgs_py.topics import (
    TABLE,
    Topics,
    compact_markdown_table,
    join_topic,
    markdown_table,
    validate_namespace,
)


def test_default_names() -> None:
    t = Topics()
    assert t.namespace == '/hev'
    assert (t.state, t.command, t.plan, t.soc, t.speed, t.route_done, t.clock) == (
        '/hev/state', '/hev/command', '/hev/plan', '/hev/soc', '/hev/speed',
        '/hev/route_done', '/clock',
    )
    assert t.all()['state'] == '/hev/state'
    assert Topics('/fleet/car_1').command == '/fleet/car_1/command'
    assert Topics('/').state == '/state'
    assert Topics('/x').clock == '/clock'
    with pytest.raises(KeyError, match='no topic'):
        t.full('nope')


@pytest.mark.parametrize(
    'bad, words',
    [
        ('hev', 'start with'),
        ('', 'start with'),
        ('/hev/', 'end with'),
        ('//hev', '//'),
        ('/hev//car', '//'),
        ('/hev-1', 'letters, digits'),
        ('/hév', 'letters, digits'),
        ('/hev car', 'letters, digits'),
        ('/~hev', 'letters, digits'),
        ('/1hev', 'digit'),
        ('/hev/2car', 'digit'),
        (None, 'string'),
        (5, 'string'),
    ],
)
def test_bad_namespaces(bad: object, words: str) -> None:
    with pytest.raises(TopicNameError, match=words) as info:
        Topics(bad)  # type: ignore[arg-type]
    assert isinstance(info.value, ValueError)
    assert repr(bad) in str(info.value)


def test_good_namespaces() -> None:
    for ns in ('/', '/hev', '/a_b/c9', '/_x', '/A/B/C'):
        assert validate_namespace(ns) == ns


def test_table_rows() -> None:
    keys = [r.key for r in TABLE]
    assert keys == ['state', 'command', 'plan', 'soc', 'speed', 'route_done', 'clock']
    t = Topics('/car')
    for row, full in zip(TABLE, t.table()):
        assert getattr(t, row.key) == full.topic
        assert row.msg_type.split('/')[0] in ('std_msgs', 'rosgraph_msgs')
        assert row.msg_type.split('/')[2] in ('Float64MultiArray', 'Float64', 'Bool', 'String',
                                              'Clock')
        if row.msg_type.endswith('Float64MultiArray'):
            name = row.schema.split('@')[0]
            assert SCHEMAS[name].label == row.schema
        else:
            assert row.schema == ''
        assert row.publisher and row.rate and row.description and row.subscribers


def test_markdown_table() -> None:
    md = markdown_table('/hev')
    lines = md.strip().splitlines()
    assert len(lines) == 2 + len(TABLE)
    assert lines[0].startswith('| topic | type | schema | QoS | publisher |')
    assert '`/hev/state`' in md and '`hev_msgs_py/PlantState@1`' in md and '`/clock`' in md
    assert all(line.count('|') == lines[0].count('|') for line in lines)


def test_table_qos_words_match_the_profiles() -> None:
    for row in TABLE:
        assert row.qos in qos.PROFILES
        assert qos.describe(qos.qos_for(row.key)) == row.qos_summary, row.key


def test_best_effort_clock_publisher_would_not_serve_a_reliable_subscriber() -> None:
    best_effort_pub = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    compat, _ = qos_check_compatible(best_effort_pub, qos.CLOCK_QOS)
    assert compat.name == 'ERROR'


def test_profiles() -> None:
    for p in (qos.STATE_QOS, qos.COMMAND_QOS, qos.CLOCK_QOS):
        assert p.reliability == ReliabilityPolicy.RELIABLE
        assert p.durability == DurabilityPolicy.VOLATILE
    assert qos.STATE_QOS.depth == qos.CLOCK_QOS.depth == qos.STATE_DEPTH == 1000
    assert qos.COMMAND_QOS.depth == qos.COMMAND_DEPTH == 1000
    assert qos.PLAN_QOS.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos.PLAN_QOS.reliability == ReliabilityPolicy.RELIABLE and qos.PLAN_QOS.depth == 1
    assert qos.LATCHED_QOS.durability == DurabilityPolicy.TRANSIENT_LOCAL
    copy = qos.qos_for('state')
    assert copy == qos.STATE_QOS and copy is not qos.STATE_QOS
    with pytest.raises(KeyError):
        qos.qos_for('nope')


def test_clock_qos_matches_time_source_and_reliable_subscribers() -> None:
    # rclpy's TimeSource subscribes to /clock best-effort, depth 1
    time_source = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
    for sub in (time_source, qos.CLOCK_SUB_QOS, qos.CLOCK_QOS):
        compat, reason = qos_check_compatible(qos.CLOCK_QOS, sub)
        assert compat.name != 'ERROR', reason  # WARNING only for system_default liveliness


def test_latched_publisher_serves_volatile_and_latched_subscribers() -> None:
    for sub in (qos.PLAN_QOS, qos.STATE_QOS):
        compat, reason = qos_check_compatible(qos.PLAN_QOS, sub)
        assert compat.name != 'ERROR', reason


def test_readme_topic_tables_are_the_generated_ones() -> None:
    """The README's short topic table is compact_markdown_table('/hev') and the full one in
    docs/interfaces.md is markdown_table('/hev'), so neither can drift."""
    from pathlib import Path
    root = Path(__file__).resolve().parents[3]
    readme, interfaces = root / 'README.md', root / 'docs' / 'interfaces.md'
    if not readme.is_file() or not interfaces.is_file():
        pytest.skip('README.md not beside the package sources (installed elsewhere)')
    assert compact_markdown_table('/hev').strip() in readme.read_text(encoding='utf-8')
    assert markdown_table('/hev').strip() in interfaces.read_text(encoding='utf-8')


def test_join_topic() -> None:
    assert join_topic('/hev', 'state') == '/hev/state'
    assert join_topic('/', 'state') == join_topic('', 'state') == '/state'
    assert join_topic('/hev', '/clock') == '/clock'
    assert Topics('/a/b').full('command') == join_topic('/a/b', 'command')
