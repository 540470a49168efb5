<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pam_control</name>
  <version>0.1.0</version>
  <description>Adaptive backstepping control of a pneumatic-muscle (PAM) joint with input saturation: plant simulator, controller and reference nodes, offline simulator, rosbag2 tools.</description>
  <maintainer email="pam_control@example.invalid">pam_control developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <!-- optional at run time: the offline simulator's compiled path (pam_control[fast]); without
       it the pure path runs, and says so -->
  <exec_depend>python3-numba</exec_depend>
  <!-- rosbags is on PyPI only: rosdep installs it with pip -->
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-xdist</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- dask and distributed (pam-montecarlo's optional cluster, the [dask] extra) have no rosdep
       key: pip install "pam_control[dask]"; the tests that need them skip without them -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
