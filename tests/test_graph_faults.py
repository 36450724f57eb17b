"""Fault injection through the real bringup: a node SIGKILLed at a seeded random step, the bringup itself
SIGKILLed, a node stalled by SIGSTOP, two runs started at once. Each run must stop fast, name the cause,
leave no process behind and keep a readable bag holding exactly the steps up to the fault."""

from __future__ import annotations

import json
import os
import random
import select
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from graph_util import SCENARIO_DIR, assert_readable, scenario
from heli_bringup.graph import scenario_plan
from heli_bringup.supervisor import Runner
from heli_common import topics
from heli_common.bags import read_bag
from heli_common.execution import PARENT_PID_ENV
from heli_common.faults import FAULTS_ENV

pytestmark = pytest.mark.graph
SCENARIO = "case2_feedforward_cnn"
DURATION_S = 20.0
# Generous bounds that a loaded or slow machine keeps: they catch a stop that waits for a time-out (the
# command time-out is 5 s, the drain 30 s). The stop times themselves are measured by `make bench`
# (heli_bringup.bench_stops, target 1.5 s), not here.
STOP_BOUND_S = 10.0
ORPHAN_BOUND_S = 20.0  # an event-driven wait (pidfds): it returns as soon as the last child exits


def run_children(parent_pid: int) -> list[int]:
    """Live processes started by the bringup ``parent_pid`` (marked in their environment)."""
    marker = f"{PARENT_PID_ENV}={parent_pid}".encode()
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            env = (entry / "environ").read_bytes().split(b"\0")
        except OSError:
            continue
        if marker in env:
            found.append(int(entry.name))
    return found


def wait_all_exit(pids: list[int], timeout_s: float) -> list[int]:
    """Wait (event-driven, pidfds) until every pid exited or the timeout passed; return the survivors."""
    fds = {}
    for pid in pids:
        try:
            fds[os.pidfd_open(pid)] = pid
        except OSError:
            pass  # already gone
    try:
        pending = dict(fds)
        deadline = os.times().elapsed + timeout_s
        while pending:
            left = deadline - os.times().elapsed
            if left <= 0:
                break
            ready, _, _ = select.select(list(pending), [], [], left)
            for fd in ready:
                pending.pop(fd)
        return sorted(pending.values())
    finally:
        for fd in fds:
            os.close(fd)


def steps(bag: dict, topic: str, ts_s: float = 0.01) -> list[int]:
    """Step indices of a topic's messages (/clock: from its simulated time)."""
    if topic not in bag:
        return []
    if topic == topics.CLOCK:
        return [round(float(t) / ts_s) for t in bag[topic]["clock_s"]]
    return [int(s) for s in bag[topic]["step"]]


# expected per-topic step counts when `node` dies on reaching step k (before publishing that step)
def expected_counts(node: str, k: int) -> dict[str, int]:
    if node == "plant":  # sample k never published; command k-1 was applied
        return {
            topics.MEASUREMENT: k,
            topics.PLANT_TRUTH: k,
            topics.CLOCK: k,
            topics.ESTIMATE: k,
            topics.COMMAND: k,
            topics.TRACKING: k,
        }
    if node == "estimator":  # sample k published, no estimate k, so no command k
        return {
            topics.MEASUREMENT: k + 1,
            topics.PLANT_TRUTH: k + 1,
            topics.CLOCK: k + 1,
            topics.ESTIMATE: k,
            topics.COMMAND: k,
            topics.TRACKING: k,
        }
    return {
        topics.MEASUREMENT: k + 1,
        topics.PLANT_TRUTH: k + 1,
        topics.CLOCK: k + 1,
        topics.ESTIMATE: k + 1,
        topics.COMMAND: k,
        topics.TRACKING: k,
    }


@pytest.mark.parametrize("node", ["plant", "estimator", "controller"])
def test_sigkill_of_a_loop_node(tmp_path, monkeypatch, node):
    kill_step = random.Random(f"fault-{node}").randrange(200, 1500)
    s = scenario(SCENARIO, duration_s=DURATION_S)
    plan = scenario_plan(s, tmp_path / "run" / "bag")
    monkeypatch.setenv(FAULTS_ENV, f"{node}.kill_at_step={kill_step}")
    runner = Runner(plan, tmp_path / "run", echo=False)
    result = runner.run()
    assert result.exit_code == 1, result.summary()
    assert f"process '{node}' was killed by SIGKILL" in result.failure, result.failure
    assert result.stop_s < STOP_BOUND_S, f"{result.stop_s}\n{run_context(result.run_dir)}"
    assert all(n.proc.poll() is not None for n in runner.nodes)
    assert run_children(os.getpid()) == []
    counts = assert_readable(result.bag_path)
    expected = expected_counts(node, kill_step)
    got = {t: counts.get(t, 0) for t in expected}
    assert got == expected, f"{got} != {expected}\n{run_context(result.run_dir)}"
    bag = read_bag(result.bag_path)
    for topic, n in expected.items():
        assert steps(bag, topic) == list(range(n)), topic
    assert result.steps_run == expected[topics.MEASUREMENT]
    assert f"of {s.n_steps}" in result.summary()


