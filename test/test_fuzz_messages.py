"""Message fuzzing through DDS: every subscription of every node, thousands of generated inputs.

Each storm drives two nodes of the same class, in two namespaces: the *stormed* node A gets
every generated message (NaN, +-inf, huge and subnormal numbers, wrong lengths, empty arrays,
wrong or duplicate joint names, wrong frames, non-zero unused wrench components, stamps from the
past and the future, bursts), its *twin* B gets only the ones that must be accepted, in the same
order relative to each other. Then:

* the nodes stay up (a callback exception would surface from ``spin_once`` and fail the test);
* every message A and B publish is finite (a monitor subscribes to all their outputs and checks
  every float of every message);
* every input that must be rejected is counted: the oracle below (the contract of
  docs/NODES.md, written here independently of the nodes' code) says which messages must be
  rejected, and the count must equal ``NodeDiagnostics.rejected_total`` per topic and the
  ``rejected_inputs`` the node reports on /diagnostics;
* nothing was corrupted: A's outputs equal B's, message for message, during the whole storm,
  and after the storm a valid input gives the same result on A as on a FRESH node.

Delivery is exact, not best effort: messages go out in batches smaller than the subscription's
history depth, and each batch is waited for (every accepted message is observable: a command,
a joint state, a pose, an IK answer or a pending target; a batch of target messages ends with a
sentinel that must be rejected) before the next, so the counts are compared exactly. One test
at the end bursts far beyond the depth of the joint_states queue, where DDS may drop messages:
there only "up, finite, counted at most once" is checked.

Oracle decisions that the contract leaves to each node (from the modules' docstrings):
JointState ``header.frame_id`` is not checked by any node; a JointState stamped before the
previous one is accepted (a simulator restart); ``effort`` is ignored by the controller but
validated by the kinematics node (empty or one finite value per joint); a PoseStamped target of
the controller ignores z and the orientation, the kinematics node's ik_request requires them
finite; the kinematics node accepts non-zero unused wrench components (display only), the
controller rejects them; stamps are ``sec * 1e9 + nanosec`` (a non-normalised nanosec is
accepted as that sum).
"""

from __future__ import annotations

import array
import bisect
import itertools
import math
import random
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import spin_until
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from arm2r.ros.dynamics_node import DynamicsNode
from arm2r.ros.kinematics_node import KinematicsNode
from arm2r.ros.torque_controller_node import TorqueControllerNode

S = 1_000_000_000
MS = 1_000_000
JOINTS = ('joint1', 'joint2')
DEEP = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
#: History depth of the nodes' depth-10 subscriptions minus one: a batch never overflows it.
SMALL_BATCH = 9
TARGET_TIMEOUT_NS = S // 2        # the default target_timeout of both nodes
MAX_LEAD_NS = 3600 * S            # max_target_lead (kinematics' default; set on controllers)
MAX_PENDING = 1000                # NODES.md: pending queue bound
Q_LIMITS = ((-2 * math.pi, 2 * math.pi), (-math.pi, math.pi))  # the default joint limits
WAIT_S = 10.0
_namespaces = itertools.count()

NAN, INF = float('nan'), float('inf')
NON_FINITE = (NAN, INF, -INF)
ODD_FINITE = (0.0, -0.0, 5e-324, -5e-324, 1e-310, 2.2250738585072014e-308, 1e-300, 1e300,
              -1e300, 1.7976931348623157e308, -1.7976931348623157e308)
# (No embedded NUL: a C string ends there, so 'base_link\x00x' arrives as 'base_link'.)
BAD_FRAMES = ('world', 'map', 'Base_link', 'base_link ', '/base_link', 'bäse_link', 'x' * 5000)
BAD_NAME_SETS = (
    [], ['joint1'], ['joint2'], ['joint1', 'joint1'], ['joint2', 'joint2'], ['joint1', 'jointX'],
    ['', 'joint2'], ['joint1', 'joint2', 'joint3'], ['joint1', 'joint2', 'joint1'],
    ['JOINT1', 'joint2'], ['joint1 ', 'joint2'], ['ü' * 3000, 'joint2'],
)


# --------------------------------------------------------------------------- value generators

#: Joint positions in the storms: q1 + q2 never overflows here, since that crashes the nodes
#: (BUG-1 in /work/notes/BUGS.md), which test_overflowing_joint_angles_do_not_crash_the_nodes
#: checks on its own; the storms go on testing everything else.
ODD_POSITIONS = tuple(v for v in ODD_FINITE if abs(v) < 1e308)


def finite(rng: random.Random, scale: float = 1.0, odd: Sequence[float] = ODD_FINITE) -> float:
    """A finite float: mostly moderate, sometimes subnormal, signed zero, huge or the maximum."""
    if rng.random() < 0.15:
        return rng.choice(odd)
    return rng.uniform(-scale, scale)


def non_finite(rng: random.Random) -> float:
    return rng.choice(NON_FINITE)


def stamp_of(ns: int) -> Time:
    sec, nanosec = divmod(ns, S)
    return Time(sec=sec, nanosec=nanosec)


def stamp_ns(t: Time) -> int:
    return t.sec * S + t.nanosec


