cmake_minimum_required(VERSION 3.16)
project(control_msgs)

# The subset of control_msgs that a FollowJointTrajectory client and server need; built
# only where no system control_msgs exists (interfaces/build.py), never by colcon.
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(action_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(std_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "action/FollowJointTrajectory.action"
  "msg/JointComponentTolerance.msg"
  "msg/JointTolerance.msg"
  "msg/JointTrajectoryControllerState.msg"
  DEPENDENCIES action_msgs builtin_interfaces geometry_msgs std_msgs trajectory_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
