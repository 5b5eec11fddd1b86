"""arm2r.ros.common without DDS: the answer tag parser, the rejection counter."""

from __future__ import annotations

import types

from arm2r.ros.common import ANSWER_LABEL, answer_tag


def test_a_valid_source_does_not_make_the_next_one_valid():
    # answer_tag skips the character check for the last source it found valid: a different
    # source after it is checked again.
    assert answer_tag(ANSWER_LABEL + '42@/c#1') == (42, '/c#1')
    assert answer_tag(ANSWER_LABEL + '43@/c#1') == (43, '/c#1')
    for bad in ('/c#1 ', '/c 1', '', 'x' * 121, '/c#1\n'):
        reason = answer_tag(ANSWER_LABEL + '44@' + bad)
        assert isinstance(reason, str) and reason.startswith('malformed answer tag'), bad
    assert answer_tag(ANSWER_LABEL + '45@/c#1') == (45, '/c#1')
    assert answer_tag(ANSWER_LABEL + '46') == (46, '')


class _Logger:
    def __init__(self) -> None:
        self.warnings: list[str] = []

    def warning(self, text: str, **kwargs: object) -> None:
        assert not kwargs, 'throttled by NodeDiagnostics, not by rclpy (it inspects frames)'
        self.warnings.append(text)


class _Node:
    """What NodeDiagnostics asks of a node, without DDS."""

    def __init__(self) -> None:
        self.logger = _Logger()

    def create_publisher(self, *args: object, **kwargs: object) -> object:
        return None

    def create_timer(self, period: float, *args: object, **kwargs: object) -> object:
        return types.SimpleNamespace(timer_period_ns=round(period * 1e9))

    def get_logger(self) -> _Logger:
        return self.logger


def test_a_flood_of_rejections_is_counted_whole_and_logged_once_a_period():
    import arm2r.ros.common as common

    now = [100.0]
    node = _Node()
    diagnostics = common.NodeDiagnostics(node)
    diagnostics.log = common.ThrottledLogger(node.logger, clock=lambda: now[0])
    for k in range(1000):
        diagnostics.reject('cmd', f'wrong length: expected 2, got {k}')
    assert diagnostics.rejected_total == 1000
    assert len(node.logger.warnings) == 1
    assert 'got 0' in node.logger.warnings[0]
    now[0] += common.REJECT_LOG_PERIOD_S - 1e-3
    diagnostics.reject('cmd', 'wrong length: expected 2, got 5')
    assert len(node.logger.warnings) == 1
    now[0] += 2e-3
    diagnostics.reject('cmd', 'wrong length: expected 2, got 6')
    assert len(node.logger.warnings) == 2
    assert node.logger.warnings[1].endswith('(rejected so far: 1002)')


def test_the_throttled_logger_takes_every_severity_and_throttles_per_call_site():
    import rclpy.logging

    import arm2r.ros.common as common

    now = [5.0]
    log = common.ThrottledLogger(rclpy.logging.get_logger('arm2r_test_throttle'),
                                 clock=lambda: now[0])
    # rclpy refuses a second severity from one calling line: each severity is its own line.
    assert log.info('a', throttle_duration_sec=1.0) is True
    assert log.warning('b', throttle_duration_sec=1.0) is True
    assert log.error('c') is True and log.debug('d') is not None
    # Two call sites throttle apart; the same site is quiet for the period.
    def site_x() -> bool:
        return log.info('x', throttle_duration_sec=1.0)

    assert [site_x(), site_x(), site_x()] == [True, False, False]
    assert log.info('y', throttle_duration_sec=1.0) is True
    now[0] += 0.999
    assert site_x() is False
    now[0] += 0.001
    assert [site_x(), site_x()] == [True, False]


class _CountingLabel(str):
    """A label that counts the parser's first look at it."""

    looks = 0

    def startswith(self, *args: object) -> bool:
        type(self).looks += 1
        return super().startswith(*args)


def test_the_expected_answer_is_its_tag_without_parsing_and_the_same_as_parsed():
    from arm2r.ros.common import answer_label, expected_answer

    assert expected_answer(5, '/never#seen') is None, 'a source not yet found valid'
    assert expected_answer(5, '') is None and expected_answer(5, None) is None
    assert answer_tag(ANSWER_LABEL + '7@/c#9') == (7, '/c#9')  # now found valid
    expected = expected_answer(10**18, '/c#9')
    assert expected == (ANSWER_LABEL + '1000000000000000000@/c#9', (10**18, '/c#9'))
    label = _CountingLabel(ANSWER_LABEL + '1000000000000000000@/c#9')
    assert answer_tag(label, expected) == (10**18, '/c#9')
    assert _CountingLabel.looks == 0, 'the expected label is not parsed'
    # Any other label is parsed, with the parser's result.
    for other in (answer_label(10**18 - 1, '/c#9'), answer_label(10**18, '/c#8'),
                  answer_label(10**18), ANSWER_LABEL + '1x@/c#9', 'joints',
                  ANSWER_LABEL + '1000000000000000000@/c#9 '):
        assert answer_tag(other, expected) == answer_tag(other), other
