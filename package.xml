<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fwfr_takeoff</name>
  <version>0.2.0</version>
  <description>
    Stabilization of a flapping-wing robot on a branch before take-off: an underactuated
    n-link chain balanced by a GPI-observer ADRC, an LQR or a delay-aware LQG on the leg and
    partial feedback linearization of the body and arm, with a software-in-the-loop plant,
    MCAP recording and analysis tools.
  </description>
  <maintainer email="fwfr-takeoff@users.noreply.github.com">fwfr_takeoff developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key below is a ROS package or a key of rosdistro's rosdep/python.yaml.
       The Python packages mcap and rosbags have no rosdep key: pip installs them
       (`pip install mcap rosbags`, or `pip install .`, which reads setup.py). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <!-- foxglove-sdk (the foxglove_live node) comes from PyPI: it has no rosdep key -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>urdfdom_py</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
