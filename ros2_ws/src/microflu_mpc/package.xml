<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>microflu_mpc</name>
  <version>0.1.0</version>
  <description>Model predictive flow controller (OSQP), PI baseline and setpoint profile player.</description>
  <maintainer email="microflu-dev@example.org">microflu developers</maintainer>
  <license>Apache-2.0</license>

  <!-- osqp and daqp have no key in the ROS rosdep database: rosdep/microflu.yaml -->
  <exec_depend>microflu_common</exec_depend>
  <exec_depend>microflu_plant</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-osqp-pip</exec_depend>
  <exec_depend>python3-daqp-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- the lint tests (test/test_lint.py): ament_flake8 / ament_pep257 settings -->
  <test_depend>python3-flake8</test_depend>
  <test_depend>pydocstyle</test_depend>
  <test_depend>python3-cvxpy-pip</test_depend>
  <test_depend>microflu_estimator</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
