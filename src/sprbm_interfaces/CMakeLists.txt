cmake_minimum_required(VERSION 3.8)
project(sprbm_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/MotorTorques.msg"
  "msg/JointTorque.msg"
  "msg/InboundRecursion.msg"
  "msg/OutboundRecursion.msg"
  "msg/ForwardRecursion.msg"
  "msg/MechanismState.msg"
  "msg/SubsystemParameters.msg"
  "msg/SubsystemSensors.msg"
  "msg/MotorMap.msg"
  "msg/ContactState.msg"
  DEPENDENCIES std_msgs sensor_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
