# The current hand-eye / robot-world calibration (AX = YB), published transient-local on
# /calibration/hand_eye. Field names spell a_T_b in lower case (ROS field names must be).
# Convention: drf_T_tool_i = drf_T_base @ base_T_tcp_i @ tcp_T_tool.

std_msgs/Header header                  # stamp: time the calibration was computed
geometry_msgs/Pose tcp_t_tool           # X: pose of the tool DRF in the lwr_tcp (flange) frame [m]
geometry_msgs/Pose drf_t_base           # Y: pose of lwr_base in the base_drf frame [m]
string method                           # solver that produced it ("shah", "li", "refined", ...)
uint32 sample_count                     # samples used
uint32 rejected_count                   # samples rejected as outliers
float64 translation_rms_mm              # RMS translation residual over the samples [mm]
float64 rotation_rms_deg                # RMS rotation residual over the samples [deg]
float64 tcp_t_tool_translation_std_mm   # 1-sigma uncertainty of X's translation [mm]; NaN if unknown
float64 tcp_t_tool_rotation_std_deg     # 1-sigma uncertainty of X's rotation [deg]; NaN if unknown
float64 drf_t_base_translation_std_mm   # 1-sigma uncertainty of Y's translation [mm]; NaN if unknown
float64 drf_t_base_rotation_std_deg     # 1-sigma uncertainty of Y's rotation [deg]; NaN if unknown
float64 condition_score                 # conditioning of the pose set (1 = ideal, 0 = degenerate)
# The noise model the solution was weighted with: per-axis 1-sigma of one averaged sample in
# body frames, estimated from the residuals ("refined", noise_estimated) or as configured.
# NaN if unknown (a calibration loaded from a file).
bool noise_estimated
float64 tracker_noise_mm                # tool DRF pose (the relative pose's own), translation [mm]
float64 tracker_noise_deg               # tool DRF pose, rotation [deg]
float64 base_drf_noise_mm               # base DRF pose, translation [mm]
float64 base_drf_noise_deg              # base DRF pose, rotation [deg]
float64 robot_noise_mm                  # reported flange pose, translation [mm]
float64 robot_noise_deg                 # reported flange pose, rotation [deg]
float64 noise_scale                     # sqrt(chi2 / dof) under the configured model: ~1 when it is right
# Estimated over configured 1-sigma per noise block (inf: only the estimate has it; NaN: neither):
float64 translation_noise_scale         # every translation noise (tool DRF, base DRF, robot alike)
float64 tracker_rotation_noise_scale    # the tool DRF's rotation
float64 base_drf_rotation_noise_scale   # the base DRF's rotation, over its lever arm
float64 robot_rotation_noise_scale      # the flange's rotation, over X's lever arm
