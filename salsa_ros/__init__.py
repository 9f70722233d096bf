"""salsa_ros: an online stability monitor for SALSA latent-action controllers.

The core (this package minus ``salsa_ros.nodes``) is plain Python on torch,
numpy and scipy and imports nothing from ROS.
"""
__version__ = "0.1.0"

from .model_file import ModelFileError, SalsaModel, load_model, save_model  # noqa: E402

__all__ = ["__version__", "load_model", "save_model", "SalsaModel", "ModelFileError"]
