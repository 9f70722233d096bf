<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>salsa_ros</name>
  <version>0.1.0</version>
  <description>Online stability monitor for SALSA latent-action learned controllers: publishes the spectral radius of the latent propagator I + A_t, oscillation, a risk flag and diagnostics.</description>
  <maintainer email="salsa-ros@example.com">salsa_ros developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>salsa_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- launch/salsa_monitor.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- record_path (monitor, sim) and the recordings' readers: MCAP files, rosbag2 bag directories.
       PyPI-only packages, named by rosdep's pip convention python3-<name>-pip (mcap-ros2-support:
       ros/rosdistro#36081, rosbags: #37795); not resolved with rosdep here (no rosdep on the
       development machines). Without them the nodes refuse record_path in one line. -->
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-mcap-ros2-support-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- the sim node's environments (gymnasium, ros/rosdistro#37334) and the demo's figure -->
  <exec_depend>python3-gymnasium-pip</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- torch (2.13.0) and stable-baselines3 are for training (pip, requirements.txt); the nodes do not
       import them (torch only to read a legacy .pt model file, on request). -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
