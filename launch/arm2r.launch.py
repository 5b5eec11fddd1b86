"""Launch the simulated 2R arm: dynamics, kinematics, torque controller, robot_state_publisher.

For a full ROS 2 Jazzy install (launch, launch_ros and robot_state_publisher are not on PyPI;
``python -m arm2r.ros.bringup`` runs the same three nodes in one process without them)::

    ros2 launch arm2r arm2r.launch.py
    ros2 launch arm2r arm2r.launch.py namespace:=left_arm lockstep:=true
    ros2 launch arm2r arm2r.launch.py use_robot_state_publisher:=false

Wiring, as in arm2r.ros.bringup: every node reads config/arm2r.yaml; the dynamics node is the clock
(it publishes /clock unless ``publish_clock:=false``, and never uses sim time), the others run on
sim time; the IK answer ``kinematics/ik_solution`` drives the controller's joint target
``~/target_joints`` (a relative name, so it stays inside the namespace); robot_state_publisher
turns ``joint_states`` into TF from urdf/arm2r.urdf, its frames prefixed ``<namespace>/``, as
are the frames kinematics and the controller publish and accept (``frame_prefix``). One model
source: the dynamics node publishes ``robot_description`` (its URDF, republished when its model
parameters change), which kinematics and the controller follow; robot_state_publisher's own
copy is remapped to ``robot_state_publisher/robot_description`` so the topic has one publisher.
Request a pose with::

    ros2 topic pub --once /kinematics/ik_request geometry_msgs/msg/PoseStamped \
        "{header: {frame_id: base_link}, pose: {position: {x: 1.2, y: 0.6}}}"

Everything is checked before any process starts (one OpaqueFunction returns every node or
raises): the arguments, the arm2r package with its files and executables, and
robot_state_publisher when it is to be started. A missing package is then one error line from
``ros2 launch``, with no node left running. ``arm2r_multi.launch.py`` starts several arms with
the same functions.
"""

import os
import re

from ament_index_python.packages import (
    PackageNotFoundError,
    get_package_prefix,
    get_package_share_directory,
)
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = 'arm2r'
#: arm2r's executables this launch starts (console scripts installed under lib/arm2r)
EXECUTABLES = {'dynamics': 'dynamics_node', 'kinematics': 'kinematics_node',
               'torque_controller': 'torque_controller_node'}
RSP = 'robot_state_publisher'
RSP_CHOICES = ('auto', 'true', 'false')
#: the controller's joint target follows the IK answer (as `bringup` wires it)
IK_REMAP = ('~/target_joints', 'kinematics/ik_solution')
#: robot_description is the dynamics node's (the live model); rsp's start-up copy goes aside
RSP_DESCRIPTION_REMAP = ('robot_description', 'robot_state_publisher/robot_description')
#: a namespace: ROS name tokens separated by '/', no leading digit in a token
_NAMESPACE = re.compile(r'[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*')


class LaunchSetupError(RuntimeError):
    """A bad argument or a missing package: raised before any node is started."""


def parse_bool(name: str, text: str) -> bool:
    """A boolean launch argument: 'true' or 'false' (any case), else LaunchSetupError."""
    value = {'true': True, 'false': False}.get(text.strip().lower())
    if value is None:
        raise LaunchSetupError(f"{name}:='{text[:80]}' must be true or false")
    return value


def parse_namespace(text: str) -> str:
    """A namespace without its leading/trailing '/' ('' = the root); LaunchSetupError if bad."""
    namespace = text.strip().strip('/')
    if namespace and not _NAMESPACE.fullmatch(namespace):
        raise LaunchSetupError(
            f"namespace '{text[:80]}' is not a ROS namespace (letters, digits, '_', '/')")
    return namespace


def frame_prefix(namespace: str) -> str:
    """The frame_prefix of an arm (robot_state_publisher, kinematics, the controller):
    '<namespace>/', '' at the root."""
    return f'{namespace}/' if namespace else ''


def package_prefix(package: str) -> str | None:
    """The install prefix of a package found in the ament index, None if it is not installed."""
    try:
        get_package_share_directory(package, print_warning=False)
        return get_package_prefix(package)
    except PackageNotFoundError:
        return None


def require_executable(prefix: str, package: str, executable: str) -> None:
    """Where launch_ros looks (<prefix>/lib/<package>/<executable>): LaunchSetupError if absent."""
    path = os.path.join(prefix, 'lib', package, executable)
    if not (os.path.isfile(path) and os.access(path, os.X_OK)):
        raise LaunchSetupError(f"package '{package}' has no executable '{executable}' "
                               f'({path}); rebuild it (colcon build) and source its setup file')


