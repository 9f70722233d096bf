#!/usr/bin/env bash
# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
# Build msg_defs (salsa_msgs) with colcon against the PyPI ROS 2 Jazzy wheels and
# install it into the venv prefix, so every venv Python can import salsa_msgs
# with no `source install/setup.bash`. See ../shared/ros2-on-pypi.md.
set -eo pipefail
cd "$(dirname "$0")/.."
VENV="$(pwd)/.venv"
PY="$VENV/bin/python"
INC=$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
NPINC=$("$PY" -c 'import numpy; print(numpy.get_include())')
# Defect 1: the wheels' CMake files name the Python of the container they were built in.
# (grep finds nothing once they are fixed: that is not an error on a rebuild.)
{ grep -rlE '/opt/python/cp311-cp311/(include/python3.11|lib/python3.11/site-packages/numpy/_core/include)' \
    "$VENV/share" --include='*.cmake' 2>/dev/null || true; } | while read -r f; do
  sed -i -e "s#/opt/python/cp311-cp311/include/python3.11#$INC#g" \
         -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$NPINC#g" "$f"
done
# Defect 2: the prefix paths must name the venv.
export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$VENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
export PATH="$VENV/bin:$PATH"
export VIRTUAL_ENV="$VENV"
"$VENV/bin/colcon" --log-base build/log build --base-paths msg_defs --build-base build/msgs \
    --install-base build/msgs_install --merge-install \
    --cmake-args -DPython3_EXECUTABLE="$PY" -DBUILD_TESTING=OFF -DCMAKE_INSTALL_PREFIX="$VENV"
# Install into the venv itself.
cmake --install build/msgs/salsa_msgs --prefix "$VENV" > /dev/null
"$PY" -c 'from salsa_msgs.msg import StabilityReport; print("salsa_msgs OK:", len(StabilityReport.get_fields_and_field_types()), "fields")'
