# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""``salsa-benchmark``: benchmark subcommands.

Usage::

    python -m salsa_ros.tools.benchmark early-warning [options]   (salsa_ros.tools.ew_benchmark)
"""
from __future__ import annotations

import sys
from typing import Sequence

SUBCOMMANDS = {"early-warning": ("salsa_ros.tools.ew_benchmark",
                                 "failure scenarios x detectors: recall, lead time, AUROC"),
               "harm": ("salsa_ros.tools.harm_benchmark",
                        "harmful and harmless changes x detectors: recall, lead, harmless alarms, FA per hour"),
               "harm-cartpole": ("salsa_ros.tools.harm_benchmark_cartpole",
                                 "the harm-aware benchmark on CartPole (failure: CartPole-v1's termination)"),
               "harm-lunarlander": ("salsa_ros.tools.harm_benchmark_lunarlander",
                                    "the harm-aware benchmark on LunarLander (failure: the env's crash or |x| >= 1)"),
               "harm-bipedalwalker": ("salsa_ros.tools.harm_benchmark_bipedalwalker",
                                      "the harm-aware benchmark on BipedalWalker (failure: the hull on the ground)")}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in SUBCOMMANDS:
        print("usage: salsa-benchmark {" + ",".join(SUBCOMMANDS) + "} [options]\n")
        for k, (_, h) in SUBCOMMANDS.items():
            print(f"  {k:16s} {h}")
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    import importlib
    mod = importlib.import_module(SUBCOMMANDS[argv[0]][0])
    return int(mod.main(argv[1:]) or 0)


if __name__ == "__main__":
    sys.exit(main())
