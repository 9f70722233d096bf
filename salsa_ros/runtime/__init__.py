# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The runtime: what runs beside the robot, on numpy and scipy only (no torch, no ROS).

* ``model_file``: reading and writing model files (schema-checked ``.npz``; loading never executes code);
* ``kernel``: the per-step kernel (A_t, eigenvalues, radii, predicted action, Jacobian, manifold gap);
* ``stability``: the stability maths (local, Kreiss, Floquet, model sweeps), batched over leading dimensions;
* ``risk``, ``detectors``: the risk flag and the early-warning detectors;
* ``monitor_core``: the monitor (``StabilityMonitor``: one observation evaluated, its counters and health);
* ``detector_choice``: which risk detector a monitor runs (by name) and whether it is calibrated;
* ``pipeline``: one pass per message through a monitor (``MonitorPipeline``: order, pairing waits, Kreiss);
* ``kreiss_executors``: Kreiss constants off the caller's thread (worker process, thread, automatic);
* ``recordings``: recording runs to MCAP / rosbag2 and reading them back (plain Python; the nodes record,
  the tools read; ``salsa_ros.ros.recording`` re-exports it).

Nothing here imports ``salsa_ros.tools`` or ``salsa_ros.ros`` (tests/test_layout.py checks it).
"""
