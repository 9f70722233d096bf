# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Recording runs to MCAP and reading them back: re-exported from ``salsa_ros.runtime.recordings``.

The recorder and the reader are plain Python (no rclpy), so they live in the runtime, where the tools
(salsa-analyze, salsa-calibrate) read recordings without importing from ``salsa_ros.ros``. This module
keeps the old import path working for the nodes and for user code.
"""
from salsa_ros.runtime.recordings import (EPISODE_EVENT_MSG, EPISODE_EVENTS, MSG_DEFS, STABILITY_REPORT_MSG,
                                          TOPICS, RecordingError, RunData, RunRecorder, free_path, list_topics,
                                          now_ns, parse_index, read_run, typestore_with_salsa_msgs)

__all__ = ["RunRecorder", "RunData", "RecordingError", "read_run", "list_topics", "MSG_DEFS", "TOPICS",
           "EPISODE_EVENTS", "typestore_with_salsa_msgs", "parse_index", "free_path", "now_ns",
           "STABILITY_REPORT_MSG", "EPISODE_EVENT_MSG"]