def run_context(run_dir: Path, lines: int = 6) -> str:
    """The last lines of every node's log: what a rare failure of the counts needs to be understood (it failed
    once in about 50 runs of this test, without them)."""
    return "\n".join(
        f"--- {log.name}\n" + "\n".join(log.read_text(errors="replace").splitlines()[-lines:])
        for log in sorted((run_dir / "logs").glob("*.log"))
    )


def test_the_stop_bench_kills_a_node_and_times_the_stop(tmp_path):
    """`make bench`'s stop figures (heli_bringup.bench_stops over heli_bringup.fault_trials): one trial."""
    from heli_bringup import bench_stops

    assert bench_stops.main(["--trials", "1", "--targets", "estimator", "--out", str(tmp_path)]) == 0
    table = json.loads(next(tmp_path.glob("bench-stops-*.json")).read_text(encoding="utf-8"))
    (trial,) = table["trials"]
    assert trial["target"] == "estimator" and trial["killed"] and trial["exit_code"] == 1 and trial["named"]
    assert trial["orphans"] == 0 and 0.0 < trial["stop_s"] < STOP_BOUND_S
    # where the slowest process spent its stop: the executor slice the signal interrupted, the signal's wait
    assert "last spin slice" in trial["slowest"] and "signal waited" in trial["slowest"], trial["slowest"]
    (summary,) = table["summary"]
    assert summary["trials"] == 1 and summary["stop_max_s"] == trial["stop_s"] and summary["all_named"]


def _start_cli(tmp_path: Path, *extra: str) -> subprocess.Popen:
    cmd = [
        sys.executable,
        "-m",
        "heli_bringup.run",
        str(SCENARIO_DIR / f"{SCENARIO}.yaml"),
        "--duration",
        "60",
        "--out",
        str(tmp_path / "run"),
        *extra,
    ]
    return subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=dict(os.environ, PYTHONUNBUFFERED="1")
    )


def _wait_for_line(proc: subprocess.Popen, needle: str) -> list[str]:
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if needle in line:
            return lines
    raise AssertionError("bringup ended before '" + needle + "':\n" + "".join(lines))


def test_sigkill_of_the_bringup_leaves_no_orphan_and_a_readable_bag(tmp_path):
    bringup = _start_cli(tmp_path)
    try:
        _wait_for_line(bringup, "graph connected")
        children = run_children(bringup.pid)
        assert len(children) >= 4, children
        bringup.kill()
        bringup.wait(timeout=30)
        assert wait_all_exit(children, ORPHAN_BOUND_S) == []
    finally:
        bringup.kill()
        for pid in run_children(bringup.pid):
            os.kill(pid, signal.SIGKILL)
    bag = tmp_path / "run" / "bag"
    counts = assert_readable(bag)  # the recorder drained and closed on the parent's death
    data = read_bag(bag)
    n = counts[topics.MEASUREMENT]
    assert n > 0 and steps(data, topics.MEASUREMENT) == list(range(n))
    assert steps(data, topics.COMMAND) == list(range(counts[topics.COMMAND]))


def test_a_stalled_node_is_detected_by_the_command_timeout_and_named(tmp_path):
    bringup = _start_cli(tmp_path)
    lines = _wait_for_line(bringup, "graph connected")
    controller = next(
        pid
        for pid in run_children(bringup.pid)
        if b"heli_controller.controller_node" in Path(f"/proc/{pid}/cmdline").read_bytes()
    )
    os.kill(controller, signal.SIGSTOP)
    out, _ = bringup.communicate(timeout=120)
    text = "".join(lines) + out
    assert bringup.returncode == 1, text
    assert "waiting on /heli/command" in text, text
    assert "process 'controller' is stopped" in text, text
    assert wait_all_exit([controller], ORPHAN_BOUND_S) == []


def test_two_runs_started_at_once_never_share_a_domain():
    code = (
        "import sys; from heli_common.domains import DomainLease; l = DomainLease(); "
        "print(l.domain_id, flush=True); sys.stdin.read(); l.release()"
    )
    procs = [
        subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        for _ in range(4)
    ]
    try:
        ids = [int(p.stdout.readline()) for p in procs]
    finally:
        for p in procs:
            p.communicate("", timeout=30)
    assert len(set(ids)) == len(ids), ids
