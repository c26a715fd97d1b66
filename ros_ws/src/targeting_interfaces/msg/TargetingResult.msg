# The outcome of one IterativeTargeting or AlignTrajectory goal, published on /targeting/result when the goal
# reaches a terminal state, so that recordings hold every result (action results are not
# recorded by bag recorders).

std_msgs/Header header                   # stamp: time the goal ended; frame_id "localizer"
string goal_id                           # UUID of the goal (hex), as in TargetingIteration
uint8 status                             # IterativeTargeting.Result status constant
string status_name                       # its name, e.g. "CONVERGED"
string message
uint32 iterations                        # corrective moves made
float64 translation_error_mm             # final error as the tracker saw it [mm]
float64 rotation_error_deg               # [deg]
float64 translation_tolerance_mm         # tolerances in force [mm]
float64 rotation_tolerance_deg           # [deg]
float64 gain
float64 injected_calibration_error_deg   # N^theta injected into X_hat [deg]
float64[3] injected_calibration_error_axis
geometry_msgs/PoseStamped target         # loc_T_target
float64 duration                         # wall time of the goal [s]
float64 translation_error_bound_mm       # upper confidence bounds of the final errors [mm]
float64 rotation_error_bound_deg         # [deg]
float64 confidence                       # both true errors are within their bounds with this probability
uint32 samples                           # tracker frames in the final measurement
uint32 frames                            # tracker frames over the whole goal
uint8 law                                # IterativeTargeting.Goal LAW_PAPER or LAW_ADAPTIVE, as run
float64 calibration_correction_deg       # rotation between the X_hat the goal started with and the one it ended with [deg]
string action                            # "iterative_targeting" or "align_trajectory"
string trajectory                        # AlignTrajectory: the plan trajectory's name; empty otherwise
geometry_msgs/PointStamped entry         # AlignTrajectory: the planned line, in the goal's frame [m]
geometry_msgs/PointStamped target_point
float64 entry_error_mm                   # AlignTrajectory: the result's line errors and their bounds
float64 target_error_mm
float64 angle_error_deg
float64 depth_error_mm
float64 entry_error_bound_mm
float64 target_error_bound_mm
float64 angle_error_bound_deg
float64 depth_error_bound_mm
float64 roll_deg                         # AlignTrajectory: the roll chosen about the guide axis [deg]
