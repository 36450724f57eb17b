"""The supervisor of a run: start each node of a run plan (:mod:`heli_bringup.graph`) as its own process,
wait until the graph is connected, start the plant, supervise, stop everything cleanly, and summarise the run.

* Isolation: a private ``ROS_DOMAIN_ID`` per run (:mod:`heli_common.domains`) and
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``.
* Connection: every node with publishers answers ``~/ready`` once its publishers have matched the number of
  subscriptions the scenario implies (recorder included); only then is ``/plant/start`` called. All waits
  are bounded (``timeouts.startup_s``) and event-driven (rclpy spin / pidfd select), never fixed sleeps.
* Supervision: any process exiting before the run is complete stops the run; the bringup names it, shows
  its last log lines and exits non-zero. Stopping sends SIGINT to the loop nodes first and to the recorder
  last, so the bag is always closed and readable. Ctrl-C does the same.
* A plant's safety (docs/decisions.md#command-watchdog): in real time, a loop process that dies is the
  plant's watchdog's to handle first — the supervisor waits (bounded) for the plant to apply zero PWM and
  stop, then exits with the plant's code (5 watchdog, 6 e-stop) and one line naming the process that died.
* Ctrl-C: the first stops the run (loop nodes one by one, then the recorder); a second while it stops prints
  one line and the stop goes on; a third SIGKILLs every node process still running (the bag is then
  recovered from what reached the disk). No traceback either way (docs/faults.md#ctrl-c).
* A full disk: before the start, the free space of the run directory is compared with an estimate of the
  bag (:func:`space_problem`); too little, and the run does not start. ENOSPC during the run: the recorder
  finishes the bag in place and exits with :data:`EXIT_DISK_FULL`; the run stops with that exit code and
  one line (:class:`DiskFull`: directory, free space, last step recorded).
"""

from __future__ import annotations

import json
import os
import re
import select
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from datetime import datetime
from pathlib import Path
from typing import Any

import yaml

from heli_bringup.composed import read_status
from heli_bringup.dds import PROFILES_ENV, dds_environment
from heli_bringup.graph import (
    COMPOSED,
    LAYOUT_SEPARATE,
    PLANT_MONITOR,
    RECORDER,
    VIEWER,
    NodeProcess,
    RunPlan,
    scenario_plan,
)
from heli_common import topics
from heli_common.domains import DomainLease
from heli_common.execution import PARENT_PID_ENV
from heli_common.realtime import LINE_PREFIX as REALTIME_LINE_PREFIX
from heli_common.ros import EXIT_DISK_FULL  # also the bringup's exit code for a full disk (run.py)
from heli_plant.core.safety import EXIT_ESTOP, EXIT_WATCHDOG, watchdog_bound_s
from heli_sim.scenario import Scenario

STOP_GRACE_S = 10.0
# The one poll of the start-up: the driver's ~/start service being discovered, once every gate has announced
# (rclpy has no graph event; by then the service is nearly always discovered already).
SERVICE_POLL_S = 0.01
GATE_REASON_TIMEOUT_S = 0.5  # per gate not open at the start-up deadline, to name why
SERVICE_CALL_TIMEOUT_S = 5.0
START_CALL_RETRY_S = 1.0  # a ~/start call unanswered this long is made again (until the start-up deadline)
EXIT_RUN_FAILED = 1
EXIT_INTERRUPTED = 130
EXIT_SETUP_FAILED = 3
SAFETY_EXIT_CODES = (EXIT_WATCHDOG, EXIT_ESTOP)  # a plant that applied zero PWM and stopped (its own exit code)
# A loop process died in real time: the plant's watchdog acts within its bound; the supervisor waits this much
# longer (a loaded machine) for the plant to stop by itself before it stops the run.
SAFETY_GRACE_S = 3.0
# Bytes of a recorded message beyond its CDR payload: the MCAP message record (opcode, length, channel,
# sequence, log and publish time: 31 B) and its message index entry (16 B); plus a margin per message for
# strings (source, estimator names).
MCAP_PER_MESSAGE_BYTES = 31 + 16 + 8
SPACE_MARGIN = 1.05  # on the estimate: chunk headers, metadata, logs
SPACE_FIXED_BYTES = 1024 * 1024  # metadata.yaml, params, logs, the recorder's reserve (256 KiB)


