# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The offline tools: training, environments, evaluation, distillation, benchmarks and figures.

Training (SB3), environments, evaluation, distillation, the early-warning benchmark and analysis figures.
They use torch, gymnasium and SB3, and import the runtime (never the reverse).
"""
