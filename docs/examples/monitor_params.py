# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Write one detector of a salsa-calibrate file as a monitor parameter file.

    python monitor_params.py calibration.yaml [--detector NAME] --out calibrated.yaml

salsa-calibrate prints these parameter lines; this writes them to a file to pass after your own one
(``--params-file point_mass.yaml --params-file calibrated.yaml``: the later file wins). The detector
defaults to the file's ``recommended_detector``.
"""
import argparse
import sys

import yaml


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("calibration")
    p.add_argument("--detector", default=None)
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    doc = yaml.safe_load(open(a.calibration))
    name = a.detector or doc["recommended_detector"]
    if name not in doc["detectors"]:
        print(f"monitor_params: error: {a.calibration} has no detector {name!r} ({sorted(doc['detectors'])})",
              file=sys.stderr)
        return 2
    d = doc["detectors"][name]
    flag = doc["flag"]
    params = {"calibration_file": a.calibration, "detector": name, "raise_threshold": float(d["threshold"]),
              "clear_threshold": float(d.get("clear_threshold", d["threshold"])),
              "raise_steps": int(d.get("raise_steps", flag["raise_steps"])),
              "clear_steps": int(d.get("clear_steps", flag["clear_steps"]))}
    with open(a.out, "w") as f:
        yaml.safe_dump({"/**/monitor": {"ros__parameters": params}}, f, sort_keys=False)
    print(f"{a.out}: {name} at threshold {params['raise_threshold']!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
