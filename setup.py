# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""ament_python package; also installs with pip (`pip install -e .`)."""
import os
import sys
from glob import glob

from setuptools import Extension, find_packages, setup

package_name = "salsa_ros"

# The compiled one-row step (salsa_ros/runtime/_ckernel.c): Python's C API only, so it builds wherever
# Python.h and a C compiler are (pip install -e ., colcon build). optional=True: a failed build leaves the
# numpy kernel in charge instead of failing the install. SALSA_ROS_NO_EXT=1 skips it.
ext_modules = [] if os.environ.get("SALSA_ROS_NO_EXT") else [
    Extension("salsa_ros.runtime._ckernel", ["salsa_ros/runtime/_ckernel.c"], optional=True,
              extra_compile_args=[] if sys.platform == "win32" else ["-O3", "-std=c99", "-ffp-contract=fast"])]

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=["salsa_ros", "salsa_ros.*"]),
    package_data={"salsa_ros": ["models/*.npz", "models/*.json", "models/plants/*.npz"]},
    ext_modules=ext_modules,
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/config/train", glob("config/train/*.yaml")),
        ("share/" + package_name + "/config/sweeps", glob("config/sweeps/*.yaml")),
        ("share/" + package_name + "/launch", glob("launch/*.py")),
    ],
    # The monitor (runtime) needs numpy, scipy and pyyaml only; torch is for training and distillation.
    install_requires=["numpy", "scipy", "pyyaml"],
    extras_require={"train": ["torch", "gymnasium[box2d]", "stable-baselines3", "tqdm"],
                    "record": ["mcap-ros2-support", "rosbags"], "plot": ["matplotlib"],
                    "policies": ["onnxruntime"],
                    "mujoco": ["mujoco", "gymnasium[mujoco]"], "sweep": ["ray"]},
    zip_safe=False,
    maintainer="salsa_ros developers",
    maintainer_email="salsa-ros@example.com",
    description="Online stability monitor for SALSA latent-action learned controllers",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "monitor = salsa_ros.ros.nodes.monitor_node:main",
            "managed_monitor = salsa_ros.ros.nodes.managed_monitor_node:main",
            "multi_monitor = salsa_ros.ros.nodes.multi_monitor_node:main",
            "sim = salsa_ros.ros.nodes.sim_node:main",
            "controller = salsa_ros.ros.nodes.controller_node:main",
            "salsa-train = salsa_ros.tools.train:main",
            "salsa-eval = salsa_ros.tools.evaluate:main",
            "salsa-distill = salsa_ros.tools.distill:main",
            "salsa-benchmark = salsa_ros.tools.benchmark:main",
            "salsa-analyze = salsa_ros.tools.analyze:main",
            "salsa-calibrate = salsa_ros.tools.calibrate:main",
            "salsa-convert-model = salsa_ros.runtime.model_file:convert_main",
            "salsa-fit-plant = salsa_ros.tools.fit_plant:main",
            "salsa-sweep = salsa_ros.tools.sweep:main",
        ],
    },
)
