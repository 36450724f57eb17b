"""Test configuration: the workspace packages are importable from the source tree (pure-core tests need no
sourced overlay), and graph tests are marked so `make test-core` can skip them."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("src/heli_common", "src/heli_plant", "src/heli_estimator", "src/heli_controller",
            "src/heli_analysis", "bringup"):
    path = str(ROOT / pkg)
    if path not in sys.path:
        sys.path.insert(0, path)


def pytest_configure(config):
    config.addinivalue_line("markers", "graph: starts a ROS 2 graph (processes, DDS)")


@pytest.fixture
def repo_root() -> Path:
    return ROOT