@dataclass
class RunResult:
    exit_code: int
    run_dir: Path
    bag_path: Path
    n_steps: int
    wall_s: float
    counts: dict[str, int] = field(default_factory=dict)
    expected_counts: dict[str, int] = field(default_factory=dict)
    failure: str = ""
    ts_s: float = 0.0
    steps_run: int = 0  # steps actually simulated (measurements recorded), N on success
    stop_s: float = 0.0  # wall time from the end (or the failure) to every process stopped
    notes: list[str] = field(default_factory=list)

    @property
    def sim_s(self) -> float:
        """Simulated time reached."""
        return self.steps_run * self.ts_s

    @property
    def real_time_factor(self) -> float:
        """Simulated time over wall time, for the steps actually run."""
        return 0.0 if self.wall_s <= 0 else self.sim_s / self.wall_s

    def summary(self) -> str:
        last = f"last step {self.steps_run - 1}" if self.steps_run else "no step"
        lines = [
            f"run directory : {self.run_dir}",
            f"bag           : {self.bag_path}",
            f"steps         : {self.steps_run} of {self.n_steps} ({last}; {self.sim_s:.3f} s of "
            f"{self.n_steps * self.ts_s:.3f} s simulated)",
            f"wall time     : {self.wall_s:.2f} s (plant start to recorder close); stop {self.stop_s:.2f} s",
            f"real-time x   : {self.real_time_factor:.1f} (over the steps run)",
            f"steps per s   : {self.steps_run / self.wall_s if self.wall_s > 0 else 0.0:.0f}",
            "messages      :",
        ]
        for topic in sorted(self.expected_counts):
            got = self.counts.get(topic, 0)
            mark = "" if got == self.expected_counts[topic] else f"   (expected {self.expected_counts[topic]})"
            lines.append(f"  {topic:<40s} {got}{mark}")
        lines += [f"note          : {note}" for note in self.notes]
        lines.append("result        : " + ("OK" if self.exit_code == 0 else f"FAILED ({self.failure})"))
        return "\n".join(lines)


def write_params_file(path: Path, node: NodeProcess) -> None:
    path.write_text(
        yaml.safe_dump({f"/{node.name}": {"ros__parameters": node.params}}, sort_keys=False), encoding="utf-8"
    )


# ---------------------------------------------------------------------------------------- the runner
class RunFailed(RuntimeError):
    """The run failed; the message names the cause; ``exit_code`` is the run's (1 unless a plant's safety
    stopped it: 5 watchdog, 6 e-stop)."""

    def __init__(self, message: str, exit_code: int = EXIT_RUN_FAILED):
        super().__init__(message)
        self.exit_code = exit_code


class DiskFull(RunFailed):
    """The recorder's disk filled during the run (exit code :data:`EXIT_DISK_FULL`); the bag holds what
    reached the disk and is readable as it stands."""


def message_bytes(msgtype: str) -> int:
    """CDR size of a default message of ``msgtype`` ('heli_msgs/msg/Measurement'); strings empty."""
    import importlib

    from rclpy.serialization import serialize_message

    pkg, kind, name = msgtype.split("/")
    return len(serialize_message(getattr(importlib.import_module(f"{pkg}.{kind}"), name)()))


def estimate_bag_bytes(plan: RunPlan) -> int:
    """The run's bag and its directory, estimated: N steps x one message per recorded topic."""
    per_step = sum(message_bytes(t) + MCAP_PER_MESSAGE_BYTES for t in plan.recorded.values())
    return int(plan.n_steps * per_step * SPACE_MARGIN) + SPACE_FIXED_BYTES


def space_problem(plan: RunPlan, run_dir: Path) -> str:
    """One line when the filesystem of ``run_dir`` has less free space than the run's bag needs, else ''."""
    from heli_bringup.bag_storage import free_bytes

    need, free = estimate_bag_bytes(plan), free_bytes(run_dir)
    if free >= need:
        return ""
    return (
        f"not enough space for the run: {run_dir} has {free / 2**20:.1f} MiB free, its bag needs about "
        f"{need / 2**20:.1f} MiB ({plan.n_steps} steps x {len(plan.recorded)} topics); free some space, choose "
        f"another --out, or pass --no-space-check"
    )