def target_stamp(rng: random.Random, now_ns: int) -> Time:
    """A target stamp relative to the receiver's now: zero, past, stale, future, boundaries."""
    kind = rng.choices(
        ('zero', 'recent', 'edge_ok', 'edge_stale', 'stale', 'soon', 'later', 'lead_ok',
         'lead_over', 'far', 'negative', 'unnormalised'),
        weights=(30, 10, 3, 3, 8, 12, 8, 2, 2, 3, 3, 2))[0]
    ns = {
        'zero': 0,
        'recent': now_ns - rng.randint(0, TARGET_TIMEOUT_NS - 1),
        'edge_ok': now_ns - TARGET_TIMEOUT_NS,
        'edge_stale': now_ns - TARGET_TIMEOUT_NS - 1,
        'stale': now_ns - rng.randint(TARGET_TIMEOUT_NS + 1, 100 * S),
        'soon': now_ns + rng.randint(1, 50 * MS),
        'later': now_ns + rng.randint(S, MAX_LEAD_NS),
        'lead_ok': now_ns + MAX_LEAD_NS,
        'lead_over': now_ns + MAX_LEAD_NS + 1,
        'far': rng.randint(now_ns + MAX_LEAD_NS + 1, (2 ** 31 - 1) * S),
    }.get(kind)
    if kind == 'negative':
        return Time(sec=-rng.randint(1, 2 ** 31), nanosec=rng.randint(0, S - 1))
    if kind == 'unnormalised':  # nanosec >= 1e9: taken as sec * 1e9 + nanosec
        total = max(now_ns + rng.randint(-TARGET_TIMEOUT_NS // 2, 20 * MS), 0)
        sec = max(total // S - 1, 0)
        return Time(sec=sec, nanosec=total - sec * S)
    if ns < 0:
        return Time(sec=-1, nanosec=0)  # a past stamp before time zero is negative
    return stamp_of(ns)


# --------------------------------------------------------------------------- the oracle

class ScheduleOracle:
    """The pending-target rules of NODES.md, written here independently of arm2r.schedule."""

    def __init__(self, timeout_ns: int = TARGET_TIMEOUT_NS, lead_ns: int = MAX_LEAD_NS) -> None:
        self.timeout_ns = timeout_ns
        self.lead_ns = lead_ns
        self.stamped: list[int] = []
        self.immediate = 0

    def __len__(self) -> int:
        return len(self.stamped) + self.immediate

    def offer(self, ns: int, now_ns: int) -> bool:
        """True if a target stamped ``ns`` must be accepted (and is now pending)."""
        if ns < 0 or (ns != 0 and (ns < now_ns - self.timeout_ns or ns > now_ns + self.lead_ns)):
            return False
        if len(self) >= MAX_PENDING:
            return False
        if ns == 0:
            self.immediate += 1
        else:
            bisect.insort(self.stamped, ns)
        return True

    def joint_state(self, ns: int, previous_ns: int | None) -> None:
        """A valid joint state stamped ``ns``: a jump back drops all, then the due ones leave."""
        if previous_ns is not None and ns < previous_ns:
            self.stamped.clear()
        self.immediate = 0
        del self.stamped[:bisect.bisect_right(self.stamped, ns)]


def unsigned(commands) -> list[tuple[list[str], list[float]]]:
    """Commands without the source after '@' in their answer tags (one per controller)."""
    return [([d.label.partition('@')[0] for d in c.layout.dim], list(c.data)) for c in commands]


def names_ok(names: Sequence[str]) -> bool:
    return len(names) == 2 and sorted(names) == sorted(JOINTS)


def all_finite(values) -> bool:
    return all(math.isfinite(v) for v in values)


# --------------------------------------------------------------------------- generated inputs

@dataclass
class Generated:
    msg: object
    reject: bool
    kind: str


def gen_joint_state(rng: random.Random, stamp: Time, for_controller: bool) -> Generated:
    """A JointState, valid or not by the receiving node's rules (see the module docstring)."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.header.frame_id = rng.choice(('', 'base_link', 'world', 'x' * 300))
    fault = rng.choices(('none', 'names', 'positions', 'velocities', 'efforts', 'nan_q',
                         'nan_qd', 'nan_effort'), weights=(45, 12, 8, 8, 6, 8, 8, 5))[0]
    names = list(JOINTS)
    rng.shuffle(names)
    if fault == 'names':
        names = list(rng.choice(BAD_NAME_SETS))
    n = len(names)
    q = [finite(rng, 3.0, ODD_POSITIONS) for _ in range(n)]
    qd = [finite(rng, 5.0) for _ in range(n)]
    effort = rng.choice(([], [finite(rng, 50.0) for _ in range(n)]))
    if fault == 'positions':
        q = [finite(rng) for _ in range(rng.choice([k for k in range(5) if k != n]))]
    elif fault == 'velocities':
        choices = [k for k in range(5) if k != n and (for_controller or k != 0)]
        qd = [finite(rng) for _ in range(rng.choice(choices))]
    elif fault == 'efforts':
        effort = [finite(rng) for _ in range(rng.choice([k for k in (1, 3, 4) if k != n]))]
    elif fault == 'nan_q' and q:
        q[rng.randrange(len(q))] = non_finite(rng)
    elif fault == 'nan_qd' and qd:
        qd[rng.randrange(len(qd))] = non_finite(rng)
    elif fault == 'nan_effort':
        effort = [finite(rng) for _ in range(n)]
        if effort:
            effort[rng.randrange(n)] = non_finite(rng)
    if not for_controller and rng.random() < 0.2 and fault != 'velocities':
        qd = []  # the kinematics node accepts a state without velocities (no twist)
    msg.name, msg.position, msg.velocity, msg.effort = names, q, qd, effort
    ok = names_ok(names) and len(q) == 2 and all_finite(q)
    if for_controller:
        ok = ok and len(qd) == 2 and all_finite(qd)
    else:
        ok = ok and len(qd) in (0, 2) and all_finite(qd) and len(effort) in (0, 2) \
            and all_finite(effort)
    return Generated(msg, not ok, fault)


def gen_wrench(rng: random.Random, now_ns: int, strict_unused: bool) -> tuple[Generated, int]:
    msg = WrenchStamped()
    msg.header.stamp = target_stamp(rng, now_ns)
    fault = rng.choices(('none', 'frame', 'nan_force', 'unused', 'nan_unused'),
                        weights=(55, 10, 12, 15, 8))[0]
    msg.header.frame_id = rng.choice(BAD_FRAMES) if fault == 'frame' else \
        rng.choice(('', 'base_link'))
    f, t = msg.wrench.force, msg.wrench.torque
    f.x, f.y = finite(rng, 30.0), finite(rng, 30.0)
    f.z = t.x = t.y = t.z = rng.choice((0.0, -0.0))
    if fault == 'nan_force':
        setattr(f, rng.choice('xy'), non_finite(rng))
    elif fault in ('unused', 'nan_unused'):
        part, axis = rng.choice((('force', 'z'), ('torque', 'x'), ('torque', 'y'),
                                 ('torque', 'z')))
        value = non_finite(rng) if fault == 'nan_unused' else \
            rng.choice((1.0, -1e-300, 5e-324, 1e300, rng.uniform(-10, 10) or 1.0))
        setattr(getattr(msg.wrench, part), axis, value)
    ok = msg.header.frame_id in ('', 'base_link') and math.isfinite(f.x) and math.isfinite(f.y)
    if strict_unused:
        ok = ok and f.z == 0.0 and t.x == 0.0 and t.y == 0.0 and t.z == 0.0
    else:
        ok = ok and all_finite((f.z, t.x, t.y, t.z))
    return Generated(msg, not ok, fault), stamp_ns(msg.header.stamp)


def gen_pose(rng: random.Random, now_ns: int, strict_all: bool) -> tuple[Generated, int]:
    """A PoseStamped; ``strict_all``: every number must be finite (ik_request), else x, y only."""
    msg = PoseStamped()
    msg.header.stamp = target_stamp(rng, now_ns)
    fault = rng.choices(('none', 'frame', 'nan_xy', 'nan_z', 'nan_orientation', 'huge'),
                        weights=(55, 10, 12, 6, 6, 8))[0]
    msg.header.frame_id = rng.choice(BAD_FRAMES) if fault == 'frame' else \
        rng.choice(('', 'base_link'))
    p, o = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z = rng.uniform(-2.2, 2.2), rng.uniform(-2.2, 2.2), finite(rng)
    o.x, o.y, o.z, o.w = finite(rng), finite(rng), finite(rng), finite(rng)
    if fault == 'nan_xy':
        setattr(p, rng.choice('xy'), non_finite(rng))
    elif fault == 'nan_z':
        p.z = non_finite(rng)
    elif fault == 'nan_orientation':
        setattr(o, rng.choice('xyzw'), non_finite(rng))
    elif fault == 'huge':
        setattr(p, rng.choice('xy'), rng.choice(ODD_FINITE))
    ok = msg.header.frame_id in ('', 'base_link') and math.isfinite(p.x) and math.isfinite(p.y)
    if strict_all:
        ok = ok and all_finite((p.z, o.x, o.y, o.z, o.w))
    return Generated(msg, not ok, fault), stamp_ns(msg.header.stamp)


def gen_joint_target(rng: random.Random, now_ns: int) -> tuple[Generated | None, int]:
    """A controller joint target; reject=None (in Generated.kind 'empty') means ignored."""
    msg = JointState()
    msg.header.stamp = target_stamp(rng, now_ns)
    fault = rng.choices(('none', 'empty', 'names', 'length', 'nan', 'limits'),
                        weights=(50, 8, 12, 8, 10, 12))[0]
    names = list(JOINTS)
    rng.shuffle(names)
    q = {n: rng.uniform(lo, hi) for n, (lo, hi) in zip(JOINTS, Q_LIMITS, strict=True)}
    if rng.random() < 0.1:  # exactly on a limit: inside
        joint = rng.randrange(2)
        q[JOINTS[joint]] = Q_LIMITS[joint][rng.randrange(2)]
    positions = [q[n] for n in names]
    if fault == 'names':
        names = list(rng.choice(BAD_NAME_SETS))
        positions = [rng.uniform(-1, 1) for _ in names] or [0.0]
    elif fault == 'length':
        positions = [0.1] * rng.choice((1, 3, 4))
    elif fault == 'nan':
        positions[rng.randrange(2)] = non_finite(rng)
    elif fault == 'limits':
        joint = rng.randrange(2)
        lo, hi = Q_LIMITS[JOINTS.index(names[joint])]
        positions[joint] = rng.choice((hi + rng.uniform(1e-9, 10.0), lo - rng.uniform(1e-9, 10.0),
                                       math.nextafter(hi, INF), 1e300, -1e300))
    elif fault == 'empty':
        positions = []
    msg.name, msg.position = names, positions
    msg.velocity = rng.choice(([], [NAN, INF], [1.0] * 5))  # ignored by the controller
    if not positions:
        return Generated(msg, False, 'empty'), stamp_ns(msg.header.stamp)
    ok = names_ok(names) and len(positions) == 2 and all_finite(positions)
    if ok:
        value = dict(zip(names, positions, strict=True))
        ok = all(lo <= value[n] <= hi for n, (lo, hi) in zip(JOINTS, Q_LIMITS, strict=True))
    return Generated(msg, not ok, fault), stamp_ns(msg.header.stamp)


# --------------------------------------------------------------------------- observation

def float_fields(msg, path: str = ''):
    """Every float of a ROS message, recursively: (path, value)."""
    for name in msg.get_fields_and_field_types():
        value = getattr(msg, name)
        where = f'{path}.{name}' if path else name
        if hasattr(value, 'get_fields_and_field_types'):
            yield from float_fields(value, where)
        elif isinstance(value, float):
            yield where, value
        elif isinstance(value, (list, tuple, array.array, np.ndarray)):
            for i, item in enumerate(value):
                if hasattr(item, 'get_fields_and_field_types'):
                    yield from float_fields(item, f'{where}[{i}]')
                elif isinstance(item, (float, np.floating)):
                    yield f'{where}[{i}]', float(item)


class Monitor(Node):
    """Subscribes to every output of the nodes under test and checks every float of each."""

    def __init__(self, context, outputs: Sequence[tuple[type, str]]) -> None:
        super().__init__(f'fuzz_monitor_{next(_namespaces)}', context=context)
        self.received: dict[str, list] = {topic: [] for _, topic in outputs}
        self.non_finite: list[tuple[str, list[str]]] = []
        self.floats_checked = 0
        for msg_type, topic in outputs:
            self.create_subscription(msg_type, topic, self._receiver(topic), DEEP)
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 100)

    def _receiver(self, topic: str) -> Callable:
        def receive(msg) -> None:
            bad = []
            for where, value in float_fields(msg):
                self.floats_checked += 1
                if not math.isfinite(value):
                    bad.append(f'{where} = {value!r}')
            if bad:
                self.non_finite.append((topic, bad))
            self.received[topic].append(msg)
        return receive

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.diagnostics[status.name] = {kv.key: kv.value for kv in status.values}

    def count(self, topic: str) -> int:
        return len(self.received[topic])


def rejected_on(node, topic: str) -> int:
    """Rejections a node counted for one input topic (NodeDiagnostics keys 'topic: reason')."""
    return sum(n for key, n in node.diagnostics.rejections.items()
               if key.startswith(f'{topic}: '))


def brief(node) -> str:
    """A node's rejection counts, reasons cut short (for assertion messages)."""
    items = list(node.diagnostics.rejections.items())
    text = '; '.join(f'{key[:90]}: {n}' for key, n in items[:12])
    return f'{node.diagnostics.rejected_total} rejected under {len(items)} reasons: {text}'



def wait(executor, predicate: Callable[[], bool], what: Callable[[], str]) -> None:
    assert spin_until(executor, predicate, WAIT_S), what()


def assert_diagnostics_report(executor, monitor: Monitor, node, expected: int) -> None:
    """/diagnostics (1 Hz wall) reports the same rejected_inputs as counted."""
    name = node.get_fully_qualified_name()
    wait(executor, lambda: monitor.diagnostics.get(name, {}).get('rejected_inputs')
         == str(expected),
         lambda: f'{name}: /diagnostics says {monitor.diagnostics.get(name)}, '
                 f'expected rejected_inputs {expected}')


def wait_matched(executor, publishers, monitor_topics_ready: Callable[[], bool]) -> None:
    wait(executor, lambda: all(p.get_subscription_count() >= 1 for p in publishers)
         and monitor_topics_ready(), lambda: 'discovery did not match every endpoint')


@dataclass
class Tally:
    """What was sent to one topic of the stormed node, by verdict and kind."""

    sent: int = 0
    rejected: int = 0
    kinds: Counter = field(default_factory=Counter)

    def add(self, g: Generated) -> None:
        self.sent += 1
        self.rejected += int(g.reject)
        self.kinds[('reject ' if g.reject else 'accept ') + g.kind] += 1


def summary(title: str, tallies: dict[str, Tally], monitor: Monitor) -> str:
    lines = [f'{title}: floats checked {monitor.floats_checked}']
    for topic, t in tallies.items():
        lines.append(f'  {topic}: sent {t.sent}, must reject {t.rejected}: {dict(t.kinds)}')
    return '\n'.join(lines)


# --------------------------------------------------------------------------- the controller

def test_controller_storm_counts_rejections_and_leaves_no_trace(executor, ros_context):
    rng = random.Random(20240611)
    ns_a, ns_b, ns_c = (f'/fuzz_tc_{k}_{next(_namespaces)}' for k in 'abc')
    # The oracle's lead (the controller's default is 10 s; the stamps here span an hour).
    sim = [Parameter('use_sim_time', value=True),
           Parameter('max_target_lead', value=MAX_LEAD_NS / S)]
    a = TorqueControllerNode(context=ros_context, namespace=ns_a, parameter_overrides=sim)
    b = TorqueControllerNode(context=ros_context, namespace=ns_b, parameter_overrides=sim)
    outputs = [(Float64MultiArray, f'{ns}/effort_controller/commands') for ns in (ns_a, ns_b)]
    monitor = Monitor(ros_context, outputs)
    peer = Node('fuzz_peer', context=ros_context)
    topics = {'js': 'joint_states', 'wrench': 'torque_controller/target_wrench',
              'joints': 'torque_controller/target_joints',
              'pose': 'torque_controller/target_pose'}
    types = {'js': JointState, 'wrench': WrenchStamped, 'joints': JointState,
             'pose': PoseStamped}
    pubs = {(ns, k): peer.create_publisher(types[k], f'{ns}/{t}', DEEP)
            for ns in (ns_a, ns_b) for k, t in topics.items()}
    for node in (a, b, monitor, peer):
        executor.add_node(node)
    cmd_a, cmd_b = (f'{ns}/effort_controller/commands' for ns in (ns_a, ns_b))
    wait_matched(executor, pubs.values(), lambda: a.count_subscribers(cmd_a) >= 1
                 and b.count_subscribers(cmd_b) >= 1)

    node_topic = {'js': 'joint_states', 'wrench': '~/target_wrench',
                  'joints': '~/target_joints', 'pose': '~/target_pose'}
    tallies = {k: Tally() for k in topics}
    oracle = {'wrench': ScheduleOracle(), 'joint': ScheduleOracle(), 'cartesian': ScheduleOracle()}
    topic_mode = {'wrench': 'wrench', 'joints': 'joint', 'pose': 'cartesian'}
    expected_rejected = Counter()
    valid_states = 0
    now_ns: int | None = None
    t_ns = 0
    empty_targets = 0

    def states_batch(n: int) -> None:
        nonlocal now_ns, valid_states, t_ns
        done_a = len(monitor.received[cmd_a]) + a.internal_errors + rejected_on(a, 'joint_states')
        done_b = len(monitor.received[cmd_b]) + b.internal_errors
        for _ in range(n):
            step = rng.random()
            if step < 0.04:
                t_ns = max(t_ns - rng.randint(1, 20) * 10 * MS, 0)  # back in time: a restart
            elif step < 0.07:
                t_ns += rng.choice((rng.randint(1, 10) * S, 4000 * S))  # a jump ahead
            else:
                t_ns += 10 * MS
            g = gen_joint_state(rng, stamp_of(t_ns), for_controller=True)
            tallies['js'].add(g)
            pubs[(ns_a, 'js')].publish(g.msg)
            done_a += 1
            if g.reject:
                expected_rejected['js'] += 1
                continue
            pubs[(ns_b, 'js')].publish(g.msg)
            done_b += 1
            valid_states += 1
            for schedule in oracle.values():
                schedule.joint_state(t_ns, now_ns)
            now_ns = t_ns
        wait(executor, lambda: len(monitor.received[cmd_a]) + a.internal_errors
             + rejected_on(a, 'joint_states') == done_a
             and len(monitor.received[cmd_b]) + b.internal_errors == done_b,
             lambda: f'joint_states: A {len(monitor.received[cmd_a])} commands + '
                     f'{a.internal_errors} errors + {rejected_on(a, "joint_states")} rejected '
                     f'!= {done_a} sent, expected {expected_rejected["js"]} rejected; '
                     f'{brief(a)}')

    def targets_batch(n: int) -> None:
        nonlocal empty_targets
        used = set()
        for _ in range(n):
            kind = rng.choice(('wrench', 'joints', 'pose'))
            if kind == 'wrench':
                g, ns = gen_wrench(rng, now_ns, strict_unused=True)
            elif kind == 'pose':
                g, ns = gen_pose(rng, now_ns, strict_all=False)
            else:
                g, ns = gen_joint_target(rng, now_ns)
            pubs[(ns_a, kind)].publish(g.msg)
            used.add(kind)
            if g.kind == 'empty':
                tallies[kind].add(g)
                empty_targets += 1
                continue
            if not g.reject and not oracle[topic_mode[kind]].offer(ns, now_ns):
                g.reject = True  # stale / future / negative stamp or a full queue
                g.kind = 'stamp_or_queue'
            tallies[kind].add(g)
            if g.reject:
                expected_rejected[kind] += 1
            else:
                pubs[(ns_b, kind)].publish(g.msg)
        for kind in used:  # a sentinel per topic: rejected, so its count marks the batch's end
            sentinel = {'wrench': WrenchStamped(), 'pose': PoseStamped(),
                        'joints': JointState(name=['sentinel', 'joint2'], position=[0.0, 0.0])
                        }[kind]
            if kind != 'joints':
                sentinel.header.frame_id = 'sentinel'
            pubs[(ns_a, kind)].publish(sentinel)
            expected_rejected[kind] += 1
        pending = sum(len(s) for s in oracle.values())
        wait(executor, lambda: all(rejected_on(a, node_topic[k]) == expected_rejected[k]
                                   for k in used)
             and a.pending_targets == pending and b.pending_targets == pending
             and a.empty_joint_targets == empty_targets,
             lambda: f'targets: rejected A {[(k, rejected_on(a, node_topic[k])) for k in used]}'
                     f' expected {dict(expected_rejected)}; pending A {a.pending_targets} B '
                     f'{b.pending_targets} expected {pending}; empty {a.empty_joint_targets} '
                     f'expected {empty_targets}; {brief(a)}')

    states_batch(1)
    while now_ns is None:
        states_batch(1)
    for round_index in range(140):
        if round_index % 15 == 14:
            mode = rng.choice(('wrench', 'joint', 'cartesian'))
            for node in (a, b):
                assert node.set_parameters([Parameter('mode', value=mode)])[0].successful
        burst = rng.random() < 0.15
        targets_batch(rng.randint(150, 400) if burst else rng.randint(1, 25))
        states_batch(rng.randint(1, SMALL_BATCH))
        assert monitor.non_finite == [], monitor.non_finite[:5]
        # The same commands, answering the same states; each signed by its own controller.
        assert unsigned(monitor.received[cmd_a]) == unsigned(monitor.received[cmd_b]), \
            'A and B commands differ'

    print(summary('controller storm', tallies, monitor))
    for kind, topic in node_topic.items():
        assert rejected_on(a, topic) == expected_rejected[kind], (
            kind, rejected_on(a, topic), expected_rejected[kind])
    assert b.diagnostics.rejected_total == 0
    assert a.internal_errors == b.internal_errors
    assert a.states_processed == b.states_processed == valid_states
    assert_diagnostics_report(executor, monitor, a, sum(expected_rejected.values()))
    assert sum(t.sent for t in tallies.values()) >= 3000

    # A fresh controller answers a valid input exactly as the stormed one: drain A's pending
    # targets (a state far ahead makes them all due while in wrench mode, then joint mode
    # holds), then the same move on A and on the fresh C from the same joint state.
    c = TorqueControllerNode(context=ros_context, namespace=ns_c, parameter_overrides=sim)
    executor.add_node(c)
    pub_c_js = peer.create_publisher(JointState, f'{ns_c}/joint_states', DEEP)
    pub_c_joints = peer.create_publisher(JointState, f'{ns_c}/torque_controller/target_joints',
                                         DEEP)
    cmd_c = f'{ns_c}/effort_controller/commands'
    monitor.received[cmd_c] = []
    monitor.create_subscription(Float64MultiArray, cmd_c, monitor._receiver(cmd_c), DEEP)
    wait(executor, lambda: pub_c_js.get_subscription_count() >= 1
         and pub_c_joints.get_subscription_count() >= 1
         and c.count_subscribers(cmd_c) >= 1, lambda: 'C not matched')
    assert a.set_parameters([Parameter('mode', value='wrench')])[0].successful
    drain_ns = t_ns + 2 * MAX_LEAD_NS
    n_a = len(monitor.received[cmd_a])
    pubs[(ns_a, 'js')].publish(JointState(header=stamp_header(drain_ns), name=list(JOINTS),
                                          position=[0.3, 0.9], velocity=[0.0, 0.0]))
    wait(executor, lambda: len(monitor.received[cmd_a]) == n_a + 1, lambda: 'no drain command')
    assert a.pending_targets == 0
    assert a.set_parameters([Parameter('mode', value='joint')])[0].successful
    target = JointState(name=['joint2', 'joint1'], position=[-0.4, 1.1])
    trajectory = [((0.3 + 0.01 * k, 0.9 - 0.02 * k), (0.1, -0.2)) for k in range(40)]
    results = {}
    for node, js_pub, joints_pub, topic, t0 in (
            (a, pubs[(ns_a, 'js')], pubs[(ns_a, 'joints')], cmd_a, drain_ns + 10 * MS),
            (c, pub_c_js, pub_c_joints, cmd_c, 7 * S)):
        start = len(monitor.received[topic])
        for k, (q, qd) in enumerate(trajectory):
            if k == 1:
                pending = node.pending_targets
                joints_pub.publish(target)
                wait(executor, lambda n=node, p=pending: n.pending_targets == p + 1,
                     lambda: 'probe target not pending')
            js_pub.publish(JointState(header=stamp_header(t0 + k * 10 * MS), name=list(JOINTS),
                                      position=list(q), velocity=list(qd)))
            wait(executor, lambda s=start, k=k, t=topic: len(monitor.received[t]) == s + k + 1,
                 lambda: 'no probe command')
        results[topic] = np.array([m.data for m in monitor.received[topic][start:]])
    # Same law, same relative times; only the absolute time base differs (float rounding).
    np.testing.assert_allclose(results[cmd_a], results[cmd_c], rtol=1e-9, atol=1e-9)
    assert monitor.non_finite == []


def stamp_header(ns: int):
    from std_msgs.msg import Header
    return Header(stamp=stamp_of(ns))


# --------------------------------------------------------------------------- kinematics

def test_kinematics_storm_counts_rejections_and_leaves_no_trace(executor, ros_context):
    rng = random.Random(7)
    ns_a, ns_b, ns_c = (f'/fuzz_kin_{k}_{next(_namespaces)}' for k in 'abc')
    sim = [Parameter('use_sim_time', value=True)]
    a = KinematicsNode(context=ros_context, namespace=ns_a, parameter_overrides=sim)
    b = KinematicsNode(context=ros_context, namespace=ns_b, parameter_overrides=sim)
    outputs = []
    for ns in (ns_a, ns_b):
        outputs += [(PoseStamped, f'{ns}/kinematics/end_effector_pose'),
                    (TwistStamped, f'{ns}/kinematics/end_effector_twist'),
                    (JointState, f'{ns}/kinematics/ik_solution'),
                    (MarkerArray, f'{ns}/kinematics/markers')]
    monitor = Monitor(ros_context, outputs)
    peer = Node('fuzz_peer', context=ros_context)
    topics = {'js': 'joint_states', 'ik': 'kinematics/ik_request',
              'wrench': 'torque_controller/target_wrench'}
    types = {'js': JointState, 'ik': PoseStamped, 'wrench': WrenchStamped}
    pubs = {(ns, k): peer.create_publisher(types[k], f'{ns}/{t}', DEEP)
            for ns in (ns_a, ns_b) for k, t in topics.items()}
    for node in (a, b, monitor, peer):
        executor.add_node(node)
    out = {(ns, kind): f'{ns}/kinematics/{kind}' for ns in (ns_a, ns_b)
           for kind in ('end_effector_pose', 'end_effector_twist', 'ik_solution')}
    wait_matched(executor, pubs.values(), lambda: all(
        monitor.count_publishers(t) >= 1 for t in out.values()))

    node_topic = {'js': 'joint_states', 'ik': 'ik_request',
                  'wrench': 'torque_controller/target_wrench'}
    tallies = {k: Tally() for k in topics}
    expected_rejected = Counter()
    schedule = ScheduleOracle()
    now_ns: int | None = None
    t_ns = 0
    requests = {ns_a: 0, ns_b: 0}

    def answers(ns: str) -> int:
        return monitor.count(out[(ns, 'ik_solution')])

    def poses(ns: str) -> int:
        return monitor.count(out[(ns, 'end_effector_pose')])

    def states_batch(n: int) -> None:
        nonlocal now_ns, t_ns
        done_a = poses(ns_a) + rejected_on(a, 'joint_states')
        done_b = poses(ns_b)
        for _ in range(n):
            step = rng.random()
            if step < 0.03:
                t_ns = max(t_ns - rng.randint(1, 30) * 10 * MS, 0)
            elif step < 0.06:
                t_ns += rng.choice((rng.randint(1, 10) * S, 4000 * S))
            else:
                t_ns += 10 * MS
            g = gen_joint_state(rng, stamp_of(t_ns), for_controller=False)
            tallies['js'].add(g)
            pubs[(ns_a, 'js')].publish(g.msg)
            done_a += 1
            if g.reject:
                expected_rejected['js'] += 1
                continue
            pubs[(ns_b, 'js')].publish(g.msg)
            done_b += 1
            schedule.joint_state(t_ns, now_ns)
            now_ns = t_ns
        pending = len(schedule)
        wait(executor, lambda: poses(ns_a) + rejected_on(a, 'joint_states') == done_a
             and poses(ns_b) == done_b and a.pending_requests == pending
             and b.pending_requests == pending
             and answers(ns_a) + pending == requests[ns_a]
             and answers(ns_b) + pending == requests[ns_b],
             lambda: f'joint_states: A {poses(ns_a)} poses + {rejected_on(a, "joint_states")} '
                     f'rejected != {done_a}; B {poses(ns_b)} != {done_b}; pending A '
                     f'{a.pending_requests} B {b.pending_requests} expected {pending}; '
                     f'{brief(a)}')

    def requests_batch(n: int) -> None:
        used = set()
        wrenches = 0
        for _ in range(n):
            # target_wrench has a depth-10 queue here: at most 8 + the sentinel per batch
            kind = 'ik' if rng.random() < 0.75 or wrenches == SMALL_BATCH - 1 else 'wrench'
            wrenches += kind == 'wrench'
            if kind == 'ik':
                g, ns = gen_pose(rng, now_ns, strict_all=True)
                if not g.reject and not schedule.offer(ns, now_ns):
                    g.reject = True
                    g.kind = 'stamp_or_queue'
                requests[ns_a] += 1
                if not g.reject:
                    pubs[(ns_b, 'ik')].publish(g.msg)
                    requests[ns_b] += 1
            else:
                g, _ = gen_wrench(rng, now_ns, strict_unused=False)
            tallies[kind].add(g)
            pubs[(ns_a, kind)].publish(g.msg)
            expected_rejected[kind] += int(g.reject)
            used.add(kind)
        if 'wrench' in used:
            sentinel = WrenchStamped()
            sentinel.header.frame_id = 'sentinel'
            pubs[(ns_a, 'wrench')].publish(sentinel)
            expected_rejected['wrench'] += 1
        pending = len(schedule)
        wait(executor, lambda: all(rejected_on(a, node_topic[k]) == expected_rejected[k]
                                   for k in used)
             and a.pending_requests == pending and b.pending_requests == pending
             # every rejected request is answered (empty) at once
             and answers(ns_a) + pending == requests[ns_a]
             and answers(ns_b) + pending == requests[ns_b],
             lambda: f'requests: rejected {[(k, rejected_on(a, node_topic[k])) for k in used]} '
                     f'expected {dict(expected_rejected)}; pending A {a.pending_requests} B '
                     f'{b.pending_requests} expected {pending}; answers A {answers(ns_a)} of '
                     f'{requests[ns_a]}; {brief(a)}')

    while now_ns is None:
        states_batch(1)
    for round_index in range(170):
        if round_index % 20 == 19:
            change = [Parameter('branch', value=rng.choice(('up', 'down', 'nearest'))),
                      Parameter('unreachable', value=rng.choice(('reject', 'clamp')))]
            for node in (a, b):
                assert node.set_parameters_atomically(change).successful
        requests_batch(rng.randint(60, 95) if rng.random() < 0.15 else rng.randint(1, 12))
        states_batch(rng.randint(1, SMALL_BATCH))
        assert monitor.non_finite == [], monitor.non_finite[:5]

    print(summary('kinematics storm', tallies, monitor))
    for kind, topic in node_topic.items():
        assert rejected_on(a, topic) == expected_rejected[kind], kind
    assert b.diagnostics.rejected_total == 0
    assert_diagnostics_report(executor, monitor, a, sum(expected_rejected.values()))
    assert sum(t.sent for t in tallies.values()) >= 2000
    # A's outputs are B's: the same poses and twists, the same solved IK answers in order, and
    # the empty answers B gave plus one per rejected request.
    for kind in ('end_effector_pose', 'end_effector_twist'):
        assert monitor.received[out[(ns_a, kind)]] == monitor.received[out[(ns_b, kind)]], kind
    solved = {ns: [m for m in monitor.received[out[(ns, 'ik_solution')]] if len(m.position)]
              for ns in (ns_a, ns_b)}
    empty = {ns: monitor.count(out[(ns, 'ik_solution')]) - len(solved[ns])
             for ns in (ns_a, ns_b)}
    assert solved[ns_a] == solved[ns_b]
    assert len(solved[ns_a]) > 100
    assert empty[ns_a] == empty[ns_b] + expected_rejected['ik']

    # After the storm, A answers like a fresh node C for the same joint state and request.
    c = KinematicsNode(context=ros_context, namespace=ns_c, parameter_overrides=sim)
    executor.add_node(c)
    for node in (a, c):
        assert node.set_parameters_atomically([Parameter('branch', value='nearest'),
                                               Parameter('unreachable', value='reject')
                                               ]).successful
    answers_c = f'{ns_c}/kinematics/ik_solution'
    poses_c = f'{ns_c}/kinematics/end_effector_pose'
    for topic, msg_type in ((answers_c, JointState), (poses_c, PoseStamped)):
        monitor.received[topic] = []
        monitor.create_subscription(msg_type, topic, monitor._receiver(topic), DEEP)
    pub_c = {k: peer.create_publisher(types[k], f'{ns_c}/{t}', DEEP) for k, t in topics.items()}
    wait(executor, lambda: all(p.get_subscription_count() >= 1 for p in pub_c.values())
         and monitor.count_publishers(answers_c) >= 1
         and monitor.count_publishers(poses_c) >= 1, lambda: 'C not matched')
    got = {}
    for ns, js_pub, ik_pub, t0 in ((ns_a, pubs[(ns_a, 'js')], pubs[(ns_a, 'ik')],
                                    t_ns + 2 * MAX_LEAD_NS),
                                   (ns_c, pub_c['js'], pub_c['ik'], 5 * S)):
        topic = out[(ns, 'ik_solution')] if ns == ns_a else answers_c
        pose_topic = out[(ns, 'end_effector_pose')] if ns == ns_a else poses_c
        node = a if ns == ns_a else c
        n_poses = monitor.count(pose_topic)
        js_pub.publish(JointState(header=stamp_header(t0), name=list(JOINTS),
                                  position=[0.2, 1.0], velocity=[0.0, 0.0]))
        # The first state makes every request still pending on A due (answered): wait for it.
        wait(executor, lambda n=node, t=pose_topic, k=n_poses: monitor.count(t) == k + 1
             and n.pending_requests == 0 and (n is c or answers(ns_a) == requests[ns_a]),
             lambda: 'probe state not handled')
        before = len(monitor.received[topic])
        for x, y in ((1.2, 0.6), (0.3, -1.1), (-1.5, 0.2), (2.5, 0.0)):
            request = PoseStamped()
            request.header.frame_id = 'base_link'
            request.pose.position.x, request.pose.position.y = x, y
            ik_pub.publish(request)
        # (another topic: the requests must be pending before the state that answers them)
        wait(executor, lambda n=node: n.pending_requests == 4, lambda: 'probe not pending')
        js_pub.publish(JointState(header=stamp_header(t0 + 10 * MS), name=list(JOINTS),
                                  position=[0.2, 1.0], velocity=[0.0, 0.0]))
        wait(executor, lambda t=topic, b0=before: len(monitor.received[t]) == b0 + 4,
             lambda t=topic, b0=before, n=node: f'{t}: {len(monitor.received[t]) - b0} of 4 '
                                                 f'probe answers; pending {n.pending_requests};'
                                                 f' {brief(n)}')
        got[ns] = [list(m.position) for m in monitor.received[topic][before:]]
    assert got[ns_a] == got[ns_c]
    assert [len(p) for p in got[ns_a]] == [2, 2, 2, 0]  # (2.5, 0) is out of reach
    assert monitor.non_finite == []


# --------------------------------------------------------------------------- dynamics

def gen_command(rng: random.Random) -> Generated:
    msg = Float64MultiArray()
    fault = rng.choices(('none', 'length', 'nan'), weights=(55, 25, 20))[0]
    if rng.random() < 0.3:  # the layout is ignored, whatever it says
        msg.layout.dim = [MultiArrayDimension(label=rng.choice(('', 'x' * 200, 'joints')),
                                              size=rng.randint(0, 2 ** 32 - 1),
                                              stride=rng.randint(0, 2 ** 32 - 1))]
        msg.layout.data_offset = rng.randint(0, 2 ** 32 - 1)
    data = [finite(rng, 80.0) for _ in range(2)]
    if fault == 'length':
        data = [finite(rng, 80.0) for _ in range(rng.choice((0, 1, 3, 4, 7, 1000)))]
    elif fault == 'nan':
        data[rng.randrange(2)] = non_finite(rng)
        if rng.random() < 0.3:
            data = [non_finite(rng), non_finite(rng)]
    msg.data = data
    ok = len(data) == 2 and all_finite(data)
    return Generated(msg, not ok, fault)


def test_dynamics_storm_counts_rejections_and_leaves_no_trace(executor, ros_context):
    rng = random.Random(99)
    ns_a, ns_b, ns_c = (f'/fuzz_dyn_{k}_{next(_namespaces)}' for k in 'abc')
    # Lockstep with a lockstep_timeout no test reaches: every valid command advances exactly one
    # publish period and nothing else does, so A and B are comparable period for period.
    params = [Parameter('lockstep', value=True), Parameter('lockstep_timeout', value=60.0)]

    def make(ns: str) -> DynamicsNode:
        return DynamicsNode(context=ros_context, namespace=ns, parameter_overrides=params)

    monitor = Monitor(ros_context, [(JointState, f'{ns}/joint_states')
                                    for ns in (ns_a, ns_b, ns_c)])
    for node in (monitor,):
        executor.add_node(node)
    a, b = make(ns_a), make(ns_b)
    peer = Node('fuzz_peer', context=ros_context)
    pubs = {ns: peer.create_publisher(Float64MultiArray, f'{ns}/effort_controller/commands',
                                      DEEP) for ns in (ns_a, ns_b, ns_c)}
    for node in (a, b, peer):
        executor.add_node(node)
    js_a, js_b = f'{ns_a}/joint_states', f'{ns_b}/joint_states'
    wait_matched(executor, [pubs[ns_a], pubs[ns_b]], lambda: a.count_subscribers(js_a) >= 1
                 and b.count_subscribers(js_b) >= 1)
    spin_until(executor, lambda: False, 0.3)  # let an initial state in flight arrive
    # The initial state (t = 0) may have gone out before the monitor matched: count from the
    # first advance on.
    base_a, base_b = monitor.count(js_a), monitor.count(js_b)
    tally = Tally()
    expected_rejected = 0
    valid = 0
    for _ in range(500):
        for _ in range(rng.randint(1, SMALL_BATCH)):
            g = gen_command(rng)
            tally.add(g)
            pubs[ns_a].publish(g.msg)
            if g.reject:
                expected_rejected += 1
            else:
                pubs[ns_b].publish(g.msg)
                valid += 1
        wait(executor, lambda v=valid, r=expected_rejected: monitor.count(js_a) - base_a
             + rejected_on(a, 'effort_controller/commands') == v + r
             and monitor.count(js_b) - base_b == v,
             lambda v=valid, r=expected_rejected: f'commands: A {monitor.count(js_a) - base_a} '
                     f'states + {rejected_on(a, "effort_controller/commands")} rejected, expected '
                     f'{v} + {r}; B {monitor.count(js_b) - base_b}; '
                     f'{brief(a)}')
    print(summary('dynamics storm', {'effort_controller/commands': tally}, monitor))
    assert monitor.non_finite == [], monitor.non_finite[:5]
    assert rejected_on(a, 'effort_controller/commands') == expected_rejected
    assert b.diagnostics.rejected_total == 0
    assert tally.sent >= 2000
    states = {ns: [(stamp_ns(m.header.stamp), list(m.position), list(m.velocity),
                    list(m.effort)) for m in monitor.received[f'{ns}/joint_states'][-valid:]]
              for ns in (ns_a, ns_b)}
    assert states[ns_a] == states[ns_b]
    assert a.sim_time_ns == b.sim_time_ns == valid * 10 * MS
    assert_diagnostics_report(executor, monitor, a, expected_rejected)

    # After ~/reset the stormed simulator integrates a command sequence exactly like a fresh one.
    reset = peer.create_client(Trigger, f'{ns_a}/dynamics/reset')
    assert spin_until(executor, reset.service_is_ready, WAIT_S)
    before = monitor.count(js_a)
    future = reset.call_async(Trigger.Request())
    assert spin_until(executor, future.done, WAIT_S) and future.result().success
    wait(executor, lambda: monitor.count(js_a) == before + 1, lambda: 'no state after reset')
    c = make(ns_c)
    executor.add_node(c)
    wait(executor, lambda: pubs[ns_c].get_subscription_count() >= 1, lambda: 'C not matched')
    commands = [[20.0 * math.sin(0.1 * k), -8.0 + 0.3 * k] for k in range(60)] + [[1e9, -1e9]]
    got = {}
    for ns in (ns_a, ns_c):
        topic = f'{ns}/joint_states'
        start = monitor.count(topic)
        for k, data in enumerate(commands):
            pubs[ns].publish(Float64MultiArray(data=data))
            wait(executor, lambda t=topic, s=start, k=k: monitor.count(t) == s + k + 1,
                 lambda n=ns: f'{n}: no state for command')
        got[ns] = [(list(m.position), list(m.velocity), list(m.effort))
                   for m in monitor.received[topic][start:]]
    assert got[ns_a] == got[ns_c]
    assert got[ns_a][-1][2] == [50.0, -25.0]  # saturation to tau_max
    assert monitor.non_finite == []


# --------------------------------------------------------------------------- bursts

def test_burst_beyond_the_queue_depth_keeps_the_controller_up(executor, ros_context):
    """500 joint states at once into a depth-10 queue: DDS may drop some (KEEP_LAST), but the
    node stays up, every command is finite, each message is handled at most once, and the next
    valid joint state is answered normally."""
    rng = random.Random(3)
    depth_multiple = 50
    ns = f'/fuzz_burst_{next(_namespaces)}'
    node = TorqueControllerNode(context=ros_context, namespace=ns,
                                parameter_overrides=[Parameter('use_sim_time', value=True)])
    topic = f'{ns}/effort_controller/commands'
    monitor = Monitor(ros_context, [(Float64MultiArray, topic)])
    peer = Node('fuzz_peer', context=ros_context)
    pub = peer.create_publisher(JointState, f'{ns}/joint_states', DEEP)
    for n in (node, monitor, peer):
        executor.add_node(n)
    wait(executor, lambda: pub.get_subscription_count() >= 1
         and node.count_subscribers(topic) >= 1, lambda: 'not matched')
    sent = valid = rejected = 0
    for k in range(SMALL_BATCH + 1):
        for _ in range(depth_multiple):
            g = gen_joint_state(rng, stamp_of((k * depth_multiple + sent + 1) * 10 * MS), True)
            pub.publish(g.msg)
            sent += 1
            valid += int(not g.reject)
            rejected += int(g.reject)
    spin_until(executor, lambda: False, 1.5)
    handled = node.states_processed + node.diagnostics.rejected_total
    assert node.states_processed <= valid and node.diagnostics.rejected_total <= rejected
    assert 0 < handled <= sent
    assert monitor.count(topic) + node.internal_errors == node.states_processed
    assert monitor.non_finite == []
    before = monitor.count(topic)
    pub.publish(JointState(header=stamp_header(10_000 * S), name=list(JOINTS),
                           position=[0.1, 0.2], velocity=[0.0, 0.0]))
    wait(executor, lambda: monitor.count(topic) == before + 1, lambda: 'no answer after burst')
    assert all(math.isfinite(v) for v in monitor.received[topic][-1].data)
    print(f'burst: sent {sent} (valid {valid}), handled {handled}, '
          f'dropped by the depth-10 queue {sent - handled}')


# --------------------------------------------------------------------------- named extremes

MAX = 1.7976931348623157e308


@pytest.mark.parametrize('node_class', ['controller-joint', 'controller-wrench',
                                        'controller-cartesian', 'kinematics'])
def test_overflowing_joint_angles_do_not_crash_the_nodes(executor, ros_context, node_class):
    """Finite joint angles whose sum q1 + q2 overflows to inf (BUG-1): the node must stay up,
    publish nothing non-finite, and either reject the state (counted) or handle it (an output or
    an internal error); the next ordinary joint state is answered as before."""
    ns = f'/fuzz_overflow_{next(_namespaces)}'
    params = [Parameter('use_sim_time', value=True)]
    if node_class.startswith('controller'):
        params.append(Parameter('mode', value=node_class.split('-')[1]))
        node = TorqueControllerNode(context=ros_context, namespace=ns, parameter_overrides=params)
        output = (Float64MultiArray, f'{ns}/effort_controller/commands')

        def handled() -> int:
            return node.commands_published + node.internal_errors
    else:
        node = KinematicsNode(context=ros_context, namespace=ns, parameter_overrides=params)
        output = (PoseStamped, f'{ns}/kinematics/end_effector_pose')

        def handled() -> int:
            return monitor.count(output[1]) + node.internal_errors
    monitor = Monitor(ros_context, [output])
    peer = Node('fuzz_peer', context=ros_context)
    pub = peer.create_publisher(JointState, f'{ns}/joint_states', DEEP)
    for n in (node, monitor, peer):
        executor.add_node(n)
    wait(executor, lambda: pub.get_subscription_count() >= 1
         and monitor.count_publishers(output[1]) >= 1, lambda: 'not matched')
    cases = [(0.3, 0.9), (MAX, MAX), (1e300, MAX), (-MAX, -1e300), (0.3, 0.9)]
    for k, q in enumerate(cases):
        before = handled() + node.diagnostics.rejected_total
        outputs = monitor.count(output[1])
        pub.publish(JointState(header=stamp_header((k + 1) * 10 * MS), name=list(JOINTS),
                               position=list(q), velocity=[0.0, 0.0]))
        wait(executor, lambda b=before: handled() + node.diagnostics.rejected_total == b + 1,
             lambda q=q: f'joint state {q} neither answered, nor counted, nor rejected')
        if k in (0, len(cases) - 1):  # an ordinary state, before and after: answered as usual
            wait(executor, lambda n=outputs: monitor.count(output[1]) == n + 1,
                 lambda: 'an ordinary joint state got no answer')
    assert monitor.non_finite == []


def test_rejection_reasons_and_diagnostics_stay_bounded(executor, ros_context):
    """1000 stale targets, each with its own stamp: all counted, but the count must stay a
    count: the number of reasons a node keeps (and the size of its /diagnostics message, one
    key/value per reason) must not grow with the number of distinct bad values (BUG-2)."""
    ns = f'/fuzz_reasons_{next(_namespaces)}'
    node = TorqueControllerNode(context=ros_context, namespace=ns,
                                parameter_overrides=[Parameter('use_sim_time', value=True)])
    topic = f'{ns}/effort_controller/commands'
    monitor = Monitor(ros_context, [(Float64MultiArray, topic)])
    peer = Node('fuzz_peer', context=ros_context)
    js_pub = peer.create_publisher(JointState, f'{ns}/joint_states', DEEP)
    pose_pub = peer.create_publisher(PoseStamped, f'{ns}/torque_controller/target_pose', DEEP)
    for n in (node, monitor, peer):
        executor.add_node(n)
    wait(executor, lambda: js_pub.get_subscription_count() >= 1
         and pose_pub.get_subscription_count() >= 1, lambda: 'not matched')
    js_pub.publish(JointState(header=stamp_header(1000 * S), name=list(JOINTS),
                              position=[0.3, 0.9], velocity=[0.0, 0.0]))
    wait(executor, lambda: monitor.count(topic) == 1, lambda: 'no command')
    n_bad = 1000
    for k in range(n_bad):
        msg = PoseStamped()
        msg.header.stamp = stamp_of(k * 997 * MS + 12345)  # all older than 999.5 s: stale
        msg.pose.position.x = 1.0
        pose_pub.publish(msg)
    wait(executor, lambda: node.diagnostics.rejected_total == n_bad,
         lambda: f'{node.diagnostics.rejected_total} of {n_bad} stale targets counted')
    name = node.get_fully_qualified_name()
    wait(executor, lambda: monitor.diagnostics.get(name, {}).get('rejected_inputs')
         == str(n_bad), lambda: 'no /diagnostics report')
    reasons = len(node.diagnostics.rejections)
    values = len(monitor.diagnostics[name])
    assert reasons <= 20, f'{reasons} distinct rejection reasons kept for one kind of fault'
    assert values <= 60, f'/diagnostics status carries {values} key/values'
