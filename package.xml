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
  <!-- Keys as in ros/rosdistro rosdep/python.yaml (checked at 662921b, 2026-08-22); the PyPI-only ones
       resolve through pip. Not resolved with rosdep here (no rosdep on the development machines). -->
  <!-- record_path (monitor, sim) and the recordings' readers: MCAP files, rosbag2 bag directories.
       The key mcap-ros2-support (no python3- prefix) installs mcap with it. Without them the nodes
       refuse record_path in one line. -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- the sim node's environments and the figures (the demo's, salsa-analyze's) -->
  <exec_depend>python3-gymnasium-pip</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <!-- the tools (salsa-train, salsa-eval, salsa-distill, salsa-calibrate, ...; docs/own_system.md runs
       them) and the controller's policy_file (an SB3 zip, TorchScript or ONNX policy). torch: the
       development machines pin the CPU wheel 2.13.0 (requirements.txt). -->
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-stable-baselines3-pip</exec_depend>
  <exec_depend>python3-onnxruntime-pip</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
