# One iteration of the iterative targeting loop, mirrored from the action feedback on the
# plain topic /targeting/iteration so that recordings hold the whole history.

std_msgs/Header header                      # stamp: time of the measurement; frame_id "localizer"
string goal_id                              # UUID of the IterativeTargeting goal (hex)
uint32 iteration                            # j: 0 is the measurement before the first correction
float64 translation_error_mm                # |translation(R_j)| [mm]
float64 rotation_error_deg                  # angle(R_j) [deg]
geometry_msgs/PoseStamped target            # loc_T_target, frame_id "localizer" [m]
geometry_msgs/PoseStamped measured_tool_pose  # loc_T_tool_j (averaged), frame_id "localizer" [m]
geometry_msgs/PoseStamped reported_tcp_pose   # base_T_tcp_j as the robot reported it, frame_id "lwr_base" [m]
geometry_msgs/PoseStamped commanded_tcp_pose  # base_T_tcp_{j+1} commanded, frame_id "lwr_base"; equals reported when none
bool clamped                                # the correction was clamped to the safety limits
float64 injected_calibration_error_deg      # N^theta injected into X_hat for this goal [deg]
float64 gain                                # k used for the correction
float64 tool_samples_spread_mm              # RMS spread of the averaged tool poses [mm]
uint32 samples                              # tracker frames in measurement j
float64 translation_error_bound_mm          # upper confidence bound of translation_error_mm [mm]
float64 rotation_error_bound_deg            # upper confidence bound of rotation_error_deg [deg]
float64 translation_error_lower_mm          # lower confidence bound [mm]
float64 rotation_error_lower_deg            # lower confidence bound [deg]
float64 confidence                          # the goal's confidence
float64 measure_time                        # wall time of measurement j: waiting for the robot to settle and for fresh tool poses [s]
float64 move_time                           # wall time of the move that preceded measurement j, request to result [s]; 0 for j = 0
float64 motion_duration                     # motion time the robot reported for that move [s]
uint8 law                                   # IterativeTargeting.Goal LAW_PAPER or LAW_ADAPTIVE
float64 calibration_correction_deg          # rotation of the current X_hat from the goal's first [deg]
geometry_msgs/Pose hand_eye_estimate        # tcp_T_tool_hat: the X_hat this iteration's correction used [m]
string action                               # "iterative_targeting" or "align_trajectory"
float64 entry_error_mm                      # AlignTrajectory: the line errors of measurement j
float64 target_error_mm
float64 angle_error_deg
float64 depth_error_mm
float64 roll_deg                            # AlignTrajectory: the roll chosen for this iteration [deg]
