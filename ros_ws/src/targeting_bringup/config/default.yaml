# The default scene's node parameters, one section per node (ROS 2 parameter file).
# scripts/bringup and make demo start every node with --params-file pointing here; copy it
# and pass --config to change the scene. Parameters not given keep the node's own default
# (each node logs all of them at start).
#
# Motions run 20x faster than real time (time_scale 0.05: a correction that takes ~3 s on
# the real LWR takes ~0.15 s here); set lwr_sim.time_scale to 1.0 for real time.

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

tracker_sim:
  ros__parameters:
    frame_rate_hz: 100.0
    seed: 1

calibration:
  ros__parameters:
    frames_per_sample: 20
    default_method: refined
    pose_count: 20

# The pointer is pivot-calibrated (scripts/register) before fiducials are touched: no
# pointer_tip_mm here.
registration:
  ros__parameters:
    pivot_duration_s: 5.0
    touch_duration_s: 1.0
    touch_settle_s: 0.2

# settle_samples, max_samples and confidence are left to the node's defaults: a measurement
# takes tracker frames from settle_samples (the minimum) up to max_samples until its confidence
# bounds decide the goal (CONVERGED, or correct now).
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
