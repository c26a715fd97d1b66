# The default tool's manufacturer data (targeting_core.line.load_tool_definition).
#
# tool_T_tip: the guide's tip in the tool (DRF) frame, x y z [m] qx qy qz qw; its z axis is the
#   guide axis. The default guide is coaxial with the robot flange, its tip 0.16 m beyond it
#   (machined with the DRF mount: the default scene's true tool carries exactly this guide).
# drf_normal: the DRF's marker-plane normal (the markers' emission axis) in the tool frame.
tool_T_tip: [-0.000574175, -0.079412047, -0.122651527, 0.579832009976, 0.577042810694, -0.328765032882, 0.471942780417]
drf_normal: [0.0, 0.0, 1.0]
