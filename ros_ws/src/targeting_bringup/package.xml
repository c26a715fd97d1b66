<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>targeting_bringup</name>
  <version>0.1.0</version>
  <description>Scene and node configurations, the process launcher, the goal client, the demo and the robustness experiment through the graph.</description>
  <maintainer email="maintainers@keyhole-targeting.invalid">keyhole-targeting maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>targeting_interfaces</exec_depend>
  <exec_depend>targeting_core</exec_depend>
  <exec_depend>targeting_study</exec_depend>
  <exec_depend>tracker_sim</exec_depend>
  <exec_depend>lwr_sim</exec_depend>
  <exec_depend>calibration</exec_depend>
  <exec_depend>registration</exec_depend>
  <exec_depend>targeting_bag</exec_depend>
  <exec_depend>robot_bridge</exec_depend>
  <exec_depend>igtl_bridge</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>python3-jsonschema</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>rclpy</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
