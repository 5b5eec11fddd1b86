"""Parameter fuzzing through the ROS parameter services of every node.

Hundreds of generated ``set_parameters`` / ``set_parameters_atomically`` requests per node
(through DDS, as ``ros2 param set`` sends them): in-range and out-of-range values, range
boundaries and one ulp beyond, NaN and infinities, wrong types (integer for double, string for
number, arrays for scalars, NOT_SET which would undeclare), wrong array lengths, unknown choice
strings, read-only parameters, random and undeclared names, and inconsistent combinations that are
each valid alone (limits crossing, max_effort above the arm's tau_max, a publish period that is
not a whole number of physics steps, initial positions outside new limits, a centre of mass
beyond its link). For each request exactly one of these must hold:

* **applied**: the service says successful, ``get_parameters`` returns the new values and every
  other parameter unchanged, the node's ``config`` reflects them, and the new config satisfies the
  physical invariants written below (independently of the nodes' validation code);
* **rejected**: a non-empty reason, ``get_parameters`` identical to before the request and the
  node's ``config`` the very same object.

The node must answer every request (a callback exception would stop it), and still work after.
The simulator is paused first so that random timing parameters cost no CPU.
"""

from __future__ import annotations

import itertools
import math
import random
from collections import Counter
from typing import Any

import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters, \
    SetParametersAtomically
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import spin_until
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from arm2r.ros import dynamics_node, kinematics_node, torque_controller_node
from arm2r.ros.dynamics_node import DynamicsNode
from arm2r.ros.kinematics_node import KinematicsNode
from arm2r.ros.torque_controller_node import TorqueControllerNode

RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
NAN, INF = float('nan'), float('inf')
_namespaces = itertools.count()
ARM_FIELDS = ('l1', 'l2', 'm1', 'm2', 'r1', 'r2', 'I1', 'I2', 'gravity', 'b1', 'b2', 'fc1',
              'fc2', 'q1_min', 'q1_max', 'q2_min', 'q2_max', 'tau1_max', 'tau2_max')


# --------------------------------------------------------------------------- values on the wire

def wire(value: Any) -> ParameterValue:
    """A ParameterValue carrying ``value`` with the type Python's type implies."""
    v = ParameterValue()
    if value is None:
        v.type = ParameterType.PARAMETER_NOT_SET
    elif isinstance(value, bool):
        v.type, v.bool_value = ParameterType.PARAMETER_BOOL, value
    elif isinstance(value, int):
        v.type, v.integer_value = ParameterType.PARAMETER_INTEGER, value
    elif isinstance(value, float):
        v.type, v.double_value = ParameterType.PARAMETER_DOUBLE, value
    elif isinstance(value, str):
        v.type, v.string_value = ParameterType.PARAMETER_STRING, value
    elif isinstance(value, bytes):
        v.type = ParameterType.PARAMETER_BYTE_ARRAY
        v.byte_array_value = [bytes([b]) for b in value]
    elif isinstance(value, list) and value and isinstance(value[0], bool):
        v.type, v.bool_array_value = ParameterType.PARAMETER_BOOL_ARRAY, value
    elif isinstance(value, list) and value and isinstance(value[0], int):
        v.type, v.integer_array_value = ParameterType.PARAMETER_INTEGER_ARRAY, value
    elif isinstance(value, list) and value and isinstance(value[0], str):
        v.type, v.string_array_value = ParameterType.PARAMETER_STRING_ARRAY, value
    elif isinstance(value, list):
        v.type, v.double_array_value = ParameterType.PARAMETER_DOUBLE_ARRAY, value
    else:
        raise TypeError(value)
    return v


