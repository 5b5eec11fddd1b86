"""arm2r: the planar two-link (2R) arm as a ROS-free numeric core and thin ROS 2 nodes.

Core modules (numpy only, never rclpy): :mod:`arm2r.model`, :mod:`arm2r.kinematics`,
:mod:`arm2r.dynamics`, :mod:`arm2r.control`, :mod:`arm2r.bag`.
Node modules (rclpy): ``*_node.py``, :mod:`arm2r.ros.bringup`, :mod:`arm2r.bag.tool`,
:mod:`arm2r.demo`.
"""

from arm2r.model import ArmParams

__all__ = ['ArmParams']
