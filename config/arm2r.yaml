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

# "/**/dynamics" so the section also applies under a namespace (see kinematics).
# Everything here is at its code default, so it is left commented out: a value set in this
# section beats a command-line `-p name:=value` (rcl files -p under "/**", and the more specific
# node key wins), so uncomment only what a deployment really fixes. `dynamics_node --help` lists
# all parameters with ranges.
/**/dynamics:
  ros__parameters: {}
    # dt: 0.001                  # s, physics step (a whole number of ns)
    # publish_rate: 100.0        # Hz of sim time; 1/publish_rate must be a whole multiple of dt
    # real_time_factor: 1.0      # free-running pace (sim s per wall s)
    # lockstep: false            # true: one publish period per valid command (closed loop)
    # lockstep_timeout: 0.05     # wall s: lockstep advances anyway without a command
    # command_timeout: 0.5       # sim s without a valid command -> zero torque (watchdog)
    # publish_clock: true        # read-only
    # joint_names: [joint1, joint2]    # read-only
    # initial_positions: [0.3, 0.9]    # rad, start and ~/reset state
    # initial_velocities: [0.0, 0.0]   # rad/s
    # integrator: rk4            # rk4 | symplectic_euler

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

# "/**/torque_controller" so the section also applies under a namespace (see kinematics).
/**/torque_controller:
  ros__parameters:
    use_sim_time: true
    joint_names: [joint1, joint2]   # read-only
    mode: joint                     # wrench | joint | cartesian (switchable at runtime)
    gravity_compensation: true      # add g(q) in wrench and cartesian modes
    kp: [100.0, 50.0]               # N m/rad, joint PD (joint mode and pose hold)
    kd: [25.0, 6.0]                 # N m s/rad
    max_joint_velocity: 1.0         # rad/s, peak joint speed of a joint-mode move
    min_move_duration: 0.2          # s, shortest joint-mode move
    cartesian_stiffness: [200.0, 200.0]   # N/m, impedance [Kx, Ky]
    cartesian_damping: [20.0, 20.0]       # N s/m, impedance [Dx, Dy]
    max_effort: [50.0, 25.0]        # N m, command clamp (<= tau1_max, tau2_max)
    target_timeout: 0.5             # s (sim): stale target stamps; wrench stream timeout
    max_target_lead: 10.0           # s (sim): target stamps further ahead are rejected
    state_timeout: 0.5              # s (wall): warn when joint states stop
