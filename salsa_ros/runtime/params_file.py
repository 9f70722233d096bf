# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""ROS 2 parameter files read without ROS: what a node called NAME gets from one.

The nodes pass these files to rcl (``--params-file``); the tools and benchmarks read the same files here
to run what ships (the monitor's model, plant, detector and levels) without starting a node.
"""
from __future__ import annotations


def node_params(path, node: str) -> dict:
    """Return the ``ros__parameters`` a params file gives a node called ``node`` (any namespace).

    The ``/**`` entry, then ``/**/<node>``, then ``<node>``, later ones winning,
    as rcl applies them.
    """
    import yaml
    with open(path) as fh:
        doc = yaml.safe_load(fh) or {}
    out = {}
    for key in ("/**", f"/**/{node}", node, f"/{node}"):
        out.update((doc.get(key) or {}).get("ros__parameters", {}))
    return out


def monitor_params_digest(path, node: str = "monitor") -> str:
    """Return a digest of the parameters a node gets from a params file: which configuration a figure is of."""
    import hashlib
    import json
    return hashlib.sha256(json.dumps(node_params(path, node), sort_keys=True).encode()).hexdigest()[:12]
