# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Field paths into ROS messages (salsa_ros.ros.nodes.inputs): extraction, name lookup, errors."""
import doctest

import pytest

from salsa_ros.ros.nodes import StartupError, inputs


def test_doctest():
    assert doctest.testmod(inputs).failed == 0


def test_twist_and_whole_arrays():
    from geometry_msgs.msg import Twist
    from sensor_msgs.msg import JointState
    _, get = inputs.make_extractor("geometry_msgs/Twist", ["linear.x", "angular.z"])
    t = Twist()
    t.linear.x, t.angular.z = 0.5, -2.0
    assert get(t) == [0.5, -2.0]
    _, get = inputs.make_extractor("sensor_msgs/msg/JointState", ["position", "effort[-1]"])
    assert get(JointState(position=[1.0, 2.0], effort=[3.0, 4.0])) == [1.0, 2.0, 4.0]


def test_missing_entries_raise_input_path_error():
    from sensor_msgs.msg import JointState
    _, get = inputs.make_extractor("sensor_msgs/msg/JointState", ["position[2]"])
    with pytest.raises(inputs.InputPathError, match=r"index 2 out of range \(1 entries\)"):
        get(JointState(position=[1.0]))
    _, get = inputs.make_extractor("sensor_msgs/msg/JointState", ["position[elbow]"])
    with pytest.raises(inputs.InputPathError, match="no entry named 'elbow'"):
        get(JointState(name=["hip"], position=[1.0]))


@pytest.mark.parametrize("type_name, paths, match", [
    ("sensor_msgs/msg/JointState", ["header.stamp"], "ends at a message"),
    ("sensor_msgs/msg/JointState", ["name[0]"], "not a number|string"),
    ("sensor_msgs/msg/JointState", ["header.frame_id"], "string field"),
    ("geometry_msgs/msg/Twist", ["linear.x[0]"], "not an array"),
    ("geometry_msgs/msg/Twist", ["linear..x"], "cannot parse"),
    ("geometry_msgs/msg/Twist", [], "no field paths"),
    ("Twist", ["linear.x"], "pkg/msg/Type"),
])
def test_bad_paths_refused_at_start(type_name, paths, match):
    with pytest.raises(StartupError, match=match):
        inputs.make_extractor(type_name, paths)
