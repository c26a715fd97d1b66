# The bridged graph with no simulator (DESIGN.md §11): a KUKA LBR under lbr_fri_ros2_stack and an
# optical tracker behind a PlusServer. For `scripts/bringup --config` on the lab's machine, after
# the arm's driver and the PlusServer are up (README "On real hardware"). NOT RUN ON HARDWARE HERE:
# every value below is the documented default of lbr_fri_ros2_stack and PLUS; check them on yours.
#
# No node publishes /lwr/ground_truth/tcp_pose: accuracy is judged with the tracker (the truth
# check of scripts/plan needs the simulator). Motions run in real time.

bringup:
  ros__parameters:
    nodes: [robot_bridge, igtl_tracker, calibration, registration, targeting, igtl_server]

# lbr_fri_ros2_stack (jazzy): its joint_trajectory_controller in the /lbr namespace.
robot_bridge:
  ros__parameters:
    trajectory_action: /lbr/joint_trajectory_controller/follow_joint_trajectory
    joint_names: [lbr_A1, lbr_A2, lbr_A3, lbr_A4, lbr_A5, lbr_A6, lbr_A7]
    base_link: lbr_link_0
    tip_link: lbr_link_ee
    joint_states_topic: /lbr/joint_states
    robot_description_topic: /lbr/robot_description
    time_scale: 1.0
    velocity_scaling: 0.2
    min_motion_duration: 3.0

# A PlusServer on this machine, PLUS's default port, the transform names of the README's device set.
igtl_tracker:
  ros__parameters:
    host: 127.0.0.1
    port: 18944
    transform_names: [base_drf=BaseToTracker, tool=ToolToTracker, patient_drf=PatientToTracker,
                      pointer=PointerToTracker]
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

recorder:
  ros__parameters:
    output_dir: bags
