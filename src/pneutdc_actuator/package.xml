<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pneutdc_actuator</name>
  <version>0.2.0</version>
  <description>Pressure-actuator compensator: inverse valve model feedforward plus PD feedback driving a proportional pneumatic valve, with its safety supervisor.</description>
  <maintainer email="maintainers@pneutdc.invalid">pneutdc developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>pneutdc_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
