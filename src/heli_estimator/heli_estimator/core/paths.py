"""Where the estimator's packaged resources live (``models/`` checkpoints, ``data/`` identification sets).

Installed (colcon): ``share/heli_estimator/<name>`` found through the ament index. From a source checkout:
``src/heli_estimator/<name>`` next to the Python package.
"""
from __future__ import annotations

from pathlib import Path

PACKAGE_NAME = "heli_estimator"
SOURCE_PACKAGE_DIR = Path(__file__).resolve().parents[2]  # src/heli_estimator


def source_resource_dir(name: str) -> Path:
    return SOURCE_PACKAGE_DIR / name


def package_resource_dir(name: str) -> Path:
    """``share/heli_estimator/<name>`` if the package is installed and has it, else the source tree path
    (returned even if it does not exist yet, so that callers can report or create it)."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:  # no ament index (plain venv): source tree
        return source_resource_dir(name)
    try:
        share = Path(get_package_share_directory(PACKAGE_NAME)) / name
    except (PackageNotFoundError, OSError):  # not installed, or AMENT_PREFIX_PATH unset
        return source_resource_dir(name)
    return share if share.is_dir() else source_resource_dir(name)


def default_model_dir() -> Path:
    """Directory of the default checkpoints (cnn_theta.pt, cnn_psi.pt, mlp_*.pt, dnn_*.pt)."""
    return package_resource_dir("models")
