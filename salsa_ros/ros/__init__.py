"""The ROS layer: the thin nodes, recording runs to bags, and the demo.

``nodes``: monitor, managed monitor, sim, controller; ``recording``: runs to MCAP / rosbag2; ``demo``.
The nodes convert messages, call the runtime once per message and publish.
"""
