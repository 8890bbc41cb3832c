<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>formation_core</name>
  <version>0.2.0</version>
  <description>The ROS-free core of the UAV formation: vehicle model, graph, reference, linearisation, consensus, failure detection, lockstep, scenarios and the in-process run. numpy and PyYAML only, never rclpy.</description>
  <!-- catkin_pkg rejects an e-mail without a real-looking domain. -->
  <maintainer email="formation@example.org">Formation maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
