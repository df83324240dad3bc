<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sprbm_control</name>
  <version>0.1.0</version>
  <description>Controllers of the paper's Sections IV-V: bus law, RFT, CFT, DFT, RPD, allocation (ROS-free core + controller nodes)</description>
  <maintainer email="sprbm@example.org">SPRBM maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sprbm_interfaces</exec_depend>
  <exec_depend>sprbm_sim</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
