"""Bringup: the simulator, the kinematics node and the torque controller in one process.

``python -m arm2r.ros.bringup`` (or ``ros2 run arm2r bringup``) builds the three nodes, spins
them in one executor (:func:`arm2r.ros.common.make_executor`) and wires them like this (all names
relative, so ``--ros-args -r __ns:=/left_arm`` moves the whole arm):

* ``dynamics`` publishes ``joint_states`` and ``/clock`` and never runs on sim time (it is the
  clock); ``kinematics`` and ``torque_controller`` run with ``use_sim_time: true``, their ROS
  clock set from the joint states they accept (``common.StampClock``, no /clock subscription).
* The controller's joint target ``~/target_joints`` is remapped to ``kinematics/ik_solution``,
  so a pose requested on ``kinematics/ik_request`` moves the simulated arm there (an unsolvable
  request is answered with an empty position, which the controller ignores).
* The controller is in ``joint`` mode and holds the initial pose until the first target.
* ``dynamics`` publishes ``robot_description`` (its URDF, latched); kinematics and the
  controller take their arm model from it (``model_source``, docs/NODES.md#kinematics), so a
  model parameter set on ``dynamics`` holds for all three.
* Frames stay unprefixed (``base_link``) unless the user's parameters give kinematics and the
  controller a ``frame_prefix`` (the launch files give ``<namespace>/``).

Parameters: the package's ``config/arm2r.yaml`` (found next to the ``arm2r/`` source directory
in a checkout, else in the installed share directory through ament_index), then the user's own
``--ros-args`` (``--params-file FILE``, ``-p name:=value``, ...), which therefore win over the
package file, then the wiring above (use_sim_time and the controller mode are fixed).
``build_nodes`` is the same thing for tests, the demo and the benchmarks.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.parameter import Parameter

from arm2r.ros.common import parse_cli, run_node

PACKAGE = 'arm2r'
CONFIG_NAME = 'arm2r.yaml'
#: Remap rule joining the IK answer to the controller's joint target (relative to the namespace).
IK_TO_CONTROLLER = '~/target_joints:=kinematics/ik_solution'
NODE_NAMES = ('dynamics', 'kinematics', 'torque_controller')


def config_file() -> Path:
    """Path of the package's config/arm2r.yaml: the source checkout's, else the installed one.

    Raises ``FileNotFoundError`` naming both places when neither exists.
    """
    checkout = Path(__file__).resolve().parents[2]
    candidate = checkout / 'config' / CONFIG_NAME
    if candidate.is_file() and (checkout / 'package.xml').is_file():
        return candidate
    share_hint = f'share/{PACKAGE}/config/{CONFIG_NAME} (ament_index)'
    try:
        from ament_index_python.packages import get_package_share_directory
        installed = Path(get_package_share_directory(PACKAGE)) / 'config' / CONFIG_NAME
    except (ImportError, LookupError, ValueError) as err:
        raise FileNotFoundError(
            f'{CONFIG_NAME} not found: not in a source checkout ({candidate}) and {share_hint} '
            f'failed: {err}') from None
    if not installed.is_file():
        raise FileNotFoundError(f'{CONFIG_NAME} not found at {candidate} nor {installed}')
    return installed


def ros_arguments(argv: Sequence[str]) -> list[str]:
    """The ROS arguments of a command line: what follows each ``--ros-args`` up to ``--``."""
    out: list[str] = []
    inside = False
    for token in argv:
        if token == '--ros-args':
            inside = True
        elif token == '--' and inside:
            inside = False
        elif inside:
            out.append(token)
    return out


def _parameters(values: Mapping[str, Any]) -> list[Parameter]:
    return [Parameter(name, value=value) for name, value in values.items()]


def build_nodes(context=None, overrides: Mapping[str, Mapping[str, Any]] | None = None,
                lockstep: bool | None = None, namespace: str | None = None,
                ros_args: Sequence[str] = ()) -> tuple[Node, Node, Node]:
    """Build (dynamics, kinematics, controller), configured and wired as in the module doc.

    Args:
        context: the rclpy Context (None: the default one).
        overrides: parameter values per node name (``'dynamics'``, ``'kinematics'``,
            ``'torque_controller'``, or ``'/**'`` for all three), applied over the YAML and the
            user's ros_args, e.g. ``{'dynamics': {'real_time_factor': 5.0}}``.
        lockstep: set the dynamics node's ``lockstep`` (None: keep the configured value).
        namespace: namespace of the three nodes (None: the root, or ``-r __ns:=`` in ros_args).
        ros_args: extra ROS arguments for every node (``--params-file``, ``-p``, remaps), after
            the package YAML so they take precedence over it.

    Raises ``ValueError`` naming the node and the invalid parameter; the nodes already built are
    destroyed first.
    """
    from rclpy.exceptions import ParameterException

    from arm2r.ros.dynamics_node import DynamicsNode
    from arm2r.ros.kinematics_node import KinematicsNode
    from arm2r.ros.torque_controller_node import TorqueControllerNode

    overrides = dict(overrides or {})
    unknown = set(overrides) - set(NODE_NAMES) - {'/**'}
    if unknown:
        raise ValueError(f'overrides for unknown node(s) {sorted(unknown)}; use one of '
                         f'{", ".join(NODE_NAMES)} or /**')
    common_args = ['--ros-args', '--params-file', str(config_file()), *ros_args]
    # The fixed wiring. use_sim_time goes last: nothing may put the simulator (the clock source)
    # on sim time, nor the other two off it.
    wiring: dict[str, dict[str, Any]] = {
        'dynamics': {} if lockstep is None else {'lockstep': bool(lockstep)},
        'kinematics': {},
        'torque_controller': {'mode': 'joint'},
    }
    sim_time = {'dynamics': False, 'kinematics': True, 'torque_controller': True}
    classes = {'dynamics': DynamicsNode, 'kinematics': KinematicsNode,
               'torque_controller': TorqueControllerNode}
    built: list[Node] = []
    try:
        for name in NODE_NAMES:
            values = {**wiring[name], **overrides.get('/**', {}), **overrides.get(name, {}),
                      'use_sim_time': sim_time[name]}
            cli_args = list(common_args)
            if name == 'torque_controller':
                cli_args += ['-r', IK_TO_CONTROLLER]
            kwargs: dict[str, Any] = {'context': context, 'cli_args': cli_args,
                                      'parameter_overrides': _parameters(values)}
            if namespace is not None:
                kwargs['namespace'] = namespace
            try:
                built.append(classes[name](**kwargs))
            except (ValueError, TypeError, ParameterException) as err:
                raise ValueError(f'{name}: {err}') from None
    except BaseException:
        for node in built:
            node.destroy_node()
        raise
    dynamics, kinematics, controller = built
    return dynamics, kinematics, controller


DESCRIPTION = """\
Runs the simulated planar 2R arm in one process: the dynamics simulator (the clock), the
kinematics node and the torque controller in joint mode, with the IK answer
kinematics/ik_solution wired to the controller's target. Request a pose on
kinematics/ik_request (geometry_msgs/PoseStamped, frame base_link) and the arm moves there.

