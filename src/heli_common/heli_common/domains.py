"""Run isolation: an exclusive ``ROS_DOMAIN_ID`` per run, so parallel runs on one machine never share one.
Standard library only, below every package that starts graphs: the bringup's runs (:class:`DomainLease`) and
the sweep workers' slots of domain ids (``heli_sweep.graph_tasks.DomainSlot``) take their leases here.

A lease is an ``flock`` on ``<lock dir>/<name>.lock`` (``<id>.lock`` for a domain): held while its process
lives, released by the kernel if the process dies, so a crashed run never leaks its domain. Every lease is
taken by one loop, :func:`lease_first`.

A domain is a resource of the machine, not of a user (DDS discovery on localhost crosses users), so the lock
directory is shared by every user: ``/tmp/heli-sil-domains`` (``$HELI_SIL_DOMAIN_LOCK_DIR`` overrides it),
created world-writable with the sticky bit, like ``/tmp`` itself, and its lock files readable by all (an
``flock`` needs only a read-only descriptor, so one user can lock a file another user created). Where the
shared directory cannot be used (made by an older heli-sil without write permission for others, or by a user
who restricted it), leases fall back to a per-user directory (``$XDG_RUNTIME_DIR/heli-sil-domains``, else
``/tmp/heli-sil-domains-<uid>``): runs of one user still never collide, and :attr:`DomainLease.note` says
that another user's runs are not excluded.
"""

from __future__ import annotations

import fcntl
import os
import stat
from collections.abc import Sequence
from pathlib import Path

DOMAIN_ID_RANGE = range(1, 102)  # 0 is the machine default; 101 is the Linux maximum
LOCK_DIR_ENV = "HELI_SIL_DOMAIN_LOCK_DIR"
SHARED_LOCK_DIR = Path("/tmp/heli-sil-domains")
NO_FREE_DOMAIN = "no free ROS_DOMAIN_ID"  # how a failed lease starts (the sweep's graph runs look for it)
SHARED_DIR_MODE = 0o1777  # everyone may create lock files; only the owner may remove them (sticky)
LOCK_FILE_MODE = 0o644  # readable by all: enough for another user's flock


def shared_lock_dir() -> Path:
    """The machine-wide lock directory (``$HELI_SIL_DOMAIN_LOCK_DIR`` or ``/tmp/heli-sil-domains``)."""
    return Path(os.environ.get(LOCK_DIR_ENV) or SHARED_LOCK_DIR)


def user_lock_dir() -> Path:
    """This user's fallback lock directory."""
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    if runtime and os.access(runtime, os.W_OK):
        return Path(runtime) / "heli-sil-domains"
    return Path(f"{shared_lock_dir()}-{os.getuid()}")


def _usable(directory: Path, shared: bool) -> bool:
    """Create ``directory`` if needed (the shared one world-writable and sticky); True if we may create lock
    files in it."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
        if shared and directory.stat().st_uid == os.getuid():
            mode = stat.S_IMODE(directory.stat().st_mode)
            if mode != SHARED_DIR_MODE:
                os.chmod(directory, SHARED_DIR_MODE)  # mkdir's mode is masked by the umask
    except OSError:
        return False
    return os.access(directory, os.W_OK | os.X_OK)


def lock_directory() -> tuple[Path, str]:
    """The directory leases are taken in, and a note when it is the per-user fallback ('' otherwise)."""
    shared = shared_lock_dir()
    if _usable(shared, shared=True):
        return shared, ""
    own = user_lock_dir()
    if not _usable(own, shared=False):
        raise RuntimeError(f"cannot create a ROS_DOMAIN_ID lock directory: neither {shared} nor {own} is writable")
    return own, (
        f"{shared} is not writable by this user; domain leases in {own}, so runs of other users on this "
        f"machine are not excluded from the same ROS_DOMAIN_ID"
    )


def open_lock_file(directory: Path, name: int | str) -> int:
    """A read-only descriptor of ``<directory>/<name>.lock`` (created readable by all if missing; -1 where
    another user's file cannot be read). ``name`` is a domain id, or another machine-wide lock's name (the
    sweep workers' slots, ``heli_sweep.graph_tasks.DomainSlot``)."""
    path = directory / f"{name}.lock"
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CREAT, LOCK_FILE_MODE)
    except PermissionError:  # exists, made by another user without read permission (another program)
        fd = -1
    if fd >= 0 and os.fstat(fd).st_uid == os.getuid():
        os.fchmod(fd, LOCK_FILE_MODE)  # the umask may have masked it
    return fd


def lease_first(directory: Path, names: Sequence[int | str]) -> tuple[int, int] | None:
    """The first of ``names`` whose lock file in ``directory`` this process can ``flock`` exclusively, without
    waiting: ``(its index in names, the descriptor holding the lease)``, or None when every one is taken (or
    unreadable). Closing the descriptor releases the lease."""
    for index, name in enumerate(names):
        fd = open_lock_file(directory, name)
        if fd < 0:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        return index, fd
    return None


def domain_is_free(domain: int) -> bool:
    """No bringup holds a lease on ``domain`` right now (what a sweep worker checks before using one)."""
    directory, _ = lock_directory()
    held = lease_first(directory, [domain])
    if held is None:
        return False
    os.close(held[1])
    return True


class DomainLease:
    """An exclusive ROS_DOMAIN_ID for this run, held by an flock on ``<lock dir>/<id>.lock``."""

    def __init__(self, preferred: int | None = None):
        directory, self.note = lock_directory()
        candidates = [preferred] if preferred is not None else list(DOMAIN_ID_RANGE)
        start = os.getpid() % len(candidates)
        order = candidates[start:] + candidates[:start]
        held = lease_first(directory, order)
        if held is None:
            raise RuntimeError(f"{NO_FREE_DOMAIN} in {candidates[0]}..{candidates[-1]} (leases in {directory})")
        self.domain_id, self._fd, self.directory = order[held[0]], held[1], directory

    def release(self) -> None:
        if self._fd >= 0:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = -1
