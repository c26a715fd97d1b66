cmake_minimum_required(VERSION 3.16)
project(targeting_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/DrfStatus.msg"
  "msg/TrackerStatus.msg"
  "msg/HandEyeCalibration.msg"
  "msg/TargetingIteration.msg"
  "msg/TargetingResult.msg"
  "msg/RegistrationResult.msg"
  "action/IterativeTargeting.action"
  "action/MoveToPose.action"
  "action/AutoCalibrate.action"
  "action/AlignTrajectory.action"
  "action/PivotCalibrate.action"
  "srv/AddSample.srv"
  "srv/ComputeCalibration.srv"
  "srv/SaveCalibration.srv"
  "srv/LoadCalibration.srv"
  "srv/CheckReach.srv"
  "srv/ClaimArm.srv"
  "srv/TouchFiducial.srv"
  "srv/ComputeRegistration.srv"
  DEPENDENCIES builtin_interfaces geometry_msgs std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
