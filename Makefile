# make test  - create .venv if needed, build msg_defs, run the test suite
# make demo  - sim + controller + monitor on the shipped Pendulum model: the alarm on a harmful and a harmless change
SHELL := /bin/bash
PY ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
# DDS stays on loopback for everything started from here.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export OMP_NUM_THREADS ?= 1

.PHONY: venv msgs test test-core demo bench mutation clean

venv: $(VENV)/.ready
$(VENV)/.ready: requirements.txt setup.py
	test -x $(VPY) || $(PY) -m venv $(VENV)
	# torch first, pinned: it resolves to the local CPU wheel.
	$(VPY) -m pip install -q torch==2.13.0
	$(VPY) -m pip install -q -r requirements.txt
	$(VPY) -m pip install -q --no-deps --no-build-isolation -e .
	touch $@

msgs: $(VENV)/.msgs
$(VENV)/.msgs: $(VENV)/.ready $(wildcard msg_defs/msg/*.msg) msg_defs/CMakeLists.txt msg_defs/package.xml scripts/build_msgs.sh
	bash scripts/build_msgs.sh
	touch $@

test: msgs
	$(VPY) -m pytest -q -ra tests

test-core: venv
	$(VPY) -m pytest -q -ra tests -m "not ros"

demo: msgs
	$(VPY) -m salsa_ros.ros.demo

bench: msgs
	$(VPY) bench/bench_core.py

mutation: venv
	$(VPY) -m pip install -q mutmut==3.10.0  # the version BENCHMARKS.md figures were made with
	bash scripts/mutation.sh

clean:
	rm -rf build install log $(VENV)