def arm2r_files() -> tuple[str, str]:
    """(params file path, URDF text) of the installed arm2r, its executables checked.

    LaunchSetupError naming what is missing (the package, a file, an executable).
    """
    prefix = package_prefix(PACKAGE)
    if prefix is None:
        raise LaunchSetupError(f"package '{PACKAGE}' not found: build it (colcon build) and "
                               'source install/setup.bash')
    share = get_package_share_directory(PACKAGE)
    params_file = os.path.join(share, 'config', 'arm2r.yaml')
    urdf_file = os.path.join(share, 'urdf', 'arm2r.urdf')
    for path in (params_file, urdf_file):
        if not os.path.isfile(path):
            raise LaunchSetupError(f"package '{PACKAGE}' is missing {path}; rebuild it")
    for executable in EXECUTABLES.values():
        require_executable(prefix, PACKAGE, executable)
    with open(urdf_file) as urdf:
        return params_file, urdf.read()


def use_rsp(choice: str) -> bool:
    """Whether to start robot_state_publisher: auto = when installed, true = required.

    LaunchSetupError for a choice not in RSP_CHOICES, or for true (or auto with a broken
    install) when the package or its executable is missing.
    """
    choice = choice.strip().lower()
    if choice not in RSP_CHOICES:
        raise LaunchSetupError(f"use_robot_state_publisher:='{choice[:80]}' must be one of "
                               + ', '.join(RSP_CHOICES))
    if choice == 'false':
        return False
    prefix = package_prefix(RSP)
    if prefix is None:
        if choice == 'true':
            raise LaunchSetupError(
                f"package '{RSP}' not found and use_robot_state_publisher:=true: install "
                f'ros-jazzy-robot-state-publisher, or launch with use_robot_state_publisher:='
                'auto|false')
        return False
    require_executable(prefix, RSP, RSP)
    return True


def arm_nodes(namespace: str, *, params_file: str, robot_description: str, lockstep: bool,
              publish_clock: bool, state_publisher: bool) -> list:
    """The nodes of one arm in ``namespace`` ('' = the root), wired as `bringup` wires them.

    Only the dynamics node may publish /clock (``publish_clock``, read-only, so it is set
    here at start); it keeps use_sim_time false, the others follow /clock. Kinematics and the
    controller get the arm's ``frame_prefix``. Every parameter given to an arm2r node is one it
    declares (unknown names are a start-up error).
    """
    def node(name: str, overrides: dict, **kwargs) -> Node:
        return Node(package=PACKAGE, executable=EXECUTABLES[name], name=name,
                    namespace=namespace, output='screen',
                    parameters=[params_file, overrides], **kwargs)

    nodes = [
        node('dynamics', {'use_sim_time': False, 'lockstep': lockstep,
                          'publish_clock': publish_clock}),
        node('kinematics', {'use_sim_time': True, 'frame_prefix': frame_prefix(namespace)}),
        node('torque_controller', {'use_sim_time': True, 'mode': 'joint',
                                   'frame_prefix': frame_prefix(namespace)},
             remappings=[IK_REMAP]),
    ]
    if state_publisher:
        nodes.append(Node(
            package=RSP, executable=RSP, name=RSP, namespace=namespace, output='screen',
            parameters=[{'robot_description': robot_description, 'use_sim_time': True,
                         'frame_prefix': frame_prefix(namespace)}],
            remappings=[RSP_DESCRIPTION_REMAP]))
    return nodes


def launch_setup(context) -> list:
    """OpaqueFunction body: check everything, then return every node (or raise, starting none)."""
    def argument(name: str) -> str:
        return LaunchConfiguration(name).perform(context)

    namespace = parse_namespace(argument('namespace'))
    lockstep = parse_bool('lockstep', argument('lockstep'))
    publish_clock = parse_bool('publish_clock', argument('publish_clock'))
    state_publisher = use_rsp(argument('use_robot_state_publisher'))
    params_file, robot_description = arm2r_files()
    return arm_nodes(namespace, params_file=params_file, robot_description=robot_description,
                     lockstep=lockstep, publish_clock=publish_clock,
                     state_publisher=state_publisher)


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the nodes (e.g. left_arm)'),
        DeclareLaunchArgument('lockstep', default_value='false',
                              description='dynamics advances one period per controller command'),
        DeclareLaunchArgument('publish_clock', default_value='true',
                              description='the dynamics node publishes /clock (false when '
                              'another node is the clock of the graph)'),
        DeclareLaunchArgument('use_robot_state_publisher', default_value='auto',
                              choices=list(RSP_CHOICES),
                              description='start robot_state_publisher: auto = when installed'),
        OpaqueFunction(function=launch_setup),
    ])