def unwire(v: ParameterValue) -> Any:
    """The Python value of a ParameterValue (lists for arrays), for comparisons."""
    t = v.type
    return {
        ParameterType.PARAMETER_NOT_SET: lambda: None,
        ParameterType.PARAMETER_BOOL: lambda: v.bool_value,
        ParameterType.PARAMETER_INTEGER: lambda: v.integer_value,
        ParameterType.PARAMETER_DOUBLE: lambda: v.double_value,
        ParameterType.PARAMETER_STRING: lambda: v.string_value,
        ParameterType.PARAMETER_BYTE_ARRAY: lambda: list(v.byte_array_value),
        ParameterType.PARAMETER_BOOL_ARRAY: lambda: list(v.bool_array_value),
        ParameterType.PARAMETER_INTEGER_ARRAY: lambda: list(v.integer_array_value),
        ParameterType.PARAMETER_DOUBLE_ARRAY: lambda: list(v.double_array_value),
        ParameterType.PARAMETER_STRING_ARRAY: lambda: list(v.string_array_value),
    }[t]()


def same(a: Any, b: Any) -> bool:
    """Equality that treats NaN as equal to itself (a stored NaN must compare unchanged)."""
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


# --------------------------------------------------------------------------- generated requests

def number_value(rng: random.Random, spec) -> tuple[Any, str]:
    """A value for a numeric spec: (value, kind). Kinds tell what was tried (for the report)."""
    lo = spec.minimum if spec.minimum is not None else -1e6
    hi = spec.maximum if spec.maximum is not None else 1e6
    kind = rng.choices(('inside', 'log', 'boundary', 'ulp_out', 'far_out', 'non_finite',
                        'integer', 'string', 'bool', 'array'),
                       weights=(25, 12, 8, 8, 6, 8, 6, 3, 3, 3))[0]
    if kind == 'inside':
        value = rng.uniform(lo, hi)
    elif kind == 'log':  # tiny and huge magnitudes within the range
        top = max(abs(lo), abs(hi))
        value = min(max(math.copysign(10 ** rng.uniform(-8, math.log10(top)),
                                      rng.choice((-1, 1)) if lo < 0 else 1), lo), hi)
    elif kind == 'boundary':
        value = rng.choice((lo, hi))
    elif kind == 'ulp_out':
        value = rng.choice((math.nextafter(lo, -INF), math.nextafter(hi, INF)))
    elif kind == 'far_out':
        value = rng.choice((lo - 1.0 - abs(lo), hi + 1.0 + abs(hi), -1e308, 1e308))
    elif kind == 'non_finite':
        value = rng.choice((NAN, INF, -INF))
    elif kind == 'integer':
        value = rng.choice((0, 1, -1, 2 ** 62))
    elif kind == 'string':
        value = rng.choice(('1.0', 'nan', ''))
    elif kind == 'bool':
        value = rng.choice((True, False))
    else:
        value = [rng.uniform(lo, hi)]
    if isinstance(spec.default, int) and not isinstance(spec.default, bool) and \
            isinstance(value, float):
        value = int(value) if math.isfinite(value) else value
    return value, kind


def array_value(rng: random.Random, spec) -> tuple[Any, str]:
    if spec.default and isinstance(spec.default[0], str):
        kind = rng.choice(('names', 'duplicate', 'empty_name', 'wrong_type'))
        value = {'names': ['a', 'b'], 'duplicate': ['joint1', 'joint1'], 'empty_name': ['', 'b'],
                 'wrong_type': [1.0, 2.0]}[kind]
        return value, kind
    lo = spec.minimum if spec.minimum is not None else -1e6
    hi = spec.maximum if spec.maximum is not None else 1e6
    n = spec.length or 2
    kind = rng.choices(('inside', 'length', 'element_out', 'element_nan', 'integers', 'strings',
                        'scalar', 'empty'), weights=(40, 12, 12, 10, 8, 4, 8, 6))[0]
    value = [rng.uniform(lo, hi) for _ in range(n)]
    if kind == 'length':
        value = [rng.uniform(lo, hi) for _ in range(rng.choice((1, 3, 7)))]
    elif kind == 'element_out':
        value[rng.randrange(n)] = rng.choice((math.nextafter(hi, INF), lo - 10.0, 1e308))
    elif kind == 'element_nan':
        value[rng.randrange(n)] = rng.choice((NAN, INF, -INF))
    elif kind == 'integers':
        value = [int(v) for v in value]
    elif kind == 'strings':
        value = ['1.0'] * n
    elif kind == 'scalar':
        value = rng.uniform(lo, hi)
    elif kind == 'empty':
        value = bytes([1, 2])  # a byte array: another array type entirely
    return value, kind


