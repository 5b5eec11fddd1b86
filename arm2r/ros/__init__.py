"""The ROS 2 layer of arm2r (rclpy): nodes that translate messages, parameters and timers to the
ROS-free core, and the plumbing they share (:mod:`arm2r.ros.common`)."""
