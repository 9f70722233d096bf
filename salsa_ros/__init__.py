# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""salsa_ros: an online stability monitor for SALSA latent-action controllers.

The runtime (model-file reading, the per-step kernel, stability maths,
detectors, the monitor core) is plain Python on numpy and scipy: it imports
neither torch nor ROS. Training, distillation and the SB3 integration use torch.
"""
__version__ = "0.1.0"

from salsa_ros.runtime.model_file import ModelFileError, SalsaModel, load_model, save_model  # noqa: E402

__all__ = ["__version__", "load_model", "save_model", "SalsaModel", "ModelFileError"]