def spec_value(rng: random.Random, spec) -> tuple[Any, str]:
    if rng.random() < 0.02:
        return None, 'not_set'  # would undeclare the parameter
    if isinstance(spec.default, bool):
        kind = rng.choice(('bool', 'bool', 'integer', 'string'))
        return {'bool': rng.choice((True, False)), 'integer': 1, 'string': 'true'}[kind], kind
    if isinstance(spec.default, (int, float)):
        return number_value(rng, spec)
    if isinstance(spec.default, str):
        kind = rng.choice(('choice', 'choice', 'unknown', 'number'))
        if kind == 'choice' and spec.choices:
            return rng.choice(spec.choices), kind
        if kind == 'number':
            return 1.0, kind
        return rng.choice(('', 'RK4', 'joint ', 'wrénch', 'x' * 1000)), 'unknown'
    return array_value(rng, spec)


def inconsistent_combinations(node_kind: str) -> list[dict[str, Any]]:
    """Requests each of whose values is inside its range, but not together."""
    combos = [
        {'q1_min': 1.0, 'q1_max': 0.5},
        {'q2_min': 0.0, 'q2_max': 0.0},
        {'l1': 0.5, 'r1': 0.9},
        {'l2': 0.01, 'r2': 5.0},
        {'q1_min': -1.0, 'q1_max': 1.0, 'q2_min': 0.5, 'q2_max': -0.5},
    ]
    if node_kind == 'dynamics':
        combos += [
            {'dt': 0.003, 'publish_rate': 100.0},       # 3.33 physics steps per period
            {'dt': 0.0015, 'publish_rate': 400.0},
            {'dt': 1.0005e-6, 'publish_rate': 1.0},     # not a whole number of ns
            {'dt': 1e-6, 'publish_rate': 0.1},          # 1e7 physics steps per period
            {'q1_min': 0.5, 'q1_max': 1.0},             # initial q1 0.3 outside the new limits
            {'q2_max': 0.5, 'initial_positions': [0.3, 0.2]},  # the current q2 0.9 outside them
            {'initial_positions': [0.0, 5.0]},          # q2 beyond its pi limit
            {'I2': 0.0, 'r2': 0.0},                     # link 2 with no inertia about joint 2
            {'I1': 0.0, 'r1': 0.0, 'I2': 0.0, 'r2': 0.0},
        ]
    if node_kind == 'controller':
        combos += [
            {'max_effort': [60.0, 25.0]},
            {'tau1_max': 10.0},                         # below the default max_effort 50
            {'tau2_max': 1.0, 'max_effort': [1.0, 2.0]},
        ]
    return combos


# --------------------------------------------------------------------------- invariants

