"""Launch sim, controller and monitor with one parameter file (real ROS 2 installs only).

    ros2 launch salsa_ros salsa_monitor.launch.py
    ros2 launch salsa_ros salsa_monitor.launch.py params_file:=/path/cartpole.yaml model_file:=/path/model.npz

DDS discovery is kept on this host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) unless
discovery_range:=SUBNET is given.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node


def generate_launch_description():
    share = get_package_share_directory("salsa_ros")
    params_file = LaunchConfiguration("params_file")
    model_file = LaunchConfiguration("model_file")
    overrides = [{"model_file": model_file}]
    with_model = PythonExpression(["'", model_file, "' != ''"])
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=os.path.join(share, "config", "pendulum.yaml"),
                              description="Parameter file keyed by node name (sim, controller, monitor)."),
        DeclareLaunchArgument("model_file", default_value="",
                              description="Model file for controller and monitor (overrides the params file)."),
        DeclareLaunchArgument("discovery_range", default_value="LOCALHOST",
                              description="ROS_AUTOMATIC_DISCOVERY_RANGE for the nodes."),
        SetEnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", LaunchConfiguration("discovery_range")),
        # controller and monitor: the params file alone, or with model_file overridden when given.
        Node(package="salsa_ros", executable="sim", name="sim", output="screen", parameters=[params_file]),
        Node(package="salsa_ros", executable="controller", name="controller", output="screen",
             parameters=[params_file], condition=IfCondition(PythonExpression(["not ", with_model]))),
        Node(package="salsa_ros", executable="controller", name="controller", output="screen",
             parameters=[params_file] + overrides, condition=IfCondition(with_model)),
        Node(package="salsa_ros", executable="monitor", name="monitor", output="screen",
             parameters=[params_file], condition=IfCondition(PythonExpression(["not ", with_model]))),
        Node(package="salsa_ros", executable="monitor", name="monitor", output="screen",
             parameters=[params_file] + overrides, condition=IfCondition(with_model)),
    ])