Parameters come from the package's config/arm2r.yaml, then from your own --ros-args
(--params-file FILE, -p node:name:=value), which win. Namespace: --ros-args -r __ns:=/left_arm
(prefixed frames, left_arm/base_link: frame_prefix: left_arm/ for kinematics and
torque_controller in your --params-file, as the launch files set it). The arm
model is the dynamics node's: set it there at runtime (ros2 param set /dynamics l1 1.2); the
other two follow its robot_description.
Each node's parameters: dynamics_node --help, kinematics_node --help,
torque_controller_node --help."""


def _add_arguments(parser) -> None:
    parser.add_argument('--lockstep', action='store_true',
                        help='the simulator advances one publish period per controller command '
                             '(a closed loop as fast as it runs; default: the configured value, '
                             'false in config/arm2r.yaml: real time)')


def main(argv: Sequence[str] | None = None) -> int:
    """Executable ``bringup``."""
    options, ros_argv = parse_cli('bringup', DESCRIPTION, argv, add_arguments=_add_arguments)
    try:
        config_file()
    except FileNotFoundError as err:
        print(f'error: {err}', file=sys.stderr)
        return 1
    user_args = ros_arguments(ros_argv)
    lockstep = True if options.lockstep else None
    return run_node(lambda: list(build_nodes(lockstep=lockstep, ros_args=user_args)), ros_argv)


if __name__ == '__main__':
    sys.exit(main())
