"""Launch sim, controller and monitor with one parameter file (real ROS 2 installs only).

    ros2 launch salsa_ros salsa_monitor.launch.py
    ros2 launch salsa_ros salsa_monitor.launch.py params_file:=/path/cartpole.yaml model_file:=/path/model.npz
    ros2 launch salsa_ros salsa_monitor.launch.py namespace:=robot1 use_sim_time:=true

``namespace`` moves every topic, parameter, service and diagnostics name of the three nodes
(the params files are keyed ``/**/<node>``); ``use_sim_time`` makes the sim publish /clock and
every node run on it (the monitor's staleness stays on a steady clock). DDS discovery is kept on
this host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) unless discovery_range:=SUBNET is given.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description():
    share = get_package_share_directory("salsa_ros")
    params_file = LaunchConfiguration("params_file")
    model_file = LaunchConfiguration("model_file")
    namespace = LaunchConfiguration("namespace")
    sim_time = ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool)
    common = {"use_sim_time": sim_time}
    with_model = PythonExpression(["'", model_file, "' != ''"])
    without_model = IfCondition(PythonExpression(["not ", with_model]))

    def model_node(executable):
        # the params file alone, or with model_file overridden when one is given
        return [Node(package="salsa_ros", executable=executable, name=executable, namespace=namespace,
                     output="screen", parameters=[params_file, common], condition=without_model),
                Node(package="salsa_ros", executable=executable, name=executable, namespace=namespace,
                     output="screen", parameters=[params_file, common, {"model_file": model_file}],
                     condition=IfCondition(with_model))]

    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=os.path.join(share, "config", "pendulum.yaml"),
                              description="Parameter file keyed /**/<node> (sim, controller, monitor)."),
        DeclareLaunchArgument("model_file", default_value="",
                              description="Model file for controller and monitor (overrides the params file)."),
        DeclareLaunchArgument("namespace", default_value="",
                              description="Namespace of the three nodes, e.g. robot1 (topics: /robot1/salsa/...)."),
        DeclareLaunchArgument("use_sim_time", default_value="false",
                              description="The sim publishes /clock and all three nodes use it."),
        DeclareLaunchArgument("discovery_range", default_value="LOCALHOST",
                              description="ROS_AUTOMATIC_DISCOVERY_RANGE for the nodes."),
        SetEnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", LaunchConfiguration("discovery_range")),
        Node(package="salsa_ros", executable="sim", name="sim", namespace=namespace, output="screen",
             parameters=[params_file, common, {"publish_clock": sim_time}]),
        *model_node("controller"),
        *model_node("monitor"),
    ])
