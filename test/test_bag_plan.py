"""The ROS-free rules of ``bag record`` / ``bag play`` (arm2r.bag.plan) and their text output
(arm2r.bag.console), without DDS and without importing rclpy (the nodes that use them are
tested in test_bag_record.py and test_bag_play.py)."""

from __future__ import annotations

import doctest
import io
import subprocess
import sys

import pytest

from arm2r.bag import console, plan
from arm2r.bag.mcap_io import BagError, BagSummary, TopicSummary

S = 1_000_000_000


def _summary(*topics: TopicSummary, start_ns=10 * S, end_ns=14 * S, complete=True,
             error=None) -> BagSummary:
    return BagSummary(path='x.mcap', size_bytes=2048, profile='ros2', library='test',
                      message_count=sum(t.count for t in topics), start_ns=start_ns,
                      end_ns=end_ns, topics={t.topic: t for t in topics}, complete=complete,
                      error=error)


JOINTS = TopicSummary('/joint_states', 'sensor_msgs/msg/JointState', count=5)
POSE = TopicSummary('pose', 'geometry_msgs/msg/PoseStamped', count=2)  # recorded without '/'
JSON = TopicSummary('/json', 'std_msgs/msg/String', count=3, message_encoding='json')
EMPTY = TopicSummary('/empty', 'std_msgs/msg/String', count=0)
ALIEN = TopicSummary('/alien', 'no_such_pkg/msg/Thing', count=1)


def _classes(type_name: str) -> type:
    if type_name.startswith('no_such_pkg/'):
        raise BagError(f'message type {type_name} is not installed')
    return type(type_name.rsplit('/', 1)[-1], (), {})


def _plan(summary, **kwargs):
    warnings = []
    result = plan.plan_play(summary, warn=warnings.append, load_class=_classes, **kwargs)
    return result, warnings


def test_doctests():
    for module in (plan, console):
        assert doctest.testmod(module).failed == 0