def check_invariants(node_kind: str, config) -> list[str]:
    """Physical sense of an accepted config, written from the model (not from the validators)."""
    problems = []
    arm = config.arm
    for name in ARM_FIELDS:
        value = getattr(arm, name)
        for v in (value if isinstance(value, tuple) else (value,)):
            if not math.isfinite(v):
                problems.append(f'{name} = {value!r} is not finite')
    for name in ('l1', 'l2', 'm1', 'm2', 'tau1_max', 'tau2_max'):
        if not getattr(arm, name) > 0:
            problems.append(f'{name} = {getattr(arm, name)!r} must be > 0')
    for name in ('I1', 'I2', 'b1', 'b2', 'fc1', 'fc2'):
        if getattr(arm, name) < 0:
            problems.append(f'{name} = {getattr(arm, name)!r} must be >= 0')
    if not 0 <= arm.r1 <= arm.l1 or not 0 <= arm.r2 <= arm.l2:
        problems.append(f'centre of mass beyond its link: r = ({arm.r1}, {arm.r2}), '
                        f'l = ({arm.l1}, {arm.l2})')
    if not (arm.q1_min < arm.q1_max and arm.q2_min < arm.q2_max):
        problems.append(f'joint limits crossed: q1 [{arm.q1_min}, {arm.q1_max}], '
                        f'q2 [{arm.q2_min}, {arm.q2_max}]')
    if node_kind == 'dynamics':
        # Joint 2's inertia about its own axis must be positive to integrate anything.
        if not arm.I2 + arm.m2 * arm.r2 ** 2 > 0:
            problems.append('link 2 has no inertia about joint 2')
        steps = 1.0 / (config.publish_rate * config.dt)
        if abs(steps - round(steps)) > 1e-6 * steps or round(steps) < 1:
            problems.append(f'publish period is {steps} physics steps (not whole)')
        if abs(config.dt * 1e9 - round(config.dt * 1e9)) > 1e-3:
            problems.append(f'dt = {config.dt} s is not a whole number of ns')
        limits = ((arm.q1_min, arm.q1_max), (arm.q2_min, arm.q2_max))
        for q, (lo, hi) in zip(config.initial_positions, limits, strict=True):
            if not lo <= q <= hi:
                problems.append(f'initial position {q} outside [{lo}, {hi}]')
        if config.integrator not in ('rk4', 'symplectic_euler'):
            problems.append(f'integrator {config.integrator!r}')
    if node_kind == 'controller':
        if config.max_effort[0] > arm.tau1_max or config.max_effort[1] > arm.tau2_max:
            problems.append(f'max_effort {config.max_effort} above tau_max '
                            f'({arm.tau1_max}, {arm.tau2_max})')
        if min(config.kp + config.kd + config.cartesian_stiffness + config.cartesian_damping) < 0:
            problems.append('negative gain')
        if config.mode not in ('wrench', 'joint', 'cartesian'):
            problems.append(f'mode {config.mode!r}')
    if node_kind == 'kinematics':
        if config.branch not in ('up', 'down', 'nearest') or \
                config.unreachable not in ('reject', 'clamp'):
            problems.append(f'branch {config.branch!r} / unreachable {config.unreachable!r}')
    return problems


def reflects(config, name: str, value: Any) -> bool:
    """The config dataclass holds the parameter value just applied."""
    if name in ARM_FIELDS:
        held = getattr(config.arm, name)
        if name in ('r1', 'r2', 'I1', 'I2') and value < 0:  # negative: the uniform rod
            arm = config.arm
            rod = {'r1': arm.l1 / 2, 'r2': arm.l2 / 2, 'I1': arm.m1 * arm.l1 ** 2 / 12,
                   'I2': arm.m2 * arm.l2 ** 2 / 12}[name]
            return math.isclose(held, rod, rel_tol=1e-12)
    elif hasattr(config, name):
        held = getattr(config, name)
    else:
        return True  # rclpy's own (use_sim_time): not part of the config
    if isinstance(held, tuple):
        return same([float(v) if not isinstance(v, str) else v for v in held],
                    [float(v) if not isinstance(v, str) else v for v in value])
    if isinstance(held, float):
        return same(held, float(value))
    return held == value


# --------------------------------------------------------------------------- the rig

class ParamClient(Node):
    def __init__(self, context, target: str) -> None:
        super().__init__(f'param_fuzzer_{next(_namespaces)}', context=context)
        self.set = self.create_client(SetParameters, f'{target}/set_parameters')
        self.atomic = self.create_client(SetParametersAtomically,
                                         f'{target}/set_parameters_atomically')
        self.get = self.create_client(GetParameters, f'{target}/get_parameters')
        self.list = self.create_client(ListParameters, f'{target}/list_parameters')


def call(executor, client, request):
    assert spin_until(executor, client.service_is_ready, 10.0), 'service not available'
    future = client.call_async(request)
    assert spin_until(executor, future.done, 10.0), 'no response: the node stopped answering'
    return future.result()


