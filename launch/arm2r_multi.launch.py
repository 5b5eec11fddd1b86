"""Launch several simulated 2R arms, each in its own namespace, with ONE /clock.

For a full ROS 2 Jazzy install::

    ros2 launch arm2r arm2r_multi.launch.py                       # /left_arm and /right_arm
    ros2 launch arm2r arm2r_multi.launch.py arms:=a,b,c use_robot_state_publisher:=false

Each arm is what ``arm2r.launch.py`` starts (same parameters file, wiring and checks) in the
namespace named in ``arms``: ``/<arm>/joint_states``, ``/<arm>/kinematics/ik_request``, ... The
first arm named is the clock of the graph: only its dynamics node publishes /clock, the others
are started with ``publish_clock: false`` (a read-only parameter, set at start); every
kinematics and controller node runs on that /clock. Each arm's robot_state_publisher prefixes
its TF frames with ``<arm>/`` (``left_arm/base_link``, ...), so the arms' trees do not collide,
and so do that arm's kinematics and controller (``frame_prefix``: markers, poses, accepted
target frames); each arm's model is its own dynamics node's ``/<arm>/robot_description``.
The arms run free (real_time_factor from the parameters file): lockstep is one arm's closed
loop and would let each simulator's time drift from the one /clock, so it is not offered here.

Everything is checked before any process starts: the arm names (ROS names, no duplicates), the
packages and executables; a failure is one error line and no node is left running.
"""

import importlib.util
import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration


def _single_arm_module():
    """arm2r.launch.py beside this file (installed together in share/arm2r/launch)."""
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'arm2r.launch.py')
    spec = importlib.util.spec_from_file_location('arm2r_single_arm_launch', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


arm = _single_arm_module()
#: bound on the number of arms: each is 3-4 processes on one machine
MAX_ARMS = 16


def parse_arms(text: str) -> list[str]:
    """The comma-separated arm namespaces, checked: 1..MAX_ARMS distinct, non-root names."""
    names = [name.strip() for name in text.split(',')]
    if len(names) > MAX_ARMS:
        raise arm.LaunchSetupError(f'arms: {len(names)} names, at most {MAX_ARMS}')
    namespaces = [arm.parse_namespace(name) for name in names]
    if not all(namespaces):
        raise arm.LaunchSetupError(f"arms:='{text[:80]}': every arm needs a non-empty name")
    repeated = sorted({ns for ns in namespaces if namespaces.count(ns) > 1})
    if repeated:
        raise arm.LaunchSetupError('arms: named twice: ' + ', '.join(repeated))
    return namespaces


def launch_setup(context) -> list:
    """OpaqueFunction body: every arm's nodes (the first arm's dynamics is the clock), or raise."""
    namespaces = parse_arms(LaunchConfiguration('arms').perform(context))
    state_publisher = arm.use_rsp(
        LaunchConfiguration('use_robot_state_publisher').perform(context))
    params_file, robot_description = arm.arm2r_files()
    nodes = []
    for index, namespace in enumerate(namespaces):
        nodes += arm.arm_nodes(namespace, params_file=params_file,
                               robot_description=robot_description, lockstep=False,
                               publish_clock=index == 0, state_publisher=state_publisher)
    return nodes


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('arms', default_value='left_arm,right_arm',
                              description='comma-separated arm namespaces; the first is the '
                              'clock (its dynamics alone publishes /clock)'),
        DeclareLaunchArgument('use_robot_state_publisher', default_value='auto',
                              choices=list(arm.RSP_CHOICES),
                              description='start robot_state_publisher per arm: auto = when '
                              'installed'),
        OpaqueFunction(function=launch_setup),
    ])