def test_importing_the_rules_and_the_scenarios_does_not_import_rclpy():
    code = ('import sys, arm2r.bag.plan, arm2r.bag.console, arm2r.bag.plot, '
            'arm2r.scenario_steps, arm2r.scenarios, arm2r.demo; print("rclpy" in sys.modules)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == 'False'


def test_play_plan_keeps_decodable_topics_and_says_why_it_drops_the_others():
    result, warnings = _plan(_summary(JOINTS, POSE, JSON, EMPTY, ALIEN))
    assert list(result.classes) == ['/joint_states', 'pose']
    assert result.classes['pose'].__name__ == 'PoseStamped'
    assert (result.start_ns, result.end_ns) == (10 * S, 14 * S)
    assert warnings == [
        "skipping /json: message encoding 'json', not 'cdr' (only CDR is played)",
        'skipping /alien: message type no_such_pkg/msg/Thing is not installed']


def test_play_plan_selects_topics_with_or_without_the_slash_and_remaps():
    remap = plan.parse_remaps(['/pose:=/replay/pose', 'nowhere:=/x'])
    result, warnings = _plan(_summary(JOINTS, POSE), topics=['/pose', 'missing'], remap=remap)
    assert list(result.classes) == ['pose']
    assert result.target('pose') == '/replay/pose'
    assert result.target('/joint_states') == '/joint_states'
    assert warnings == ['/missing is not in the bag (or has no messages)',
                        '--remap /nowhere: that topic is not played']


@pytest.mark.parametrize(('summary', 'kwargs', 'message'), [
    (_summary(EMPTY, start_ns=None, end_ns=None), {}, 'has no messages to play'),
    (_summary(JOINTS), {'topics': ['/other']}, 'no topic of x.mcap matches --topics /other'),
    (_summary(JSON, ALIEN), {}, 'nothing to play in x.mcap'),
    (_summary(JOINTS), {'start_offset': 4.5}, '--start-offset 4.5 s is past the end'),
])
def test_play_plan_refuses_with_one_line(summary, kwargs, message):
    with pytest.raises(BagError, match=message.replace('.', r'\.')):
        _plan(summary, **kwargs)


def test_play_plan_starts_at_the_offset_and_warns_about_an_incomplete_bag():
    result, warnings = _plan(_summary(JOINTS, complete=False, error='truncated at 100'),
                             start_offset=4.0)
    assert result.start_ns == 14 * S  # exactly the end is still playable
    assert warnings == ['truncated at 100; playing the 5 readable messages']


def test_replay_timing_maps_log_times_to_wall_times_and_back():
    timing = plan.ReplayTiming(start_ns=2 * S, end_ns=6 * S, rate=0.5)
    assert timing.total_s == 8.0
    assert timing.due_s(2 * S - 1) is None
    assert timing.due_s(3 * S) == 2.0
    assert timing.bag_time_ns(2.0) == 3 * S
    assert timing.bag_time_ns(100.0) == 6 * S  # held at the end
    assert plan.ReplayTiming(5 * S, 5 * S, 3.0).total_s == 0.0


def test_playback_policies_follow_the_recorded_publishers_when_they_agree():
    two = '- reliability: best_effort\n  durability: transient_local\n' * 2
    assert plan.playback_policies(two) == ('best_effort', 'transient_local')
    # rosbag2 metadata version 8 wrote rmw enum numbers: 2 = best effort, 1 = transient local.
    assert plan.playback_policies('- reliability: 2\n  durability: 1\n') == (
        'best_effort', 'transient_local')
    assert plan.playback_policies('- reliability: 2\n- reliability: reliable\n') == (
        'reliable', 'volatile')
    for odd in ('', '{not: [yaml', '- reliability: best_available\n', '- reliability: true\n',
                '- reliability: 99\n', 'just text'):
        assert plan.playback_policies(odd) == ('reliable', 'volatile')


def test_recorder_takes_named_topics_or_all_but_the_excluded_and_hidden():
    assert plan.records_topic('/a', ['/a'], False)
    assert not plan.records_topic('/b', ['/a'], True)
    assert plan.records_topic('/joint_states', None, False)
    for topic in ('/rosout', '/clock', '/ns/_hidden/x'):
        assert not plan.records_topic(topic, None, False)
        assert plan.records_topic(topic, None, True)


def test_argument_checks_and_remap_rules():
    plan.check_positive('--rate', None)
    plan.check_positive('--delay', 0.0, allow_zero=True)
    for value in (0.0, -1.0, float('nan'), float('inf')):
        with pytest.raises(BagError, match='--rate must be a finite number > 0'):
            plan.check_positive('--rate', value)
    for rule in ('a', ':=b', 'a:='):
        with pytest.raises(BagError, match='bad --remap rule'):
            plan.parse_remaps([rule])
    with pytest.raises(BagError, match='no Python module no_such_pkg.msg'):
        plan.message_class('no_such_pkg/msg/Thing')


def test_names_and_type_hashes():
    assert plan.name_listing(['a', 'b']) == 'a, b'
    assert plan.name_listing(list('abcdef')) == 'a, b, c, d and 2 more'

    class Hash:
        version, value = 1, bytes([0xab] * 2)

    assert plan.type_hash_string(Hash()) == 'RIHS01_abab'
    Hash.value = bytes(2)
    assert plan.type_hash_string(Hash()) == ''
    assert plan.type_hash_string(object()) == ''


def test_console_writes_lines_to_a_pipe_and_warnings_to_the_fallback():
    stream = io.StringIO()
    out = console.Console('play', stream)
    out.say('hello')
    out.warn('careful')
    out.status('1 of 2')
    out.status('1 of 2')  # the same status is not repeated
    out.status('2 of 2', changed=False)  # not a terminal: only changes are shown
    assert stream.getvalue() == 'bag play: hello\nbag play: warning: careful\nbag play: 1 of 2\n'
    fallback = []
    console.Console('record', None, fallback.append).warn('to the logger')
    assert fallback == ['to the logger']


def test_info_text_lists_every_topic_with_its_rate():
    joints = TopicSummary('/joint_states', 'sensor_msgs/msg/JointState', count=5,
                          first_ns=10 * S, last_ns=12 * S)
    text = console.format_info(_summary(joints, POSE))
    assert 'Bag size:          2.0 KiB' in text
    assert 'Duration:          4.000000000s' in text
    assert 'Messages:          7' in text
    assert ('Topic: /joint_states | Type: sensor_msgs/msg/JointState    | Count: 5 | '
            'Frequency: 2.00 Hz | Serialization Format: cdr') in text
    assert 'Count: 2 | Frequency: - |' in text
    assert console.format_info(_summary()).count('(no topics)') == 1
