#!/usr/bin/env bash
# `make mutation`: mutmut over the runtime's core modules, each exercised by its own test files.
# Runs in a scratch copy (mutmut writes mutants/ next to the sources); prints the survivors.
#   scripts/mutation.sh [OUT_DIR]      (default out/mutation; results in OUT_DIR/results.txt)
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$(pwd)
OUT=$(realpath -m "${1:-$REPO/out/mutation}")
mkdir -p "$OUT"
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
cp -r salsa_ros tests setup.py "$WORK"/
cat > "$WORK/setup.cfg" <<'CFG'
[tool:pytest]
testpaths = tests
markers =
    ros: starts real ROS 2 nodes as processes
    slow: longer than ~20 s

[mutmut]
source_paths=
    salsa_ros
# mutate only stability/local.py, risk.py, ew_metrics.py, monitor_core.py and kernel.py
do_not_mutate=
    salsa_ros/__init__.py
    salsa_ros/tools/analyze.py
    salsa_ros/tools/benchmark.py
    salsa_ros/ros/demo.py
    salsa_ros/runtime/detectors.py
    salsa_ros/tools/distill.py
    salsa_ros/tools/envs.py
    salsa_ros/tools/evaluate.py
    salsa_ros/tools/ew_benchmark.py
    salsa_ros/tools/ew_scenarios.py
    salsa_ros/tools/faults.py
    salsa_ros/tools/model.py
    salsa_ros/runtime/model_file.py
    salsa_ros/ros/nodes/__init__.py
    salsa_ros/ros/nodes/controller_node.py
    salsa_ros/ros/nodes/monitor_node.py
    salsa_ros/ros/nodes/sim_node.py
    salsa_ros/ros/recording.py
    salsa_ros/tools/sb3_salsa.py
    salsa_ros/runtime/stability/__init__.py
    salsa_ros/runtime/stability/floquet.py
    salsa_ros/runtime/stability/kreiss.py
    salsa_ros/runtime/stability/model_analysis.py
    salsa_ros/tools/train.py
pytest_add_cli_args_test_selection=
    tests/test_local_stability.py
    tests/test_risk.py
    tests/test_ew_metrics.py
    tests/test_monitor_core.py
    tests/test_kernel.py
    tests/test_lean_runtime.py
CFG
cd "$WORK"
export OMP_NUM_THREADS=1
"$REPO/.venv/bin/mutmut" run > "$OUT/run.log" 2>&1 || true
"$REPO/.venv/bin/mutmut" results > "$OUT/results.txt" 2>&1 || true
python3 - "$OUT" <<'PY'
import re, sys, pathlib
out = pathlib.Path(sys.argv[1])
log = (out / "run.log").read_text(errors="replace")
m = re.findall(r"(\d+)/(\d+)\s+🎉 (\d+) 🫥 (\d+)\s+⏰ (\d+)\s+🤔 (\d+)\s+🙁 (\d+)\s+🔇 (\d+)", log)
if m:
    done, total, killed, no_tests, timeout, suspicious, survived, skipped = map(int, m[-1])
    line = (f"mutants {total}: killed {killed}, survived {survived}, no tests {no_tests}, timeout {timeout}, "
            f"suspicious {suspicious}; killed share {killed / max(killed + survived + no_tests, 1):.1%}")
    print(line)
    (out / "summary.txt").write_text(line + "\n")
PY
echo "survivors: $OUT/results.txt"
