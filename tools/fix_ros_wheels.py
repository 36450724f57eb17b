#!/usr/bin/env python3
"""Make the ROS 2 Jazzy PyPI wheels usable for building interface packages, confined to this venv.

The wheels were built in a manylinux container; their CMake export files for the Python generator name
``/opt/python/cp311-cp311/include/python3.11`` and that container's numpy include dir. We rewrite those two
paths, in files under ``<venv>/share`` only, to this interpreter's include dir and this venv's numpy include
dir (fix 3 of docs/ros2_from_pip.md). Idempotent: files already fixed are left alone.
"""

from __future__ import annotations

import glob
import os
import sys
import sysconfig

import numpy

BUILD_PYTHON_INCLUDE = "/opt/python/cp311-cp311/include/python3.11"
BUILD_NUMPY_INCLUDE = "/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"
EXPORT_GLOB = "share/*/cmake/export_*__rosidl_generator_pyExport.cmake"


def main() -> int:
    prefix = sys.prefix
    python_include = sysconfig.get_paths()["include"]
    numpy_include = numpy.get_include()
    files = sorted(glob.glob(os.path.join(prefix, EXPORT_GLOB)))
    if not files:
        print(
            f"fix_ros_wheels: no generator export files under {prefix}/share; are the ROS wheels installed?",
            file=sys.stderr,
        )
        return 1
    changed = 0
    for path in files:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
        new = text.replace(BUILD_NUMPY_INCLUDE, numpy_include).replace(BUILD_PYTHON_INCLUDE, python_include)
        if new != text:
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(new)
            changed += 1
    print(f"fix_ros_wheels: {changed} of {len(files)} generator export files rewritten")
    return 0


if __name__ == "__main__":
    sys.exit(main())
