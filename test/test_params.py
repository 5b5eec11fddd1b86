"""Parameter specs and the rclpy binding: start-up validation, runtime rejection, no change."""

from dataclasses import dataclass

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter

from arm2r.params import ARM_PARAMETERS, ParamSpec, arm_params_from_values, check_value
from arm2r.ros.common import ParameterBinding

SPECS = (
    ParamSpec('rate', 100.0, 'loop rate', 'Hz', 1.0, 1000.0),
    ParamSpec('low', 0.0, 'lower bound', 'rad', -10.0, 10.0),
    ParamSpec('high', 1.0, 'upper bound', 'rad', -10.0, 10.0),
    ParamSpec('mode', 'a', 'mode', choices=('a', 'b')),
    ParamSpec('names', ['j1', 'j2'], 'names', length=2, read_only=True),
)


@dataclass(frozen=True)
class Toy:
    rate: float
    low: float
    high: float
    mode: str

    @classmethod
    def from_values(cls, values):
        from arm2r.params import check_values
        v = check_values(SPECS, values)
        if v['low'] >= v['high']:
            raise ValueError(f"parameter 'low' = {v['low']} must be below 'high' = {v['high']}")
        return cls(v['rate'], v['low'], v['high'], v['mode'])


def test_check_value_messages():
    with pytest.raises(ValueError, match="'rate' = 0.5 is below its minimum 1.0 Hz"):
        check_value(SPECS[0], 0.5)
    with pytest.raises(ValueError, match="'rate' must be finite"):
        check_value(SPECS[0], float('nan'))
    with pytest.raises(ValueError, match="'mode' = 'c' is not one of a, b"):
        check_value(SPECS[3], 'c')
    with pytest.raises(ValueError, match="'names' must have 2 elements"):
        check_value(SPECS[4], ['x'])
    with pytest.raises(ValueError, match="'names' has duplicate entries"):
        check_value(SPECS[4], ['x', 'x'])
    assert check_value(SPECS[0], 5) == 5.0 and isinstance(check_value(SPECS[0], 5), float)


def test_arm_params_from_values_rod_defaults_and_errors():
    p = arm_params_from_values({'l1': 2.0, 'm1': 3.0})
    assert p.r1 == 1.0 and p.I1 == pytest.approx(1.0)
    with pytest.raises(ValueError, match="parameter 'r1' must be in"):
        arm_params_from_values({'l1': 1.0, 'r1': 2.0})
    with pytest.raises(ValueError, match="parameter 'q1_min' must be <"):
        arm_params_from_values({'q1_min': 1.0, 'q1_max': 0.0})
    assert {s.name for s in ARM_PARAMETERS} >= {'l1', 'l2', 'm1', 'm2', 'gravity'}


def test_binding_accepts_valid_and_rejects_invalid_without_change(ros_context):
    node = Node('toy', context=ros_context)
    changes = []
    try:
        binding = ParameterBinding(node, SPECS, Toy.from_values, changes.append)
        assert binding.config.rate == 100.0
        ok = node.set_parameters([Parameter('rate', value=200.0)])[0]
        assert ok.successful and binding.config.rate == 200.0 and changes[-1].rate == 200.0
        # crossing limits: rejected with a reason, nothing changed (ROS value nor config)
        bad = node.set_parameters([Parameter('low', value=5.0)])[0]
        assert not bad.successful and "'low'" in bad.reason
        assert node.get_parameter('low').value == 0.0 and binding.config.low == 0.0
        # out of the declared range: rejected by rclpy's descriptor check before ours
        bad = node.set_parameters([Parameter('rate', value=1e6)])[0]
        assert not bad.successful and node.get_parameter('rate').value == 200.0
        bad = node.set_parameters([Parameter('mode', value='zzz')])[0]
        assert not bad.successful and 'not one of' in bad.reason
        bad = node.set_parameters([Parameter('rate', value='fast')])[0]
        assert not bad.successful and binding.config.rate == 200.0
        # atomic: one invalid value in a batch rejects the whole batch
        res = node.set_parameters_atomically(
            [Parameter('high', value=3.0), Parameter('low', value=4.0)])
        assert not res.successful and binding.config.high == 1.0
        bad = node.set_parameters([Parameter('names', value=['a', 'b'])])[0]
        assert not bad.successful
        assert len(changes) == 1
    finally:
        node.destroy_node()


def test_binding_start_up_error_names_the_parameter(ros_context):
    node = Node('toy_bad', context=ros_context,
                parameter_overrides=[Parameter('low', value=3.0), Parameter('high', value=2.0)])
    try:
        with pytest.raises(ValueError, match="'low' = 3.0 must be below 'high'"):
            ParameterBinding(node, SPECS, Toy.from_values)
    finally:
        node.destroy_node()


@pytest.mark.parametrize('value', [10**400, [0.0, 10**400]])
def test_integers_beyond_the_float_range_are_rejected_by_name(value):
    # (before: OverflowError from float() / math.isfinite)
    spec = ARM_PARAMETERS[0] if not isinstance(value, list) else next(
        s for s in ARM_PARAMETERS if s.name == 'gravity')
    with pytest.raises(ValueError, match=f"parameter '{spec.name}'"):
        check_value(spec, value)
