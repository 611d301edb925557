<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>microflu_fluigent_driver</name>
  <version>0.1.0</version>
  <description>Fluigent pressure controller and flow unit driver with a safety envelope.</description>
  <maintainer email="microflu-dev@example.org">microflu developers</maintainer>
  <license>Apache-2.0</license>

  <!-- the vendor's Fluigent SDK (module Fluigent.SDK, from Fluigent's fgt-SDK) is needed
       on the rig only; the tests use test/fake_sdk -->
  <exec_depend>microflu_common</exec_depend>
  <exec_depend>microflu_plant</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- the lint tests (test/test_lint.py): ament_flake8 / ament_pep257 settings -->
  <test_depend>python3-flake8</test_depend>
  <test_depend>pydocstyle</test_depend>
  <test_depend>python3-yaml</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
