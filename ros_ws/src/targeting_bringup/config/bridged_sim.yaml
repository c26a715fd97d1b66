# The default scene with the simulators reached only through the standard boundaries (DESIGN.md
# §11), for `scripts/bringup --config` (and `make demo`, the graph tests, `make bench --only
# bridged`):
#
#   /targeting --MoveToPose--> /robot_bridge --FollowJointTrajectory--> /lwr_sim (the arm)
#   /targeting <--/tracker/*-- /igtl_tracker <--OpenIGTLink (mm)-- /tracker_sim (a PLUS-like server)
#   /igtl_server --OpenIGTLink--> Slicer (the tool, the guide tip in image, the target)
#
# lwr_sim serves only /lwr/joint_trajectory_controller/follow_joint_trajectory, /joint_states and
# /robot_description (serve_pose_interface false) and still publishes /lwr/ground_truth/tcp_pose,
# which only tracker_sim and the evaluation read; tracker_sim publishes no tracker topic
# (publish_topics false), so the tracker topics come from /igtl_tracker alone. Every other
# section is default.yaml's.

# The launcher's section (no node has this name): the nodes this config runs.
bringup:
  ros__parameters:
    nodes: [lwr_sim, tracker_sim, robot_bridge, igtl_tracker, calibration, registration, targeting, igtl_server]

lwr_sim:
  ros__parameters:
    time_scale: 0.05
    joint_state_rate: 100.0
    tcp_pose_rate: 100.0
    kinematic_error:
      seed: 7
      position_mm: 1.18
      orientation_deg: 0.95
    repeatability_mm: 0.05
    serve_pose_interface: false

# The arm's defaults (lwr_sim's action, lwr_joint_1..7 from the URDF on /robot_description,
# lwr_base -> lwr_tcp). Motions are planned in real time (time_scale 1.0): lwr_sim plays
# trajectory time 20x faster, so a motion takes as long as in default.yaml.
robot_bridge:
  ros__parameters:
    trajectory_action: /lwr/joint_trajectory_controller/follow_joint_trajectory
    time_scale: 1.0
    velocity_scaling: 0.2
    min_motion_duration: 3.0

tracker_sim:
  ros__parameters:
    frame_rate_hz: 100.0
    seed: 1
    igtl_port: 18944
    publish_topics: false

# PLUS's default port and names (ToolToTracker, BaseToTracker, PatientToTracker, PointerToTracker).
igtl_tracker:
  ros__parameters:
    host: 127.0.0.1
    port: 18944
    stamp_source: message
    stale_after_s: 0.1

igtl_server:
  ros__parameters:
    port: 18945

calibration:
  ros__parameters:
    frames_per_sample: 20
    default_method: refined
    pose_count: 20

registration:
  ros__parameters:
    pivot_duration_s: 5.0
    touch_duration_s: 1.0
    touch_settle_s: 0.2

targeting:
  ros__parameters:
    tool_pose_timeout: 2.0
    max_correction_mm: 50.0
    max_correction_deg: 20.0
    injected_calibration_error_deg: 0.0
    injected_calibration_error_axis: [1.0, 1.0, 1.0]

recorder:
  ros__parameters:
    output_dir: bags
