"""The machine fingerprint a checkpoint records: what decides whether a retraining can be bitwise equal.

Training is seeded and runs on a fixed number of threads, so on one machine it is deterministic; on another
CPU the vectorised kernels (torch's CPU capability, the BLAS library's dispatch on the CPU model) round
differently, the last bits of the weights differ and early stopping can pick another step
(docs/decisions.md#training-reproducibility). :func:`machine_fingerprint` records

    torch_version, cpu_capability (torch.backends.cpu.get_cpu_capability()), blas, lapack (torch's build),
    threads (torch threads of the training), numpy_version, machine (platform.machine()), cpu_model

and :func:`fingerprint_differences` says why two fingerprints do not match ([] when they do). A checkpoint
without one (trained before fingerprints were recorded) matches nothing: its fingerprint is unknown.
"""

from __future__ import annotations

import platform
import re
from collections.abc import Mapping
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = ["FINGERPRINT_FIELDS", "describe_fingerprint", "fingerprint_differences", "machine_fingerprint"]

FINGERPRINT_FIELDS = (
    "torch_version",
    "cpu_capability",
    "blas",
    "lapack",
    "threads",
    "numpy_version",
    "machine",
    "cpu_model",
)
UNKNOWN = "unknown"


@cache
def _torch_build() -> tuple[str, str]:
    """BLAS and LAPACK of torch's build, e.g. ``mkl (Intel(R) oneAPI Math Kernel Library Version 2024.2-...)``."""
    config = torch.__config__.show()

    def setting(name: str) -> str:
        found = re.search(rf"{name}=([^,\s]+)", config)
        return found.group(1) if found else UNKNOWN

    blas, lapack = setting("BLAS_INFO"), setting("LAPACK_INFO")
    mkl = re.search(r"Math Kernel Library Version ([^\n]+)", config)
    if blas == "mkl" and mkl:
        blas = f"mkl {mkl.group(1).strip()}"
    return blas, lapack


@cache
def _cpu_model() -> str:
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        found = re.search(r"^model name\s*:\s*(.+)$", cpuinfo.read_text(encoding="utf-8", errors="replace"), re.M)
        if found:
            return found.group(1).strip()
    return platform.processor() or UNKNOWN


def machine_fingerprint(threads: int | None = None) -> dict[str, Any]:
    """This machine's fingerprint; ``threads``: the torch threads of the training (default: torch's now)."""
    blas, lapack = _torch_build()
    return {
        "torch_version": str(torch.__version__),
        "cpu_capability": str(torch.backends.cpu.get_cpu_capability()),
        "blas": blas,
        "lapack": lapack,
        "threads": int(torch.get_num_threads() if threads is None else threads),
        "numpy_version": str(np.__version__),
        "machine": platform.machine() or UNKNOWN,
        "cpu_model": _cpu_model(),
    }


def describe_fingerprint(fingerprint: Mapping[str, Any] | None) -> str:
    """One line, e.g. ``torch 2.13.0+cpu, AVX2, mkl ..., 1 thread(s), numpy 2.4.6, x86_64, AMD EPYC``."""
    if not fingerprint:
        return "unknown (trained before machine fingerprints were recorded)"
    f = {k: fingerprint.get(k, UNKNOWN) for k in FINGERPRINT_FIELDS}
    return (
        f"torch {f['torch_version']}, CPU capability {f['cpu_capability']}, BLAS {f['blas']}, "
        f"{f['threads']} thread(s), numpy {f['numpy_version']}, {f['machine']}, {f['cpu_model']}"
    )


def fingerprint_differences(a: Mapping[str, Any] | None, b: Mapping[str, Any] | None) -> list[str]:
    """Why fingerprints ``a`` and ``b`` do not match, one entry per field (``[]``: they match). An absent
    fingerprint matches nothing."""
    if not a or not b:
        return [f"the {'first' if not a else 'second'} machine fingerprint is {describe_fingerprint(None)}"]
    return [
        f"{k}: {a.get(k, UNKNOWN)!r} != {b.get(k, UNKNOWN)!r}"
        for k in FINGERPRINT_FIELDS
        if a.get(k, UNKNOWN) != b.get(k, UNKNOWN)
    ]
