# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The ROS layer: the thin nodes, recording runs to bags, and the demo.

``nodes``: monitor, managed monitor, sim, controller; ``recording``: runs to MCAP / rosbag2; ``demo``.
The nodes convert messages, call the runtime once per message and publish.
"""