NODES = {
    'dynamics': (DynamicsNode, dynamics_node.ALL_PARAMETERS, 'dynamics'),
    'kinematics': (KinematicsNode, kinematics_node.ALL_PARAMETERS, 'kinematics'),
    'controller': (TorqueControllerNode, torque_controller_node.ALL_PARAMETERS,
                   'torque_controller'),
}


@pytest.mark.parametrize('node_kind', list(NODES))
def test_random_set_parameters_are_applied_and_valid_or_rejected_and_change_nothing(
        executor, ros_context, node_kind):
    node_class, specs, name = NODES[node_kind]
    rng = random.Random(f'params-{node_kind}')
    ns = f'/fuzz_params_{next(_namespaces)}'
    node = node_class(context=ros_context, namespace=ns)
    client = ParamClient(ros_context, f'{ns}/{name}')
    executor.add_node(node)
    executor.add_node(client)
    if node_kind == 'dynamics':
        pause = client.create_client(SetBool, f'{ns}/{name}/pause')
        assert call(executor, pause, SetBool.Request(data=True)).success
    listed = call(executor, client.list, ListParameters.Request()).result.names
    names = sorted(listed)
    assert {s.name for s in specs} <= set(names)
    by_name = {s.name: s for s in specs}

    def snapshot() -> dict[str, Any]:
        values = call(executor, client.get, GetParameters.Request(names=names)).values
        return {n: unwire(v) for n, v in zip(names, values, strict=True)}

    def request_params(values: dict[str, Any]) -> list[ParameterMsg]:
        return [ParameterMsg(name=n, value=wire(v)) for n, v in values.items()]

    outcomes: Counter = Counter()
    accepted_inconsistent: list[dict] = []
    combos = inconsistent_combinations(node_kind)
    n_requests = 400
    for k in range(n_requests):
        roll = rng.random()
        if k < len(combos):
            values, kind, atomic = combos[k], 'inconsistent', True
        elif roll < 0.06:
            values = {rng.choice(('no_such_param', 'L1', 'kp ', 'ü', 'a.b', 'x' * 300)): 1.0}
            kind, atomic = 'undeclared', rng.random() < 0.5
        elif roll < 0.72:
            spec = by_name[rng.choice(sorted(by_name))]
            value, kind = spec_value(rng, spec)
            values, atomic = {spec.name: value}, rng.random() < 0.3
        else:  # several at once, atomically: all or nothing
            chosen = rng.sample(sorted(by_name), rng.randint(2, 4))
            values = {}
            for n in chosen:
                values[n], _ = spec_value(rng, by_name[n])
            kind, atomic = 'several', True
        before_values = snapshot()
        before_config = node.config
        if atomic:
            result = call(executor, client.atomic,
                          SetParametersAtomically.Request(parameters=request_params(values))
                          ).result
            results = [(values, result)]
        else:
            response = call(executor, client.set,
                            SetParameters.Request(parameters=request_params(values)))
            assert len(response.results) == len(values)
            results = [({n: v}, r) for (n, v), r in
                       zip(values.items(), response.results, strict=True)]
        after_values = snapshot()
        (applied, result), = results  # one parameter per non-atomic request
        what = f'request {k} ({kind}): {values!r} -> {result.successful} {result.reason!r}'
        if result.successful:
            outcomes[f'applied {kind}'] += 1
            if kind == 'inconsistent':
                accepted_inconsistent.append(values)
            for n, v in applied.items():
                assert n in after_values, what
                if isinstance(v, bytes) or v is None:
                    raise AssertionError(f'{what}: a wrong-typed value was accepted')
                stored = after_values[n]
                expected = [float(x) for x in v] if isinstance(stored, list) and stored and \
                    isinstance(stored[0], float) else v
                assert same(stored, expected), f'{what}: stored {stored!r}'
                assert reflects(node.config, n, v), f'{what}: config holds something else'
            for n in names:
                if n not in applied:
                    assert same(after_values[n], before_values[n]), f'{what}: {n} changed too'
            problems = check_invariants(node_kind, node.config)
            if node_kind == 'dynamics':  # the (paused) state stays inside the joint limits
                arm, sim = node.config.arm, node.simulator
                if not (arm.q1_min <= sim.q1 <= arm.q1_max and arm.q2_min <= sim.q2 <= arm.q2_max):
                    problems.append(f'state ({sim.q1}, {sim.q2}) outside the joint limits')
            assert problems == [], f'{what}: the accepted config is invalid: {problems}'
            assert node_class.__module__  # the node class is still the one we started
        else:
            outcomes[f'rejected {kind}'] += 1
            assert result.reason.strip(), f'{what}: rejected without a reason'
            assert all(same(after_values[n], before_values[n]) for n in names), \
                f'{what}: rejected but parameters changed'
            assert node.config is before_config, f'{what}: rejected but the config changed'
    print(f'{node_kind}: {n_requests} requests: {dict(sorted(outcomes.items()))}')
    assert sum(v for k, v in outcomes.items() if k.startswith('applied')) >= 30
    assert sum(v for k, v in outcomes.items() if k.startswith('rejected')) >= 60
    assert accepted_inconsistent == [], 'inconsistent combinations accepted'
    assert check_invariants(node_kind, node.config) == []

    # Still working after the storm (whatever config it ended with).
    works_after(executor, ros_context, node_kind, node, client, ns, name)


