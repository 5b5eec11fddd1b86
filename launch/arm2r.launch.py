"""Launch the simulated 2R arm: dynamics, kinematics, torque controller, robot_state_publisher.

For a full ROS 2 Jazzy install (launch, launch_ros and robot_state_publisher are not on PyPI;
``python -m arm2r.ros.bringup`` runs the same three nodes in one process without them)::

    ros2 launch arm2r arm2r.launch.py
    ros2 launch arm2r arm2r.launch.py namespace:=left_arm lockstep:=true

Wiring, as in arm2r.ros.bringup: every node reads config/arm2r.yaml; the dynamics node is the clock
(it publishes /clock and never uses sim time), the others run on sim time; the IK answer
``kinematics/ik_solution`` drives the controller's joint target ``~/target_joints`` (a relative
name, so it stays inside the namespace); robot_state_publisher turns ``joint_states`` into TF
from urdf/arm2r.urdf. Request a pose with::

    ros2 topic pub --once /kinematics/ik_request geometry_msgs/msg/PoseStamped \
        "{header: {frame_id: base_link}, pose: {position: {x: 1.2, y: 0.6}}}"
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description():
    share = get_package_share_directory('arm2r')
    params_file = os.path.join(share, 'config', 'arm2r.yaml')
    with open(os.path.join(share, 'urdf', 'arm2r.urdf')) as urdf:
        robot_description = urdf.read()

    namespace = LaunchConfiguration('namespace')
    lockstep = ParameterValue(LaunchConfiguration('lockstep'), value_type=bool)

    dynamics = Node(
        package='arm2r', executable='dynamics_node', name='dynamics', namespace=namespace,
        output='screen',
        parameters=[params_file, {'use_sim_time': False, 'lockstep': lockstep}])
    kinematics = Node(
        package='arm2r', executable='kinematics_node', name='kinematics', namespace=namespace,
        output='screen',
        parameters=[params_file, {'use_sim_time': True}])
    controller = Node(
        package='arm2r', executable='torque_controller_node', name='torque_controller',
        namespace=namespace, output='screen',
        parameters=[params_file, {'use_sim_time': True, 'mode': 'joint'}],
        remappings=[('~/target_joints', 'kinematics/ik_solution')])
    state_publisher = Node(
        package='robot_state_publisher', executable='robot_state_publisher',
        name='robot_state_publisher', namespace=namespace, output='screen',
        parameters=[{'robot_description': robot_description, 'use_sim_time': True}])

    return LaunchDescription([
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the four nodes (e.g. left_arm)'),
        DeclareLaunchArgument('lockstep', default_value='false',
                              description='dynamics advances one period per controller command'),
        dynamics,
        kinematics,
        controller,
        state_publisher,
    ])
