"""arm2r: the planar two-link (2R) arm as a ROS-free numeric core and thin ROS 2 nodes.

Core (numpy only, never rclpy): :mod:`arm2r.model`, :mod:`arm2r.kinematics`,
:mod:`arm2r.dynamics`, :mod:`arm2r.control`, :mod:`arm2r.schedule`, :mod:`arm2r.simulator`,
:mod:`arm2r.controller`, :mod:`arm2r.ik`, :mod:`arm2r.trajectory`, :mod:`arm2r.params`,
:mod:`arm2r.inputs`, :mod:`arm2r.stamps`, and the bag file layer :mod:`arm2r.bag`.
ROS (rclpy): the nodes, bringup and the scenario driver in :mod:`arm2r.ros`, the ``bag`` command
:mod:`arm2r.bag.cli`, and the executables built on them, :mod:`arm2r.demo` and
:mod:`arm2r.scenarios` (they import rclpy only when run). The interface of the nodes:
docs/NODES.md.
"""

from arm2r.ros.process import catch_signals_from_start

# First, before numpy and rclpy load: a stop signal while an executable starts is a clean exit.
catch_signals_from_start()

from arm2r.model import ArmParams  # noqa: E402

__all__ = ['ArmParams']
