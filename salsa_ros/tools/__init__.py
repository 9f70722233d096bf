"""The offline tools: training, environments, evaluation, distillation, benchmarks and figures.

Training (SB3), environments, evaluation, distillation, the early-warning benchmark and analysis figures.
They use torch, gymnasium and SB3, and import the runtime (never the reverse).
"""
