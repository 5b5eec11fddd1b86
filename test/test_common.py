"""arm2r.ros.common without DDS: the answer tag parser."""

from __future__ import annotations

from std_msgs.msg import MultiArrayDimension

from arm2r.ros.common import ANSWER_LABEL, answer_tag


def _dims(label: str) -> list[MultiArrayDimension]:
    return [MultiArrayDimension(label=label, size=2, stride=2)]


def test_a_valid_source_does_not_make_the_next_one_valid():
    # answer_tag skips the character check for the last source it found valid: a different
    # source after it is checked again.
    assert answer_tag(_dims(ANSWER_LABEL + '42@/c#1')) == (42, '/c#1')
    assert answer_tag(_dims(ANSWER_LABEL + '43@/c#1')) == (43, '/c#1')
    for bad in ('/c#1 ', '/c 1', '', 'x' * 121, '/c#1\n'):
        reason = answer_tag(_dims(ANSWER_LABEL + '44@' + bad))
        assert isinstance(reason, str) and reason.startswith('malformed answer tag'), bad
    assert answer_tag(_dims(ANSWER_LABEL + '45@/c#1')) == (45, '/c#1')
    assert answer_tag(_dims(ANSWER_LABEL + '46')) == (46, '')