class Runner:
    def __init__(self, plan: RunPlan | Scenario, run_dir: Path, domain_id: int | None = None, echo: bool = True):
        self.run_dir = run_dir
        self.bag_path = run_dir / "bag"
        self.plan = plan if isinstance(plan, RunPlan) else scenario_plan(plan, self.bag_path)
        self.echo = echo
        self.preferred_domain = domain_id
        self.nodes: list[NodeProcess] = []  # the graph's nodes (names, parameters, ~/ready)
        self.processes: list[NodeProcess] = []  # what runs: one per node (separate) or one for all (composed)
        self.stop_times: dict[str, float] = {}  # process -> wall time [s] from its SIGINT to its exit
        self.stop_sent: dict[str, float] = {}  # process -> when its SIGINT was sent (time.monotonic)
        self.interrupts = 0  # Ctrl-C (SIGINT) received by the bringup during this run
        self._stopping = False
        self._stop_interrupts = 0  # of them, those that came while the run was stopping

    def log(self, text: str) -> None:
        if self.echo:
            print(f"[bringup] {text}", flush=True)

    # -------------------------------------------------------------------------------- processes
    def _params_file(self, node: NodeProcess) -> Path:
        path = self.run_dir / "params" / f"{node.name}.yaml"
        write_params_file(path, node)
        return path

    def _plan_processes(self) -> list[NodeProcess]:
        """One process per node (``separate``), or one ``composed`` process hosting every node."""
        realtime = self.plan.realtime_settings
        if self.plan.layout == LAYOUT_SEPARATE:
            for node in self.nodes:
                node.command = [
                    sys.executable,
                    "-m",
                    node.module,
                    f"--executor={self.plan.executor}",
                    *([realtime.to_argument()] if realtime.enabled and node.in_loop else []),
                    "--ros-args",
                    "-r",
                    f"__node:={node.name}",
                    "--params-file",
                    str(self._params_file(node)),
                ]
            return list(self.nodes)
        spec_path = self.run_dir / "params" / "composed.json"
        spec_path.write_text(
            json.dumps(
                [{"name": n.name, "module": n.module, "params_file": str(self._params_file(n))} for n in self.nodes]
            ),
            encoding="utf-8",
        )
        composed = NodeProcess(COMPOSED, "heli_bringup.composed", {}, gated=False, hosts=[n.name for n in self.nodes])
        composed.command = [
            sys.executable,
            "-m",
            composed.module,
            "--spec",
            str(spec_path),
            "--driver",
            self.plan.finishing_node,
            "--status",
            str(self._status_path),
            "--executor",
            self.plan.executor,
        ]
        if realtime.enabled:  # one process for the whole loop: only the node that closes it collects (gc)
            closer = [n.name for n in self.nodes if n.in_loop and n.name != self.plan.driver]
            argument = replace(realtime, safe_point_node=closer[-1] if closer else "").to_argument()
            composed.command.append(argument)
        return [composed]

    @property
    def _status_path(self) -> Path:
        return self.run_dir / "logs" / "composed_status.json"

    def _spawn(self, proc: NodeProcess, env: dict[str, str]) -> None:
        proc.log_path = self.run_dir / "logs" / f"{proc.name}.log"
        with open(proc.log_path, "w", encoding="utf-8") as log:
            proc.proc = subprocess.Popen(
                proc.command,
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                env=env,
                start_new_session=True,
            )
        proc.pidfd = os.pidfd_open(proc.proc.pid)

    def _dead(self) -> list[NodeProcess]:
        return [n for n in self.processes if n.proc is not None and n.proc.poll() is not None]

    def _wait_any_exit(self, timeout_s: float) -> None:
        fds = [
            n.pidfd
            for n in self.processes
            if n.proc is not None and n.proc.returncode is None and n.pidfd is not None  # set with proc
        ]
        if fds:
            select.select(fds, [], [], max(0.0, timeout_s))

    def _exited(self, n: NodeProcess, context: str) -> RunFailed:
        """The failure for a process that exited when it should not have: name, code (or the signal that
        killed it), any other process found stalled, last log lines."""
        code = n.proc.returncode
        how = f"was killed by {signal.Signals(-code).name}" if code < 0 else f"exited with code {code}"
        who = f"process '{n.name}'"
        if code == EXIT_DISK_FULL and RECORDER in n.hosts:
            return DiskFull(f"{n.name} exited with code {code} (disk full)")
        if code in SAFETY_EXIT_CODES and self.plan.finishing_node in n.hosts:
            return self._safety_stop(n, culprit=None)
        if code != 0 and n.name == PLANT_MONITOR:  # an external plant broke the contract: its one line
            return RunFailed(self._reason_line(n) or f"{who} {how}")
        if n.name == COMPOSED:  # one process for every node: the status file names the node that failed
            status = read_status(self._status_path)
            who = f"node '{status['node']}' (composed layout)" if status.get("node") else "the composed process"
        stalled = [
            f"process '{m.name}' is stopped (SIGSTOP or a debugger), the likely cause"
            for m in self.processes
            if m is not n and process_state(m) == "T"
        ]
        return RunFailed(
            f"{who} {how}{context}; " + "".join(f"{s}; " for s in stalled) + f"its last log lines:\n{n.tail()}"
        )

    @property
    def _realtime(self) -> bool:
        return self.plan.realtime

    def _reason_line(self, n: NodeProcess) -> str:
        """The one line a node process printed for its failure (``[ERROR] <node>: <reason>``), or ''."""
        if n.name == COMPOSED:
            return str(read_status(self._status_path).get("reason", ""))
        node = re.escape(self.plan.finishing_node if self.plan.finishing_node in n.hosts else n.name)
        found = re.findall(rf"^\[ERROR\] {node}: (.+)$", n.tail(), re.M)
        return found[-1] if found else ""

    def _safety_stop(self, plant: NodeProcess, culprit: NodeProcess | None) -> RunFailed:
        """The plant applied zero PWM and stopped (watchdog, e-stop): its exit code, its line, and the process
        whose death made it (if one died)."""
        line = self._reason_line(plant) or f"process '{plant.name}' exited with code {plant.proc.returncode}"
        if culprit is not None:
            code = culprit.proc.returncode
            how = f"was killed by {signal.Signals(-code).name}" if code < 0 else f"exited with code {code}"
            line += f"; process '{culprit.name}' {how} during the run"
        return RunFailed(line, plant.proc.returncode)

    def _await_plant_safety(self, plant: NodeProcess, dead: NodeProcess) -> RunFailed:
        """Real time (or an external plant), a loop process died: the plant's watchdog applies zero PWM within
        its bound. Wait (bounded) for the plant (an external plant's monitor) to stop by itself; its safety stop
        names the dead process; an external plant that broke the contract is the failure; else the dead process
        is, as in lockstep."""
        bound = watchdog_bound_s(self.plan.timeouts.get("watchdog_s", 0.0), self.plan.ts_s)
        deadline = time.monotonic() + 2.0 * bound + SAFETY_GRACE_S
        while plant.proc.poll() is None and time.monotonic() < deadline:
            if plant.pidfd is not None:
                select.select([plant.pidfd], [], [], max(0.0, deadline - time.monotonic()))
        code = plant.proc.poll()
        if code in SAFETY_EXIT_CODES:
            return self._safety_stop(plant, culprit=dead)
        if code not in (None, 0) and plant.name == PLANT_MONITOR and self._reason_line(plant):
            # an external plant that broke the contract (a NaN, another Ts) is the cause: a reader of its
            # measurement (an estimator refusing the NaN) may have stopped first
            return RunFailed(self._reason_line(plant))
        return self._exited(dead, " during the run")

    def _fail_dead(self, context: str) -> None:
        dead = self._dead()
        if dead:
            raise self._exited(dead[0], context)

    def _stop(self, nodes: list[NodeProcess], grace_s: float = STOP_GRACE_S) -> None:
        """SIGINT to every live node of ``nodes`` at once, then wait for all (bounded, on their pidfds);
        SIGKILL stragglers. How long each took is kept in ``stop_times`` (fault trials read it)."""
        live = [n for n in nodes if n.proc is not None and n.proc.poll() is None]
        t0 = time.monotonic()
        for node in live:
            self.stop_sent[node.name] = t0
            node.proc.send_signal(signal.SIGINT)
            if process_state(node) == "T":  # a stopped process handles SIGINT only once continued
                node.proc.send_signal(signal.SIGCONT)
        deadline = t0 + grace_s
        waiting = {n.pidfd: n for n in live if n.pidfd is not None}
        while waiting and time.monotonic() < deadline:
            ready, _, _ = select.select(list(waiting), [], [], max(0.0, deadline - time.monotonic()))
            for fd in ready:
                node = waiting.pop(fd)
                node.proc.wait()
                self.stop_times[node.name] = time.monotonic() - t0
        for node in live:
            if node.proc.poll() is None:
                try:
                    node.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    self.log(f"{node.name} did not stop within {grace_s} s of SIGINT; killing it")
                    node.proc.kill()
                    node.proc.wait()
                self.stop_times.setdefault(node.name, time.monotonic() - t0)

    def _stop_all(self, at_once: bool) -> None:
        """After a failure, or a completed run (the recorder has every message: nothing is in flight),
        every process stops at once (after a failure the recorder's drain keeps what is in flight); after an
        interrupted run the loop nodes stop one by one in graph order (each finishes its step first, so every
        per-step topic ends on the same step), then the recorder."""
        loop = [n for n in self.processes if RECORDER not in n.hosts]
        recorder = [n for n in self.processes if RECORDER in n.hosts]
        if at_once:
            self._stop(loop + recorder)
        else:
            for node in loop:
                self._stop([node])
            self._stop(recorder)
        for node in self.processes:
            if node.pidfd is not None:
                os.close(node.pidfd)
                node.pidfd = None

    # ----------------------------------------------------------------------------- orchestration
    def _start_graph(self, env: dict[str, str], deadline: float) -> None:
        """Spawn every process, wait until every gated node has announced that its gate is open (its
        :class:`~heli_common.ros.ReadinessGate` publishes on ``topics.READY`` when its publishers have matched
        their readers), then call the driver's ``~/start``. Event-driven: the wait wakes on an announcement, on
        a process's exit (:class:`ExitWatch`) or at the deadline — nothing is polled but the driver's service
        discovery, for which rclpy has no event (docs/decisions.md#start-up). The bringup's node exists before
        the processes start, so its discovery runs while they import."""
        import rclpy
        from std_msgs.msg import String
        from std_srvs.srv import Trigger

        from heli_common.ros import READY_READER_QOS

        rclpy.init(args=[])
        node = rclpy.create_node("heli_bringup")
        watch: ExitWatch | None = None
        try:
            announced: set[str] = set()

            def on_announcement(msg: Any) -> None:
                announced.add(msg.data)

            node.create_subscription(String, topics.READY, on_announcement, READY_READER_QOS)
            gates = {n.name: node.create_client(Trigger, f"/{n.name}/ready") for n in self.nodes if n.gated}
            start = node.create_client(Trigger, f"/{self.plan.driver}/start")
            wake = node.create_guard_condition(lambda: None)
            for proc in self.processes:
                self._spawn(proc, env)
            watch = ExitWatch([p.pidfd for p in self.processes if p.pidfd is not None], wake.trigger)
            pending = [name for name in gates if f"/{name}" not in announced]
            while pending:
                self._fail_dead(" while the graph was starting")
                if time.monotonic() >= deadline:
                    reasons = {name: self._gate_reason(node, gates[name]) for name in pending}
                    raise RunFailed(self._not_connected_line(reasons))
                rclpy.spin_once(node, timeout_sec=max(0.0, deadline - time.monotonic()))
                pending = [name for name in gates if f"/{name}" not in announced]
            self._graph_ready(node, deadline)
            while not start.service_is_ready():
                self._fail_dead(" while the graph was starting")
                if time.monotonic() >= deadline:
                    what = "external plant " if self.plan.external_plant else ""
                    raise RunFailed(
                        f"{what}{self.plan.driver} ~/start service (std_srvs/Trigger) not available within "
                        f"{self.plan.timeouts['startup_s']} s"
                    )
                rclpy.spin_once(node, timeout_sec=min(SERVICE_POLL_S, max(0.0, deadline - time.monotonic())))
            # ~/start is idempotent ("already started"), so a call whose response was lost (it can be, while
            # the service's reply writer and our reader still discover each other) is simply made again.
            response = None
            while response is None and time.monotonic() < deadline:
                self._fail_dead(" while the graph was starting")
                response = self._call(node, start, min(deadline, time.monotonic() + START_CALL_RETRY_S))
            if response is None or not response.success:
                raise RunFailed(
                    f"{self.plan.driver} refused to start: {None if response is None else response.message}"
                )
        finally:
            if watch is not None:
                watch.close()
            node.destroy_node()
            rclpy.try_shutdown()

    def _not_connected_line(self, reasons: dict[str, str]) -> str:
        """The start-up failure: every gate not open with its reason; an external plant that never appeared
        first, by name (docs/plant.md)."""
        line = f"graph not connected within {self.plan.timeouts['startup_s']} s; waiting on: " + "; ".join(
            f"{name} ({why})" for name, why in reasons.items()
        )
        if self.plan.external_plant and PLANT_MONITOR in reasons:
            domain = os.environ.get("ROS_DOMAIN_ID", "?")
            line = (
                f"external plant '{self.plan.external_plant}' did not appear within {self.plan.timeouts['startup_s']} s"
                f": no publisher on {topics.MEASUREMENT} (start it with ROS_DOMAIN_ID={domain}; docs/plant.md); " + line
            )
        return line

    def _graph_ready(self, node: Any, deadline: float) -> None:
        """Called once every gated node has announced its gate open, before the driver's ``~/start``, with
        the bringup's node: nothing has stepped yet. Does nothing here; a subclass may inspect the graph
        (the tests ask the nodes for their parameters through it)."""

    def _gate_reason(self, node: Any, client: Any) -> str:
        """Why a gate is not open, from its ``~/ready`` (one call, bounded): for the start-up failure line."""
        if not client.service_is_ready():
            return "no ~/ready service yet"
        response = self._call(node, client, time.monotonic() + GATE_REASON_TIMEOUT_S)
        return "no answer from ~/ready" if response is None else response.message

    def _call(self, node: Any, client: Any, deadline: float):
        import rclpy
        from std_srvs.srv import Trigger

        future = client.call_async(Trigger.Request())
        rclpy.spin_until_future_complete(
            node, future, timeout_sec=min(SERVICE_CALL_TIMEOUT_S, max(0.1, deadline - time.monotonic()))
        )
        return future.result() if future.done() else None

    def _supervise(self, run_deadline: float | None) -> None:
        plant = next(n for n in self.processes if self.plan.finishing_node in n.hosts)
        recorder = next(n for n in self.processes if RECORDER in n.hosts)
        if plant is recorder:  # composed: the process ends when both are done, or on the first failure
            while plant.proc.poll() is None:
                if run_deadline is not None and time.monotonic() > run_deadline:
                    raise RunFailed(f"run exceeded its wall-time limit of {self.plan.timeouts['run_s']} s")
                self._wait_any_exit(1.0)
            if plant.proc.returncode != 0:
                raise self._exited(plant, "")
            return
        while plant.proc.poll() is None:
            for n in self._dead():
                if n is recorder and n.proc.returncode == 0:
                    continue  # complete before the plant finished its exit handshake
                if (
                    n is not plant
                    and n is not recorder
                    and n.name != VIEWER
                    and (self._realtime or self.plan.external_plant)
                ):
                    raise self._await_plant_safety(plant, n)  # the plant's watchdog stops the rotors first
                if n is not plant:
                    raise self._exited(n, " during the run")
            if run_deadline is not None and time.monotonic() > run_deadline:
                raise RunFailed(f"run exceeded its wall-time limit of {self.plan.timeouts['run_s']} s")
            self._wait_any_exit(1.0)
        if plant.proc.returncode != 0:
            # A process killed by a signal is the cause, not the plant that failed after it (e.g. a publish that
            # fails once a reliable reader is gone): both may have died before this loop looked.
            killed = [n for n in self._dead() if n is not plant and n.proc.returncode < 0]
            if plant.proc.returncode in SAFETY_EXIT_CODES:
                raise self._safety_stop(plant, culprit=killed[0] if killed else None)
            raise self._exited(killed[0] if killed else plant, " during the run" if killed else "")
        drain_deadline = time.monotonic() + self.plan.timeouts["drain_s"]
        while recorder.proc.poll() is None and time.monotonic() < drain_deadline:
            for n in self._dead():
                if n.proc.returncode != 0:
                    raise self._exited(n, " after the plant finished")
            self._wait_any_exit(min(1.0, drain_deadline - time.monotonic()))
        if recorder.proc.poll() is None:
            raise RunFailed(
                f"recorder did not receive all messages within {self.plan.timeouts['drain_s']} s "
                f"after the plant finished; its last lines:\n{recorder.tail(3)}"
            )
        if recorder.proc.returncode != 0:
            raise self._exited(recorder, "")

    def run(self) -> RunResult:
        for sub in ("params", "logs"):
            (self.run_dir / sub).mkdir(parents=True, exist_ok=True)
        (self.run_dir / "scenario.yaml").write_text(self.plan.source_text, encoding="utf-8")
        self.nodes, recorded = self.plan.nodes, self.plan.recorded
        self.processes = self._plan_processes()
        expected = dict.fromkeys(recorded, self.plan.n_steps)
        lease = DomainLease(self.preferred_domain)
        if lease.note:
            self.log(lease.note)
        env = dds_environment(
            dict(
                os.environ,
                ROS_DOMAIN_ID=str(lease.domain_id),
                ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                PYTHONUNBUFFERED="1",
                **{PARENT_PID_ENV: str(os.getpid())},
            )
        )
        # The bringup's own participant (its readiness subscription, its ~/start client) is discovered with the
        # nodes' DDS settings too: in the run's domain, with the run's profile (heli_bringup.dds).
        own = {k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", PROFILES_ENV)}
        saved_env = {k: os.environ.get(k) for k in own}
        os.environ.update(own)
        self.log(f"{self.plan.headline}, ROS_DOMAIN_ID={lease.domain_id}")
        exit_code, failure = 0, ""
        t_start = time.monotonic()
        wall_s = 0.0
        completed = False
        previous_sigint = self._catch_interrupts()
        try:
            self._start_graph(env, time.monotonic() + self.plan.timeouts["startup_s"])
            t_start = time.monotonic()
            self.log(f"graph connected; {self.plan.driver} started (run directory {self.run_dir})")
            run_limit = self.plan.timeouts["run_s"]
            self._supervise(t_start + run_limit if run_limit > 0 else None)
            wall_s = time.monotonic() - t_start
            completed = True
        except DiskFull as exc:
            exit_code, failure = EXIT_DISK_FULL, str(exc)
            wall_s = time.monotonic() - t_start
        except RunFailed as exc:
            self._stopping = True
            exit_code, failure = exc.exit_code, str(exc)
            wall_s = time.monotonic() - t_start
            self.log(f"run {'stopped' if exc.exit_code in SAFETY_EXIT_CODES else 'failed'}: {exc}")
        except KeyboardInterrupt:
            self._stopping = True  # from here on a Ctrl-C is counted, never raised (_on_interrupt)
            exit_code, failure = EXIT_INTERRUPTED, "interrupted (Ctrl-C)"
            wall_s = time.monotonic() - t_start
            self.log("interrupted; stopping all nodes, closing the bag")
        finally:
            self._stopping = True
            t_stop = time.monotonic()
            self._stop_all(at_once=completed or exit_code in (EXIT_RUN_FAILED, EXIT_DISK_FULL, *SAFETY_EXIT_CODES))
            stop_s = time.monotonic() - t_stop
            if previous_sigint is not None:
                signal.signal(signal.SIGINT, previous_sigint)
            lease.release()
            for k, v in saved_env.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        notes = list(self.plan.notes) + ([] if exit_code == EXIT_DISK_FULL else self._recover_bag_if_recorder_died())
        if (self.bag_path / "metadata.yaml").exists():
            try:
                (self.bag_path / "scenario.yaml").write_text(self.plan.source_text, encoding="utf-8")
            except OSError as exc:  # a full disk: the scenario is in metadata.yaml's custom_data too
                notes.append(f"bag/scenario.yaml not written: {exc.strerror}")
        counts = {t: c for t, c in bag_message_counts(self.bag_path).items() if t in expected}  # events uncounted
        if exit_code == EXIT_DISK_FULL:
            failure = self._disk_full_line(counts.get(self.plan.step_topic, 0))
        if exit_code == 0 and counts != expected:
            exit_code, failure = EXIT_RUN_FAILED, f"message counts differ from {self.plan.n_steps} per topic"
        if self.plan.realtime_settings.enabled:
            notes += realtime_process_lines(self.processes)
        if self.plan.realtime and counts.get(self.plan.step_topic):  # an external plant has no /heli/timing
            notes += realtime_notes(self.bag_path, self.plan.ts_s)
        steps_run = counts.get(self.plan.step_topic, 0)
        return RunResult(
            exit_code,
            self.run_dir,
            self.bag_path,
            self.plan.n_steps,
            wall_s,
            counts,
            expected,
            failure,
            ts_s=self.plan.ts_s,
            steps_run=steps_run,
            stop_s=stop_s,
            notes=notes,
        )

    # ------------------------------------------------------------------------------------ Ctrl-C
    def _catch_interrupts(self) -> Any:
        """Ctrl-C during the run (main thread only): the first raises KeyboardInterrupt (the run stops as
        before); any that comes while the run is stopping is :meth:`_on_interrupt`'s. Returns the handler to
        restore (None: not the main thread, nothing installed)."""
        if threading.current_thread() is not threading.main_thread():
            return None
        return signal.signal(signal.SIGINT, self._on_interrupt)

    def _on_interrupt(self, signum: int, frame: Any) -> None:
        """SIGINT, as ROS 2 launch handles a repeated one: one line, and the stop goes on; once more, SIGKILL to
        every node process still running (the recorder's bag is then recovered from what reached the disk)."""
        self.interrupts += 1
        if not self._stopping:
            self._stopping = True
            raise KeyboardInterrupt
        self._stop_interrupts += 1
        live = [n for n in self.processes if n.proc is not None and n.proc.poll() is None]
        if self._stop_interrupts == 1 and live:
            print(
                f"[bringup] Ctrl-C again: still stopping {len(live)} node process(es) "
                f"({', '.join(n.name for n in live)}); "
                "Ctrl-C once more kills them",
                file=sys.stderr,
                flush=True,
            )
            return
        if live:
            print(
                f"[bringup] Ctrl-C a third time: SIGKILL to {', '.join(n.name for n in live)}",
                file=sys.stderr,
                flush=True,
            )
            for node in live:
                node.proc.kill()

    def _disk_full_line(self, steps_recorded: int) -> str:
        from heli_bringup.bag_storage import free_bytes

        head = f"disk full: {self.run_dir} ({free_bytes(self.run_dir)} bytes free); the run stopped"
        if not steps_recorded:
            return f"{head} before any step was recorded"
        return (
            f"{head}, last step recorded {steps_recorded - 1} of {self.plan.n_steps}; the bag is readable as it stands"
        )

    def _recover_bag_if_recorder_died(self) -> list[str]:
        """The recorder died (SIGKILL, crash, killed after the stop grace): rebuild a complete bag from what
        reached disk (everything but the chunk in memory, see heli_bringup.bag_recover) and say so."""
        from heli_bringup.bag_recover import BagRecoveryError, recover_bag

        recorder = next((n for n in self.processes if RECORDER in n.hosts), None)
        if recorder is None or recorder.proc is None or recorder.proc.returncode == 0:
            return []
        if not self.bag_path.is_dir():
            return []
        code = recorder.proc.returncode
        how = f"killed by {signal.Signals(-code).name}" if code < 0 else f"exit code {code}"
        try:
            recovery = recover_bag(self.bag_path)  # in place when the disk has no room for a copy
        except (BagRecoveryError, OSError) as exc:
            self.log(f"recorder died ({how}); bag not recoverable: {exc}")
            return [f"recorder died ({how}); bag not recoverable: {exc}"]
        if not recovery.changed:
            return []
        self.log(f"recorder died ({how}); {recovery.describe()}")
        return [
            f"recorder died ({how}); bag recovered: {recovery.messages} messages "
            f"({recovery.per_topic()}), {recovery.bytes_dropped} bytes of a partial chunk dropped, "
            f"original MCAP kept as {recovery.truncated_path.name if recovery.truncated_path else '-'}"
        ]


class ExitWatch:
    """Calls ``wake`` (once) when any of the processes of ``pidfds`` exits: a thread blocked on their pidfds and
    on a pipe that :meth:`close` writes to end it. It wakes the supervisor's rclpy wait during the start-up."""

    def __init__(self, pidfds: list[int], wake: Any) -> None:
        self._stop_r, self._stop_w = os.pipe()
        self._thread = threading.Thread(target=self._run, args=(pidfds, wake), name="exit-watch", daemon=True)
        self._thread.start()

    def _run(self, pidfds: list[int], wake: Any) -> None:
        ready, _, _ = select.select([*pidfds, self._stop_r], [], [])
        if self._stop_r not in ready:
            wake()

    def close(self) -> None:
        os.write(self._stop_w, b"x")
        self._thread.join()
        os.close(self._stop_r)
        os.close(self._stop_w)


def realtime_notes(bag_path: Path, ts_s: float) -> list[str]:
    """Real-time runs: the plant's schedule — lateness p50 / p99 / p99.9 / max, the misses by cause and when they
    fell, the loop nodes' compute (:mod:`heli_common.step_timing`, from /heli/timing and /heli/timing/<node>) —
    and the measurement rate as `ros2 topic hz` shows it, from the bag."""
    import numpy as np

    from heli_common.bags import read_bag
    from heli_common.step_timing import summarise

    node_topics = topics.NODE_TIMING_TOPICS
    data = read_bag(bag_path, [topics.TIMING, topics.MEASUREMENT, *node_topics.values()])
    timing = data.get(topics.TIMING, {})
    lines = []
    if timing:
        nodes = {name: data[topic] for name, topic in node_topics.items() if topic in data}
        lines += summarise(timing, ts_s, nodes).lines()
    meas = data.get(topics.MEASUREMENT, {})
    if meas and len(meas.get("log_time_ns", [])) > 2:
        periods = np.diff(np.asarray(meas["log_time_ns"], dtype=float)) * 1e-9
        lines.append(
            f"{topics.MEASUREMENT}: average rate {1.0 / periods.mean():.3f} Hz, min {periods.min():.4f}s "
            f"max {periods.max():.4f}s std dev {periods.std():.5f}s window {periods.size}"
        )
    return lines


def realtime_process_lines(processes: list[NodeProcess]) -> list[str]:
    """The one line each loop process wrote about its real-time settings (heli_common.realtime: what was applied,
    what was refused and why), from its log."""
    out = []
    for proc in processes:
        if proc.log_path is None or not proc.log_path.exists():
            continue
        for line in proc.log_path.read_text(encoding="utf-8", errors="replace").splitlines():
            if line.startswith(f"[INFO] {REALTIME_LINE_PREFIX} ("):
                out.append(line.removeprefix("[INFO] "))
    return out


def process_state(node: NodeProcess) -> str:
    """The kernel's one-letter state of a node's process ('R', 'S', 'T' = stopped, ...; '' if gone)."""
    if node.proc is None or node.proc.poll() is not None:
        return ""
    try:
        stat = Path(f"/proc/{node.proc.pid}/stat").read_text(encoding="ascii")
    except OSError:
        return ""
    return stat.rsplit(")", 1)[1].split()[0]


def bag_message_counts(bag_path: Path) -> dict[str, int]:
    """Per-topic message counts from a closed bag's metadata (empty if there is no readable bag)."""
    from rosbags.rosbag2 import Reader, ReaderError

    if not (bag_path / "metadata.yaml").exists():
        return {}
    try:
        with Reader(bag_path) as reader:
            return {c.topic: c.msgcount for c in reader.connections}
    except ReaderError:
        return {}


def default_run_dir(root: Path, scenario: Scenario) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S-%f")
    return root / f"{scenario.name}-{stamp}"


def run_scenario(
    scenario: Scenario | RunPlan, run_dir: Path, domain_id: int | None = None, echo: bool = True
) -> RunResult:
    return Runner(scenario, run_dir, domain_id=domain_id, echo=echo).run()
