cmake_minimum_required(VERSION 3.8)
project(sprbm_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)

# tools/build_interfaces.sh builds the messages for the venv's Python only: the C type supports and
# the Python bindings, not the C++ ones (about half the build's CPU); a colcon workspace builds all.
if(SPRBM_INTERFACES_PYTHON_ONLY)
  list(FILTER AMENT_EXTENSIONS_rosidl_generate_idl_interfaces EXCLUDE
       REGEX "^rosidl_(generator|typesupport|typesupport_fastrtps|typesupport_introspection)_cpp:")
endif()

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
