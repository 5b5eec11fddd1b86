# arm2r parameters. Load with: ros2 run arm2r <node> --ros-args --params-file config/arm2r.yaml
# The /** section is the arm model, shared by every node; each node's section follows.
/**:
  ros__parameters:
    l1: 1.0            # m
    l2: 0.8            # m
    m1: 1.0            # kg
    m2: 0.8            # kg
    r1: -1.0           # m, negative = uniform rod (l1/2)
    r2: -1.0           # m, negative = uniform rod (l2/2)
    I1: -1.0           # kg m^2, negative = uniform rod (m1 l1^2/12)
    I2: -1.0           # kg m^2, negative = uniform rod (m2 l2^2/12)
    gravity: [0.0, -9.81]   # m/s^2 in base_link
    b1: 0.05           # N m s/rad
    b2: 0.05           # N m s/rad
    fc1: 0.0           # N m
    fc2: 0.0           # N m
    q1_min: -6.283185307179586
    q1_max: 6.283185307179586
    q2_min: -3.141592653589793
    q2_max: 3.141592653589793
    tau1_max: 50.0     # N m
    tau2_max: 25.0     # N m

dynamics:
  ros__parameters: {}

# "/**/kinematics" (not "kinematics") so the section also applies under a namespace
# (e.g. /left_arm/kinematics); a plain key only matches the node at the root namespace.
/**/kinematics:
  ros__parameters:
    use_sim_time: true
    joint_names: [joint1, joint2]   # read-only
    branch: nearest          # up (q2 <= 0) | down (q2 >= 0) | nearest to the current state
    unreachable: reject      # reject (empty ik_solution) | clamp to the workspace boundary
    marker_rate: 30.0        # Hz (wall), maximum rate of ~/markers
    target_timeout: 0.5      # s (sim): older ik_request stamps are stale
    max_target_lead: 3600.0  # s (sim): ik_request stamps further ahead are rejected
    force_arrow_scale: 0.02  # m/N, force target arrow in ~/markers

torque_controller:
  ros__parameters:
    use_sim_time: true
