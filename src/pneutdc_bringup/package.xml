<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pneutdc_bringup</name>
  <version>0.2.0</version>
  <description>Bringing up the pneutdc graph: pneutdc-launch, the ROS 2 launch file, the demo, the graph parameter file, and tools that exercise a running graph (fault injection, CPU load).</description>
  <maintainer email="maintainers@pneutdc.invalid">pneutdc developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>pneutdc_common</exec_depend>
  <exec_depend>pneutdc_plant</exec_depend>
  <exec_depend>pneutdc_controller</exec_depend>
  <exec_depend>pneutdc_actuator</exec_depend>
  <exec_depend>pneutdc_analysis</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
