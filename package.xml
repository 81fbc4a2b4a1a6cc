<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>prs3_ros</name>
  <version>0.1.0</version>
  <description>
    Kinematics, parasitic-motion compensation and jerk-limited slider trajectories for the 3-PRS parallel
    spindle head of a five-axis CNC machine: a pure-numpy kinematics library, an rclpy node, an analysis CLI
    and a mock CNC command stream.
  </description>
  <maintainer email="dev@prs3-ros.invalid">prs3_ros developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- prs3-analyze: the paper's exact maxima and its figures -->
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- ruckig: from PyPI into a venv (README); rosdep key python3-ruckig-pip where defined -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- rviz:=true in the launch file -->
  <exec_depend>rviz2</exec_depend>
  <!-- prs3_linuxcnc and linuxcnc.launch.py: LinuxCNC 2.9 (apt: linuxcnc-uspace; no rosdep key),
       optional: without it they refuse with the reason and their tests skip -->

  <test_depend>ament_copyright</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>launch_testing</test_depend>
  <test_depend>launch_testing_ros</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>ros2cli</test_depend>
  <test_depend>ros2lifecycle</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
