cmake_minimum_required(VERSION 3.8)
project(formation_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Adjacency.msg"
  "msg/FailureReport.msg"
  "msg/FaultEvent.msg"
  "msg/FdiIndex.msg"
  "msg/FdiIndexArray.msg"
  "msg/FormationStates.msg"
  "msg/LeaveNotice.msg"
  "msg/LockstepAck.msg"
  "msg/PodAnswers.msg"
  "msg/PodIndices.msg"
  "srv/InjectFailure.srv"
  "srv/LeaveFormation.srv"
  DEPENDENCIES builtin_interfaces geometry_msgs std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
