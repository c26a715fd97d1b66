# Parameters of /lwr_sim (the simulated KUKA LWR 4+). These are the node's built-in defaults;
# start it with them explicitly by
#   scripts/run lwr_sim lwr_sim --ros-args --params-file <share>/lwr_sim/config/lwr_sim.yaml
#
# Ready configuration (initial_joint_positions) in degrees: 0, -27.5, 0, 83, 0, -69.5, 0
# (elbow up, >= 37 deg from every joint limit). Its nominal forward kinematics, base_T_tcp:
#   position [m]  (0.5500016, 0.0000000, 0.4507235) in lwr_base
#   rotation      [[-1, 0, 0], [0, 1, 0], [0, 0, -1]]   flange z straight down, flange x along -x
#   quaternion    (x, y, z, w) = (0, 1, 0, 0);  roll-pitch-yaw (180, 0, 180) deg
lwr_sim:
  ros__parameters:
    time_scale: 1.0               # motion time multiplier: 1.0 real time, 0.01 for tests
    joint_state_rate: 100.0       # /joint_states [Hz]
    tcp_pose_rate: 100.0          # /lwr/tcp_pose and /lwr/ground_truth/tcp_pose [Hz]
    feedback_rate: 20.0           # MoveToPose feedback [Hz]
    initial_joint_positions: [0.0, -0.4799655442984406, 0.0, 1.4486232791552935, 0.0, -1.213003830136059, 0.0]
    velocity_scaling: 0.2         # fraction of the joint speed limits a motion may use
    min_motion_duration: 3.0      # [s] real time, before time_scale (a correction takes ~3 s)
    ik_limit_margin_deg: 1.0      # IK solutions stay this far inside the joint limits
    claim_lease_s: 3.0            # a claim on the arm (/lwr/claim_arm) lapses this long after its last renewal [s]
    joint_trajectory_controller:  # FollowJointTrajectory (README "FollowJointTrajectory")
      action_monitor_rate: 20.0   # feedback [Hz]
      update_rate: 100.0          # tolerance checks [Hz of trajectory time]
      tracking_delay: 0.005       # the arm follows the setpoint this late [s]
      constraints:
        stopped_velocity_tolerance: 0.01  # default goal velocity tolerance [rad/s]
        goal_time: 0.0            # default goal_time_tolerance [s] (0: no deadline)
        trajectory: 0.0           # default path position tolerance [rad] (0: unchecked)
        goal: 0.0                 # default goal position tolerance [rad] (0: unchecked)
    kinematic_error:
      seed: 7                     # draws the true robot's joint offsets / link errors
      position_mm: 1.18           # median true-vs-nominal flange position error (paper: 1.18 mm)
      orientation_deg: 0.95       # median true-vs-nominal flange orientation error (paper: 0.95 deg)
    repeatability_mm: 0.05        # +-3 sigma flange scatter of every executed motion (LWR 4+: +-0.05 mm)
    repeatability_seed: 11        # -1: a different scatter on every start
    urdf_path: ""                 # empty: the installed share/lwr_sim/urdf/lwr4plus.urdf
    serve_pose_interface: true    # false: no /lwr/move_to_pose, /lwr/check_reach, /lwr/claim_arm, /lwr/tcp_pose (robot_bridge serves them)
