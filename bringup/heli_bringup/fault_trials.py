"""Fault-injection trials: SIGKILL each process of a run (and the bringup itself) at a seeded random moment,
several times, and tabulate what happened — exit code, whether the cause was named, how long the rest took
to stop, messages lost, processes left behind. The figures of docs/faults.md.

    python -m heli_bringup.fault_trials [--trials 5] [--duration 20] [--seed 1]

Messages lost: for a loop node, steps missing from a topic that was ahead of the killed node (the bag must
hold every step up to the kill: 0 expected); for the recorder, the steps the plant had published when the
recorder was killed (seen by a subscriber of /heli/measurement, like ``ros2 topic echo``) minus the steps
recovered from the bag: what the recorder held in memory (its open chunk and what its readers had not yet
dispatched). The probe lags the plant a little under load, so that figure is a lower bound; the upper bound
(``lost_steps_max``) counts against the step the plant had reached when the bringup stopped it, which adds
the steps run between the kill and the stop. Every process, the recorder too, is killed at a seeded moment of
:data:`KILL_WINDOW_S` after the plant started (the recorder used to be killed when the probe saw a random step
of the run, 10-90 %: under load the probe lagged so far that 3 of 8 runs ended before it saw that step).
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import TypedDict

SCENARIO = "case2_feedforward_cnn"
TARGETS = ("plant", "estimator", "controller", "recorder", "bringup")
KILL_WINDOW_S = (0.5, 2.0)  # after the plant started


class TrialRow(TypedDict):
    """One trial: the process killed and what the run did about it (a row of the table)."""

    target: str
    killed: bool
    exit_code: int
    named: bool  # the failure names the killed process (the recorder: the bag was recovered)
    stop_s: float
    lost_steps: int
    lost_steps_max: int
    orphans: int
    recovered: str
    slowest: str  # the process that took longest to exit after its SIGINT, and its stop trace


def run_children(parent_pid: int) -> list[int]:
    from heli_common.execution import PARENT_PID_ENV

    marker = f"{PARENT_PID_ENV}={parent_pid}".encode()
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if marker in (entry / "environ").read_bytes().split(b"\0"):
                    found.append(int(entry.name))
            except OSError:
                continue
    return found


class StepProbe:
    """Subscribes to /heli/measurement in a run's domain (like ``ros2 topic echo``) in a thread; keeps the
    latest step seen."""

    def __init__(self, domain_id: int):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        from heli_common import topics
        from heli_common.ros import STEP_DATA_QOS
        from heli_msgs.msg import Measurement

        self.latest = -1
        self._context = Context()
        rclpy.init(context=self._context, domain_id=domain_id)
        self._node = rclpy.create_node("fault_probe", context=self._context)
        self._node.create_subscription(Measurement, topics.MEASUREMENT, self._on_measurement, STEP_DATA_QOS)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _on_measurement(self, msg) -> None:  # noqa: ANN001 - an rclpy callback
        self.latest = max(self.latest, msg.step)

    def _spin(self) -> None:
        while not self._stop.is_set():
            self._executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        import rclpy

        self._stop.set()
        self._thread.join(timeout=5.0)
        self._node.destroy_node()
        rclpy.try_shutdown(context=self._context)


def loop_node_trial(target: str, delay_s: float, duration_s: float, tmp: Path) -> TrialRow:
    from heli_bringup.graph import scenario_plan
    from heli_bringup.supervisor import Runner
    from heli_common import topics
    from heli_common.bags import read_bag
    from heli_sim.scenario import load_scenario
    from heli_sim.shipped import shipped_scenario

    s = load_scenario(shipped_scenario(SCENARIO), {"duration_s": duration_s})
    run_dir = tmp / f"{target}-{delay_s:.3f}"
    runner = Runner(scenario_plan(s, run_dir / "bag"), run_dir, echo=False)
    killed: list[int] = []
    started = threading.Event()
    probe: list[StepProbe] = []  # the recorder's trial: the step the plant had published at the kill
    at_kill: list[int] = []

    def killer() -> None:
        started.wait(timeout=120.0)
        time.sleep(delay_s)  # the fault's moment (a fault injected at a time, not a synchronisation)
        if probe:
            at_kill.append(probe[0].latest)
        for proc in runner.processes:
            if proc.name == target and proc.proc is not None and proc.proc.poll() is None:
                os.kill(proc.proc.pid, signal.SIGKILL)
                killed.append(proc.proc.pid)

    original = runner._start_graph

    def ready_then_signal(env: dict[str, str], deadline: float) -> None:
        if target == "recorder":
            probe.append(StepProbe(int(os.environ["ROS_DOMAIN_ID"])))  # the run's domain, set by run()
        original(env, deadline)
        started.set()

    # A hook on this one runner (the killer waits for the start); mypy forbids assigning to a method.
    runner._start_graph = ready_then_signal  # type: ignore[method-assign]
    thread = threading.Thread(target=killer, daemon=True)
    thread.start()
    try:
        result = runner.run()
    finally:
        thread.join(timeout=5)
        for p in probe:
            p.close()
    data = read_bag(result.bag_path) if (result.bag_path / "metadata.yaml").exists() else {}
    lost = lost_max = 0
    if target == "recorder":
        recovered = len(data.get(topics.MEASUREMENT, {}).get("step", []))
        lost = at_kill[0] + 1 - recovered if at_kill else -1
        plant_log = run_dir / "logs" / "plant.log"
        stopped = _plant_last_step(plant_log.read_text(errors="replace")) if plant_log.exists() else -1
        lost_max = stopped + 1 - recovered if stopped >= 0 else -1
    else:
        for cols in data.values():
            if "step" in cols:
                steps = [int(x) for x in cols["step"]]
                lost += len(set(range(len(steps))) - set(steps))
    return {
        "target": target,
        "killed": bool(killed),
        "exit_code": result.exit_code,
        # the recorder's death is named by the recovery note (the notes also hold e.g. the checkpoint choice)
        "named": (f"'{target}'" in result.failure)
        or (target == "recorder" and any("recorder died" in note for note in result.notes)),
        "stop_s": result.stop_s,
        "lost_steps": lost,
        "lost_steps_max": lost_max,
        "orphans": len(run_children(os.getpid())),
        "recovered": "; ".join(result.notes),
        "slowest": slowest_stop(runner, run_dir),
    }


def _plant_last_step(log: str) -> int:
    """The step the plant had reached when the run stopped (its log names it on every stop)."""
    import re

    found = [int(m) for m in re.findall(r"stopped at step (\d+)", log)]
    return max(found) if found else -1


def slowest_stop(runner: object, run_dir: Path) -> str:
    """'<process> <s> (<its stop trace>)': the process that took longest to exit after its SIGINT; with
    'signal waited <s>' when the trace says when the signal was handled (the time from the supervisor's SIGINT
    to the node's handler, which the trace's own phases, counted from the handler, do not hold)."""
    import re

    times: dict[str, float] = getattr(runner, "stop_times", {})
    sent: dict[str, float] = getattr(runner, "stop_sent", {})
    if not times:
        return ""
    name = max(times, key=times.__getitem__)
    log = run_dir / "logs" / f"{name}.log"
    trace = [
        ln.split("stop trace: ", 1)[1] for ln in log.read_text(errors="replace").splitlines() if "stop trace: " in ln
    ]
    handled = [float(m) for t in trace for m in re.findall(r"handled at (\d+\.\d+)", t)]
    waited = f", signal waited {handled[0] - sent[name]:.3f} s" if handled and name in sent else ""
    return f"{name} {times[name]:.2f} s ({'; '.join(trace)}{waited})"


def bringup_trial(delay_s: float, duration_s: float, tmp: Path) -> TrialRow:
    from heli_sim.shipped import shipped_scenario

    out = tmp / f"bringup-{delay_s:.3f}"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "heli_bringup.run",
            str(shipped_scenario(SCENARIO)),
            "--duration",
            str(duration_s),
            "--out",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    for line in proc.stdout or []:
        if "graph connected" in line:
            break
    children = run_children(proc.pid)
    time.sleep(delay_s)  # the fault's moment
    t0 = time.monotonic()
    proc.kill()
    proc.wait()
    deadline = t0 + 10.0
    while time.monotonic() < deadline and any(Path(f"/proc/{p}").exists() and _alive(p) for p in children):
        time.sleep(0.02)  # measuring how long the orphans take to go
    alive = [p for p in children if Path(f"/proc/{p}").exists() and _alive(p)]
    for p in alive:
        os.kill(p, signal.SIGKILL)
    return {
        "target": "bringup",
        "killed": True,
        "exit_code": -9,
        "named": True,
        "stop_s": time.monotonic() - t0 if not alive else float("inf"),
        "lost_steps": 0,
        "lost_steps_max": 0,
        "orphans": len(alive),
        "recovered": "",
        "slowest": "",
    }


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="fault_trials", description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--targets", default=",".join(TARGETS))
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)
    rows: list[TrialRow] = []
    with tempfile.TemporaryDirectory() as tmp:
        for target in args.targets.split(","):
            for _ in range(args.trials):
                delay = rng.uniform(*KILL_WINDOW_S)
                row = (
                    bringup_trial(delay, args.duration, Path(tmp))
                    if target == "bringup"
                    else loop_node_trial(target, delay, args.duration, Path(tmp))
                )
                rows.append(row)
                print(row, flush=True)
    print("\n| process | trials | exit ≠ 0 and named | lost steps (max; bounds) | stop time p50 / max [s] | orphans |")
    print("|---|---|---|---|---|---|")
    for target in args.targets.split(","):
        rs = [r for r in rows if r["target"] == target]
        stops = [float(r["stop_s"]) for r in rs]
        print(
            f"| {target} | {len(rs)} | {sum(1 for r in rs if r['exit_code'] != 0 and r['named'])} | "
            f"{max(int(r['lost_steps']) for r in rs)}–{max(int(r['lost_steps_max']) for r in rs)} | "
            f"{statistics.median(stops):.2f} / {max(stops):.2f} | "
            f"{sum(int(r['orphans']) for r in rs)} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
