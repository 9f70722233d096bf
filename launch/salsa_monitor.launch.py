# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Launch the stability monitor beside a control stack, or the whole demo loop (real ROS 2 installs only).

    ros2 launch salsa_ros salsa_monitor.launch.py model_file:=/path/model.npz      # the monitor alone
    ros2 launch salsa_ros salsa_monitor.launch.py managed:=true                     # a lifecycle monitor
    ros2 launch salsa_ros salsa_monitor.launch.py mode:=demo                        # sim + controller + monitor
    ros2 launch salsa_ros salsa_monitor.launch.py mode:=demo sim_mode:=realtime use_sim_time:=true
    ros2 launch salsa_ros salsa_monitor.launch.py namespace:=robot1 params_file:=/path/cartpole.yaml

``mode``: ``monitor`` (default: the monitor alone, for use beside a real stack that publishes the
observation and action topics) or ``demo`` (also the gym sim and the SALSA controller). ``managed:=true``
starts ``managed_monitor`` (lifecycle: configure and activate it with ``ros2 lifecycle set``) instead of
``monitor``. ``use_sim_time:=true``: every node runs on /clock; in demo mode the sim publishes it (its own
timers stay on the steady clock, so a realtime sim is not waiting for itself); beside a real stack the
stack (or ``ros2 bag play --clock``) must. ``namespace`` moves every topic, parameter, service and
diagnostics name (the params files are keyed ``/**/<node>``). DDS discovery is left as the user's
environment sets it (ROS_AUTOMATIC_DISCOVERY_RANGE, ROS_STATIC_PEERS).

Every argument reaches the nodes as a parameter value, never through a Python expression, so a path
with quotes or spaces is passed as it is. ``node_plan`` is the decision as plain Python (tested without
``launch``: tests/test_launch_file.py).
"""
import os

MODES = ("monitor", "demo")
SIM_MODES = ("lockstep", "realtime")


def _flag(value: str, name: str) -> bool:
    v = str(value).strip().lower()
    if v not in ("true", "false", "1", "0", "yes", "no"):
        raise ValueError(f"launch argument {name} must be true or false, got {value!r}")
    return v in ("true", "1", "yes")


def node_plan(mode: str = "monitor", managed: str = "false", use_sim_time: str = "false", model_file: str = "",
              params_file: str = "", namespace: str = "", sim_mode: str = "") -> list:
    """Return the nodes to start as dicts (executable, name, namespace, parameters: a list of files and dicts).

    Raises ValueError with a one-line reason for an unknown ``mode``, ``sim_mode`` or a flag that is
    not true/false.
    """
    if mode not in MODES:
        raise ValueError(f"launch argument mode must be one of {' | '.join(MODES)}, got {mode!r}")
    if sim_mode and sim_mode not in SIM_MODES:
        raise ValueError(f"launch argument sim_mode must be one of {' | '.join(SIM_MODES)}, got {sim_mode!r}")
    sim_time = _flag(use_sim_time, "use_sim_time")
    common = {"use_sim_time": sim_time}
    files = [params_file] if params_file else []
    model = {"model_file": model_file} if model_file else {}
    monitor = "managed_monitor" if _flag(managed, "managed") else "monitor"
    # the node is named "monitor" either way: the params files' /**/monitor keys apply to both
    nodes = [dict(executable=monitor, name="monitor", namespace=namespace, parameters=[*files, common, model])]
    if mode == "demo":
        sim = {"publish_clock": sim_time, **({"mode": sim_mode} if sim_mode else {})}
        nodes = [dict(executable="sim", name="sim", namespace=namespace, parameters=[*files, common, sim]),
                 *nodes,  # started before the controller: the monitor is passive and misses what comes before
                 dict(executable="controller", name="controller", namespace=namespace,
                      parameters=[*files, common, model])]
    for n in nodes:
        n["parameters"] = [p for p in n["parameters"] if p != {}]
    return nodes


def generate_launch_description():
    from ament_index_python.packages import get_package_share_directory
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    share = get_package_share_directory("salsa_ros")
    names = ("mode", "managed", "use_sim_time", "model_file", "params_file", "namespace", "sim_mode")

    def make_nodes(context):
        # the values as strings, as given: no PythonExpression, so no quoting rules for the user to meet
        args = {n: LaunchConfiguration(n).perform(context) for n in names}
        return [Node(package="salsa_ros", output="screen", **spec) for spec in node_plan(**args)]

    return LaunchDescription([
        DeclareLaunchArgument("mode", default_value="monitor", choices=list(MODES),
                              description="monitor: the monitor alone, beside a real stack; demo: with the gym "
                                          "sim and the SALSA controller."),
        DeclareLaunchArgument("managed", default_value="false", choices=["true", "false"],
                              description="Start managed_monitor (lifecycle) instead of monitor."),
        DeclareLaunchArgument("params_file", default_value=os.path.join(share, "config", "pendulum.yaml"),
                              description="Parameter file keyed /**/<node> (monitor; sim and controller in demo)."),
        DeclareLaunchArgument("model_file", default_value="",
                              description="Model file for the monitor (and the controller); overrides the file's."),
        DeclareLaunchArgument("namespace", default_value="",
                              description="Namespace of the nodes, e.g. robot1 (topics: /robot1/salsa/...)."),
        DeclareLaunchArgument("use_sim_time", default_value="false", choices=["true", "false"],
                              description="Every node on /clock; in demo mode the sim publishes it."),
        DeclareLaunchArgument("sim_mode", default_value="",
                              description="Demo only: lockstep or realtime ('' = the params file's)."),
        OpaqueFunction(function=make_nodes),
    ])
