<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>microflu_mpc</name>
  <version>0.1.0</version>
  <description>Model predictive flow controller (OSQP), PI baseline and setpoint profile player.</description>
  <maintainer email="microflu-dev@example.org">microflu developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>microflu_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>microflu_plant</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-osqp</exec_depend>
  <exec_depend>python3-daqp</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- test-only: the independent QP solution (CVXPY + Clarabel) and the closed loop -->
  <test_depend>python3-cvxpy</test_depend>
  <test_depend>microflu_estimator</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
