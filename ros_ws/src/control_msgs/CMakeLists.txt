cmake_minimum_required(VERSION 3.10)

project(control_msgs)

find_package(ament_cmake REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)

# The upstream package's subset that FollowJointTrajectory needs (see README.md).
set(msg_files
  msg/JointComponentTolerance.msg
  msg/JointTolerance.msg
)

set(action_files
  action/FollowJointTrajectory.action
)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${action_files}
  ${msg_files}
  DEPENDENCIES
    builtin_interfaces
    std_msgs
    trajectory_msgs
)
ament_export_dependencies(rosidl_default_runtime)
ament_package()