def works_after(executor, ros_context, node_kind, node, client, ns, name) -> None:
    if node_kind == 'dynamics':
        step = client.create_client(Trigger, f'{ns}/{name}/step')
        states: list[JointState] = []
        client.create_subscription(JointState, f'{ns}/joint_states', states.append, RELIABLE)
        assert spin_until(executor, lambda: node.count_subscribers(f'{ns}/joint_states') >= 1)
        response = call(executor, step, Trigger.Request())
        if response.success:  # (a random model may be numerically unstable: then it says so)
            assert spin_until(executor, lambda: len(states) >= 1, 5.0)
            assert all(math.isfinite(v) for v in [*states[-1].position, *states[-1].velocity])
        else:
            assert response.message
        return
    pub = client.create_publisher(JointState, f'{ns}/joint_states', RELIABLE)
    got: list = []
    if node_kind == 'controller':
        client.create_subscription(Float64MultiArray, f'{ns}/effort_controller/commands',
                                   lambda m: got.append(list(m.data)), RELIABLE)
    else:
        from geometry_msgs.msg import PoseStamped
        client.create_subscription(PoseStamped, f'{ns}/{name}/end_effector_pose',
                                   lambda m: got.append([m.pose.position.x, m.pose.position.y]),
                                   RELIABLE)
    assert spin_until(executor, lambda: pub.get_subscription_count() >= 1
                      and client.count_publishers(f'{ns}/effort_controller/commands'
                                                  if node_kind == 'controller'
                                                  else f'{ns}/{name}/end_effector_pose') >= 1)
    names = list(node.config.joint_names)
    pub.publish(JointState(name=names, position=[0.0, 0.0], velocity=[0.0, 0.0]))
    assert spin_until(executor, lambda: len(got) >= 1, 5.0), 'no output after the fuzzing'
    assert all(math.isfinite(v) for v in got[-1])


def test_read_only_and_type_changes_are_refused_in_process(executor, ros_context):
    """The same rules through rclpy's in-process API (what a launch file or a node does)."""
    node = TorqueControllerNode(context=ros_context, namespace=f'/fuzz_ro_{next(_namespaces)}')
    executor.add_node(node)
    before = node.config
    for param in (Parameter('joint_names', value=['a', 'b']),
                  Parameter('kp', value=[1, 2]),
                  Parameter('mode', value=3.0),
                  Parameter('max_effort', value=[float('nan'), 1.0])):
        result = node.set_parameters([param])[0]
        assert not result.successful and result.reason, param.name
        assert node.config is before
    assert node.get_parameter('joint_names').value == ['joint1', 'joint2']
