#!/usr/bin/env bash
# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
# `make mutation`: mutmut over the runtime's core modules, each exercised by its own test files.
# Runs in a scratch copy (mutmut writes mutants/ next to the sources); prints the survivors.
#   scripts/mutation.sh [OUT_DIR]      (default out/mutation; results in OUT_DIR/results.txt)
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$(pwd)
OUT=$(realpath -m "${1:-$REPO/out/mutation}")
mkdir -p "$OUT"
WORK=$(mktemp -d)
# KEEP_WORK=1 keeps the scratch copy (its mutants/ lets `mutmut show NAME` print a survivor's diff there)
if [ -z "${KEEP_WORK:-}" ]; then trap 'rm -rf "$WORK"' EXIT; else echo "scratch copy kept: $WORK"; fi
cp -r salsa_ros tests config setup.py "$WORK"/
# mutate only these; every other module of the package is listed in do_not_mutate (computed, so a new
# file is never mutated by accident)
# (MUTATION_TARGETS="salsa_ros/runtime/monitor_core.py" re-runs one module; the figure in BENCHMARKS.md is all five,
# when pipeline.py and detector_choice.py were still part of monitor_core.py)
TARGETS=${MUTATION_TARGETS:-"salsa_ros/runtime/stability/local.py salsa_ros/runtime/risk.py salsa_ros/tools/ew_metrics.py
salsa_ros/runtime/monitor_core.py salsa_ros/runtime/pipeline.py salsa_ros/runtime/detector_choice.py
salsa_ros/runtime/kernel.py"}
{
  cat <<'CFG'
[tool:pytest]
testpaths = tests
markers =
    ros: starts real ROS 2 nodes as processes
    slow: longer than ~20 s

[mutmut]
source_paths=
    salsa_ros
do_not_mutate=
CFG
  for f in $(find salsa_ros -name '*.py' | sort); do
    case " $(echo $TARGETS) " in *" $f "*) ;; *) echo "    $f" ;; esac
  done
  cat <<'CFG'
also_copy=
    config
pytest_add_cli_args_test_selection=
    tests/test_local_stability.py
    tests/test_risk.py
    tests/test_ew_metrics.py
    tests/test_monitor_core.py
    tests/test_monitor_core_kreiss_paths.py
    tests/test_monitor_core_pairing.py
    tests/test_monitor_core_observation.py
    tests/test_kernel.py
    tests/test_lean_runtime.py
CFG
} > "$WORK/setup.cfg"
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
