"""Domain leases shared by the users of one machine: a second user gets a lease (no PermissionError) that
excludes the first user's domain, and a lock directory another user made read-only falls back to a per-user
one, saying so. The second user is ``nobody`` (as root, what CI runs as) or, without root, a directory this
user may not write."""

from __future__ import annotations

import os
import shutil
import stat
import tempfile
from pathlib import Path

import pytest

from heli_common.domains import LOCK_DIR_ENV, SHARED_DIR_MODE, DomainLease

NOBODY = 65534


def lease_as_other_user(lock_dir: Path, preferred: int | None = None) -> tuple[int, str]:
    """Take a lease in a forked child switched to another user (nobody): (0, "domain|directory|note") or
    (1, the error). Skips where this process cannot switch users."""
    return as_other_user(lock_dir, lambda: _lease_text(preferred))


def _lease_text(preferred: int | None) -> str:
    lease = DomainLease(preferred)
    text = f"{lease.domain_id}|{lease.directory}|{lease.note}"
    lease.release()
    return text


def as_other_user(lock_dir: Path, work) -> tuple[int, str]:
    """``work()`` in a forked child switched to nobody: (0, what it returned) or (1, the error)."""
    if os.getuid() != 0:
        pytest.skip("switching to another user needs root (CI runs as root)")
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: drop to nobody, take a lease, report, leave without pytest's teardown
        code = 1
        try:
            os.close(read_fd)
            os.setgroups([])
            os.setgid(NOBODY)
            os.setuid(NOBODY)
            os.environ[LOCK_DIR_ENV] = str(lock_dir)
            os.environ.pop("XDG_RUNTIME_DIR", None)
            try:
                text = work()
                code = 0
            except Exception as exc:
                text = f"{type(exc).__name__}: {exc}"
            os.write(write_fd, text.encode())
        finally:
            os._exit(code)
    os.close(write_fd)
    with os.fdopen(read_fd, "rb") as pipe:
        text = pipe.read().decode()
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status), text


@pytest.fixture
def machine_tmp():
    """A directory every user can reach and write (like /tmp; pytest's tmp_path is private to its user)."""
    path = Path(tempfile.mkdtemp(prefix="heli-sil-domains-test-", dir="/tmp"))
    path.chmod(0o1777)
    yield path
    shutil.rmtree(path, ignore_errors=True)


def test_the_shared_lock_directory_is_world_writable_and_sticky(tmp_path, monkeypatch):
    shared = tmp_path / "domains"
    monkeypatch.setenv(LOCK_DIR_ENV, str(shared))
    lease = DomainLease(7)
    try:
        assert lease.directory == shared and lease.note == ""
        assert stat.S_IMODE(shared.stat().st_mode) == SHARED_DIR_MODE
        assert stat.S_IMODE((shared / "7.lock").stat().st_mode) & 0o044 == 0o044  # others may open and flock it
        with pytest.raises(RuntimeError, match="no free ROS_DOMAIN_ID"):
            DomainLease(7)
    finally:
        lease.release()
    DomainLease(7).release()  # free again once released


def test_a_second_user_gets_a_lease_that_excludes_the_first_users(machine_tmp, monkeypatch):
    shared = machine_tmp / "domains"
    monkeypatch.setenv(LOCK_DIR_ENV, str(shared))
    mine = DomainLease(9)
    try:
        code, text = lease_as_other_user(shared, preferred=9)
        assert code == 1 and text.startswith("RuntimeError: no free ROS_DOMAIN_ID in 9..9"), text
        code, text = lease_as_other_user(shared)
        assert code == 0, text
        domain, directory, note = text.split("|")
        assert int(domain) != 9 and Path(directory) == shared and note == ""
    finally:
        mine.release()
    code, text = lease_as_other_user(shared, preferred=9)  # released: the other user may take it now
    assert code == 0 and text.startswith("9|"), text


def test_a_lock_directory_the_user_cannot_write_falls_back_to_a_per_user_one(machine_tmp, monkeypatch):
    shared = machine_tmp / "domains"
    shared.mkdir(mode=0o755)  # what an older heli-sil left: writable by its owner only
    monkeypatch.setenv(LOCK_DIR_ENV, str(shared))
    if os.getuid() == 0:
        code, text = lease_as_other_user(shared)
        assert code == 0, text
        domain, directory, note = text.split("|")
        assert Path(directory) == Path(f"{shared}-{NOBODY}") and "not writable by this user" in note
        assert not any(shared.iterdir())
    else:
        shared.chmod(0o555)
        monkeypatch.delenv("XDG_RUNTIME_DIR", raising=False)
        lease = DomainLease()
        try:
            assert lease.directory == Path(f"{shared}-{os.getuid()}") and "not writable" in lease.note
        finally:
            lease.release()
            shared.chmod(0o755)


def test_a_second_users_sweep_worker_gets_another_slot(machine_tmp, monkeypatch):
    """Sweep workers' domain slots live in the same machine-wide directory: another user's worker neither
    fails (PermissionError) nor takes a slot this user's worker holds."""
    from heli_sweep.graph_tasks import DomainSlot

    shared = machine_tmp / "domains"
    monkeypatch.setenv(LOCK_DIR_ENV, str(shared))
    mine = DomainSlot()
    code, text = as_other_user(shared, lambda: str(DomainSlot().slot))
    assert code == 0, text
    assert int(text) != mine.slot


def test_one_lease_loop_takes_the_first_free_name_and_none_when_all_are_taken(tmp_path):
    """``lease_first``, the loop behind DomainLease, domain_is_free and the sweep's slots: the first name not
    held, its descriptor holding it; None once every name is held; closing the descriptor frees the name."""
    from heli_common.domains import lease_first

    first = lease_first(tmp_path, ["a", "b"])
    assert first is not None and first[0] == 0
    second = lease_first(tmp_path, ["a", "b"])
    assert second is not None and second[0] == 1
    assert lease_first(tmp_path, ["a", "b"]) is None
    os.close(first[1])
    again = lease_first(tmp_path, ["a", "b"])
    assert again is not None and again[0] == 0
    for held in (second, again):
        os.close(held[1])
