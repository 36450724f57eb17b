"""What stops a sweep without being a run's failure: :class:`InfrastructureError` — the Dask scheduler or the
client's connection lost, every worker gone, a task's worker killed too often, the local pool's worker
processes killed, the sweep directory's filesystem full — with its exit code, and how a full filesystem is
recognised and described (:func:`no_space`, :func:`no_space_error`, :func:`free_space_text`). The runs such a
failure interrupts keep no row: they stay pending, and re-running the sweep finishes them.
"""

from __future__ import annotations

import errno
import shutil
from pathlib import Path

EXIT_INFRASTRUCTURE = 75  # sysexits EX_TEMPFAIL: the cluster or the pool failed, re-run to resume
EXIT_NO_SPACE = 74  # sysexits EX_IOERR: the sweep directory's filesystem is full, free space and re-run
NO_SPACE_ERRNOS = (errno.ENOSPC, errno.EDQUOT)
# A task's result with this key set: the run stopped because its filesystem is full — not the run's failure,
# the sweep stops (InfrastructureError) and the run stays pending.
NO_SPACE_KEY = "no_space"


class InfrastructureError(RuntimeError):
    """The machinery of a sweep failed, not a run: the Dask scheduler or the client's connection lost, every
    worker gone, a task's worker killed more than ``allowed-failures`` times, the local pool's worker
    processes killed (e.g. by the OS, out of memory) more than ``executors.LOCAL_ALLOWED_FAILURES`` times, or the
    sweep directory's filesystem full. The runs it interrupted stay pending (no row); the sweep stops with
    ``exit_code``."""

    def __init__(self, what: str, exit_code: int = EXIT_INFRASTRUCTURE) -> None:
        super().__init__(what)
        self.what = what
        self.exit_code = exit_code


def no_space(exc: BaseException) -> bool:
    """An error that means a full filesystem (ENOSPC, or a quota)."""
    return isinstance(exc, OSError) and exc.errno in NO_SPACE_ERRNOS


def free_space_text(path: Path) -> str:
    """The free space of ``path``'s filesystem for a message ("12.3 MiB free")."""
    try:
        return f"{shutil.disk_usage(path).free / 2**20:.1f} MiB free"
    except OSError:
        return "free space unknown"


def no_space_error(out: Path, exc: OSError) -> InfrastructureError:
    """The infrastructure failure a full filesystem under the sweep directory ``out`` means."""
    return InfrastructureError(
        f"no space left on the device of {exc.filename or out} ({free_space_text(out)})", EXIT_NO_SPACE
    )
