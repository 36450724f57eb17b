"""The Python bringup: start each node of a scenario as its own process, wait until the graph is connected,
start the plant, supervise, stop everything cleanly, and summarise the run.

* Isolation: a private ``ROS_DOMAIN_ID`` per run (allocated with a lock file, so parallel runs never share
  one) and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``.
* Connection: every node with publishers answers ``~/ready`` once its publishers have matched the number of
  subscriptions the scenario implies (recorder included); only then is ``/plant/start`` called. All waits
  are bounded (``timeouts.startup_s``) and event-driven (rclpy spin / pidfd select), never fixed sleeps.
* Supervision: any process exiting before the run is complete stops the run; the bringup names it, shows
  its last log lines and exits non-zero. Stopping sends SIGINT to the loop nodes first and to the recorder
  last, so the bag is always closed and readable. Ctrl-C does the same.
"""
from __future__ import annotations

import fcntl
import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import yaml

from heli_bringup.scenario import Scenario
from heli_common import topics

DOMAIN_ID_RANGE = range(1, 102)        # 0 is the machine default; 101 is the Linux maximum
DOMAIN_LOCK_DIR = Path("/tmp/heli-sil-domains")
LOG_TAIL_LINES = 25
STOP_GRACE_S = 10.0
READY_POLL_S = 0.05
SERVICE_CALL_TIMEOUT_S = 5.0
EXIT_RUN_FAILED = 1
EXIT_INTERRUPTED = 130
EXIT_SETUP_FAILED = 3


@dataclass
class NodeProcess:
    name: str
    module: str
    params: dict[str, Any]
    gated: bool = True                 # answers ~/ready
    proc: subprocess.Popen | None = None
    pidfd: int | None = None
    log_path: Path | None = None

    def tail(self, lines: int = LOG_TAIL_LINES) -> str:
        if self.log_path is None or not self.log_path.exists():
            return "(no log)"
        text = self.log_path.read_text(encoding="utf-8", errors="replace").splitlines()
        return "\n".join(text[-lines:]) if text else "(empty log)"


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
    sim_s: float = 0.0

    @property
    def real_time_factor(self) -> float:
        return 0.0 if self.wall_s <= 0 else self.sim_s / self.wall_s

    def summary(self) -> str:
        lines = [f"run directory : {self.run_dir}",
                 f"bag           : {self.bag_path}",
                 f"steps         : {self.n_steps} ({self.sim_s:.3f} s simulated)",
                 f"wall time     : {self.wall_s:.2f} s (plant start to recorder close)",
                 f"real-time x   : {self.real_time_factor:.1f}",
                 f"steps per s   : {self.n_steps / self.wall_s if self.wall_s > 0 else 0.0:.0f}",
                 "messages      :"]
        for topic in sorted(self.expected_counts):
            got = self.counts.get(topic, 0)
            mark = "" if got == self.expected_counts[topic] else f"   (expected {self.expected_counts[topic]})"
            lines.append(f"  {topic:<40s} {got}{mark}")
        lines.append("result        : " + ("OK" if self.exit_code == 0 else f"FAILED ({self.failure})"))
        return "\n".join(lines)


# ----------------------------------------------------------------------------------------- the graph
def estimator_node_name(estimator: str, shadow: bool) -> str:
    return f"estimator_{estimator}" if shadow else "estimator"


def estimator_process(choice, shadow: bool, ts_s: float, readers: int) -> NodeProcess:
    """An estimator node: in the loop on /heli/estimate, or in shadow on /heli/shadow/<name>/estimate."""
    return NodeProcess(estimator_node_name(choice.name, shadow), "heli_estimator.estimator_node", {
        "estimator": choice.name,
        "options_yaml": yaml.safe_dump(choice.options) if choice.options else "",
        "output_topic": topics.shadow_estimate_topic(choice.name) if shadow else topics.ESTIMATE,
        "ts_s": ts_s,
        "min_subscribers.estimate": readers,
    })


def recorder_process(bag_path: Path, recorded: dict[str, str], n_steps: int, source_text: str) -> NodeProcess:
    return NodeProcess("recorder", "heli_bringup.recorder", {
        "bag_path": str(bag_path),
        "topics": list(recorded),
        "types": list(recorded.values()),
        "expected_messages": n_steps,
        "scenario_yaml": source_text,
    }, gated=False)


def build_graph(s: Scenario, bag_path: Path) -> tuple[list[NodeProcess], dict[str, str]]:
    """Processes of a scenario with their parameters, and the recorded topics with their types."""
    from heli_estimator.core.base import needs_truth

    recorded: dict[str, str] = {t: topics.MSG_TYPES[t] for t in (topics.MEASUREMENT, topics.PLANT_TRUTH,
                                                                   topics.CLOCK, topics.COMMAND)}
    estimators = ([(s.estimator, False)] if s.estimator else []) + [(c, True) for c in s.shadow_estimators]
    controller_uses_estimate = False
    nodes: list[NodeProcess] = []
    if s.loop == "controller":
        from heli_controller.core.controller import ControllerConfig

        config = ControllerConfig.from_mapping(s.controller, where="field 'controller'")
        controller_uses_estimate = config.needs_estimate
        if controller_uses_estimate and s.estimator is None:
            raise ValueError(f"scenario {s.name}: scheme {config.scheme!r} needs an estimator (field 'estimator')")
        recorded[topics.TRACKING] = topics.MSG_TYPES[topics.TRACKING]

    n_measurement_readers = 1 + 1 + len(estimators)          # recorder, loop node, estimators
    n_truth_readers = 1 + sum(needs_truth(c.name) for c, _ in estimators)
    nodes.append(NodeProcess("plant", "heli_plant.plant_node", dict(s.plant) | {
        "min_subscribers.measurement": n_measurement_readers,
        "min_subscribers.truth": n_truth_readers,
        "min_subscribers.clock": 1,
    }))
    for choice, shadow in estimators:
        node = estimator_process(choice, shadow, s.ts_s,
                                 readers=1 + (1 if (not shadow and controller_uses_estimate) else 0))
        recorded[node.params["output_topic"]] = topics.MSG_TYPES[topics.ESTIMATE]
        nodes.append(node)
    if s.loop == "scripted":
        nodes.append(NodeProcess("scripted_commander", "heli_controller.scripted_commander",
                                 dict(s.scripted) | {"min_subscribers.command": 2}))
    else:
        nodes.append(NodeProcess("controller", "heli_controller.controller_node", {
            "ts_s": s.ts_s,
            "options_yaml": yaml.safe_dump(s.controller) if s.controller else "",
            "min_subscribers.command": 2,
            "min_subscribers.tracking": 1,
        }))
    nodes.insert(0, recorder_process(bag_path, recorded, s.n_steps, s.source_text))
    return nodes, recorded


# ------------------------------------------------------------------------------------------ domains
class DomainLease:
    """An exclusive ROS_DOMAIN_ID for this run, held by an flock on /tmp/heli-sil-domains/<id>.lock."""

    def __init__(self, preferred: int | None = None):
        DOMAIN_LOCK_DIR.mkdir(parents=True, exist_ok=True)
        candidates = [preferred] if preferred is not None else list(DOMAIN_ID_RANGE)
        start = os.getpid() % len(candidates)
        for domain in candidates[start:] + candidates[:start]:
            fh = open(DOMAIN_LOCK_DIR / f"{domain}.lock", "w")
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                fh.close()
                continue
            self.domain_id, self._fh = domain, fh
            return
        raise RuntimeError(f"no free ROS_DOMAIN_ID in {candidates[0]}..{candidates[-1]}")

    def release(self) -> None:
        fcntl.flock(self._fh, fcntl.LOCK_UN)
        self._fh.close()


def write_params_file(path: Path, node: NodeProcess) -> None:
    path.write_text(yaml.safe_dump({f"/{node.name}": {"ros__parameters": node.params}}, sort_keys=False),
                    encoding="utf-8")


# ---------------------------------------------------------------------------------------- the runner
class RunFailed(RuntimeError):
    pass


@dataclass
class RunPlan:
    """What a run starts and expects: its processes, the recorded topics, N, and the node that drives the
    steps (``plant`` for a scenario, ``player`` for a bag replay; it is started last via ``~/start``)."""

    name: str
    headline: str
    nodes: list[NodeProcess]
    recorded: dict[str, str]
    n_steps: int
    ts_s: float
    executor: str
    timeouts: dict[str, float]
    source_text: str
    driver: str = "plant"


def scenario_plan(s: Scenario, bag_path: Path) -> RunPlan:
    nodes, recorded = build_graph(s, bag_path)
    headline = (f"scenario '{s.name}': {s.n_steps} steps at Ts={s.ts_s} s, {s.mode}, loop={s.loop}, "
                f"estimators={s.estimator_names() or 'none'}")
    return RunPlan(s.name, headline, nodes, recorded, s.n_steps, s.ts_s, s.executor, s.timeouts, s.source_text)


class Runner:
    def __init__(self, plan: RunPlan | Scenario, run_dir: Path, domain_id: int | None = None, echo: bool = True):
        self.run_dir = run_dir
        self.bag_path = run_dir / "bag"
        self.plan = plan if isinstance(plan, RunPlan) else scenario_plan(plan, self.bag_path)
        self.echo = echo
        self.preferred_domain = domain_id
        self.nodes: list[NodeProcess] = []

    def log(self, text: str) -> None:
        if self.echo:
            print(f"[bringup] {text}", flush=True)

    # -------------------------------------------------------------------------------- processes
    def _spawn(self, node: NodeProcess, env: dict[str, str]) -> None:
        params_path = self.run_dir / "params" / f"{node.name}.yaml"
        write_params_file(params_path, node)
        node.log_path = self.run_dir / "logs" / f"{node.name}.log"
        cmd = [sys.executable, "-m", node.module, f"--executor={self.plan.executor}",
               "--ros-args", "-r", f"__node:={node.name}", "--params-file", str(params_path)]
        with open(node.log_path, "w", encoding="utf-8") as log:
            node.proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                         env=env, start_new_session=True)
        node.pidfd = os.pidfd_open(node.proc.pid)

    def _dead(self) -> list[NodeProcess]:
        return [n for n in self.nodes if n.proc is not None and n.proc.poll() is not None]

    def _wait_any_exit(self, timeout_s: float) -> None:
        fds = [n.pidfd for n in self.nodes if n.proc is not None and n.proc.returncode is None]
        if fds:
            select.select(fds, [], [], max(0.0, timeout_s))

    @staticmethod
    def _exited(n: NodeProcess, context: str) -> RunFailed:
        """The failure for a process that exited when it should not have: name, code, last log lines."""
        return RunFailed(f"process '{n.name}' exited with code {n.proc.returncode}{context}; "
                         f"its last log lines:\n{n.tail()}")

    def _fail_dead(self, context: str) -> None:
        dead = self._dead()
        if dead:
            raise self._exited(dead[0], context)

    def _stop(self, node: NodeProcess, grace_s: float = STOP_GRACE_S) -> None:
        if node.proc is None or node.proc.poll() is not None:
            return
        node.proc.send_signal(signal.SIGINT)
        try:
            node.proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            self.log(f"{node.name} did not stop within {grace_s} s of SIGINT; killing it")
            node.proc.kill()
            node.proc.wait()

    def _stop_all(self) -> None:
        for node in self.nodes:
            if node.name != "recorder":
                self._stop(node)
        for node in self.nodes:
            if node.name == "recorder":
                self._stop(node)
        for node in self.nodes:
            if node.pidfd is not None:
                os.close(node.pidfd)
                node.pidfd = None

    # ----------------------------------------------------------------------------- orchestration
    def _wait_ready_and_start(self, deadline: float) -> None:
        import rclpy
        from std_srvs.srv import Trigger

        rclpy.init(args=[])
        node = rclpy.create_node("heli_bringup")
        try:
            pending = {n.name: node.create_client(Trigger, f"/{n.name}/ready") for n in self.nodes if n.gated}
            last_reason: dict[str, str] = {}
            while pending:
                self._fail_dead(" while the graph was starting")
                if time.monotonic() > deadline:
                    raise RunFailed(f"graph not connected within {self.plan.timeouts['startup_s']} s; waiting on: "
                                    + "; ".join(f"{k} ({last_reason.get(k, 'no ~/ready service yet')})"
                                                for k in pending))
                for name, client in list(pending.items()):
                    if not client.service_is_ready():
                        continue
                    response = self._call(node, client, deadline)
                    if response is not None and response.success:
                        del pending[name]
                        node.destroy_client(client)
                    elif response is not None:
                        last_reason[name] = response.message
                rclpy.spin_once(node, timeout_sec=READY_POLL_S)
            start = node.create_client(Trigger, f"/{self.plan.driver}/start")
            if not start.wait_for_service(timeout_sec=max(0.1, deadline - time.monotonic())):
                raise RunFailed(f"{self.plan.driver} ~/start service not available")
            response = self._call(node, start, deadline)
            if response is None or not response.success:
                raise RunFailed(f"{self.plan.driver} refused to start: "
                                f"{None if response is None else response.message}")
        finally:
            node.destroy_node()
            rclpy.try_shutdown()

    def _call(self, node, client, deadline: float):
        import rclpy
        from std_srvs.srv import Trigger

        future = client.call_async(Trigger.Request())
        rclpy.spin_until_future_complete(node, future,
                                         timeout_sec=min(SERVICE_CALL_TIMEOUT_S, max(0.1, deadline - time.monotonic())))
        return future.result() if future.done() else None

    def _supervise(self, run_deadline: float | None) -> None:
        plant = next(n for n in self.nodes if n.name == self.plan.driver)
        recorder = next(n for n in self.nodes if n.name == "recorder")
        while plant.proc.poll() is None:
            for n in self._dead():
                if n is recorder and n.proc.returncode == 0:
                    continue  # complete before the plant finished its exit handshake
                if n is not plant:
                    raise self._exited(n, " during the run")
            if run_deadline is not None and time.monotonic() > run_deadline:
                raise RunFailed(f"run exceeded its wall-time limit of {self.plan.timeouts['run_s']} s")
            self._wait_any_exit(1.0)
        if plant.proc.returncode != 0:
            raise self._exited(plant, "")
        drain_deadline = time.monotonic() + self.plan.timeouts["drain_s"]
        while recorder.proc.poll() is None and time.monotonic() < drain_deadline:
            for n in self._dead():
                if n.proc.returncode != 0:
                    raise self._exited(n, " after the plant finished")
            self._wait_any_exit(min(1.0, drain_deadline - time.monotonic()))
        if recorder.proc.poll() is None:
            raise RunFailed(f"recorder did not receive all messages within {self.plan.timeouts['drain_s']} s "
                            f"after the plant finished")
        if recorder.proc.returncode != 0:
            raise self._exited(recorder, "")

    def run(self) -> RunResult:
        for sub in ("params", "logs"):
            (self.run_dir / sub).mkdir(parents=True, exist_ok=True)
        (self.run_dir / "scenario.yaml").write_text(self.plan.source_text, encoding="utf-8")
        self.nodes, recorded = self.plan.nodes, self.plan.recorded
        expected = {t: self.plan.n_steps for t in recorded}
        lease = DomainLease(self.preferred_domain)
        env = dict(os.environ, ROS_DOMAIN_ID=str(lease.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                   PYTHONUNBUFFERED="1")
        saved_env = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
        os.environ.update(ROS_DOMAIN_ID=env["ROS_DOMAIN_ID"], ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        self.log(f"{self.plan.headline}, ROS_DOMAIN_ID={lease.domain_id}")
        exit_code, failure = 0, ""
        t_start = time.monotonic()
        wall_s = 0.0
        try:
            for node in self.nodes:
                self._spawn(node, env)
            self._wait_ready_and_start(time.monotonic() + self.plan.timeouts["startup_s"])
            t_start = time.monotonic()
            self.log(f"graph connected; {self.plan.driver} started (run directory {self.run_dir})")
            run_limit = self.plan.timeouts["run_s"]
            self._supervise(t_start + run_limit if run_limit > 0 else None)
            wall_s = time.monotonic() - t_start
        except RunFailed as exc:
            exit_code, failure = EXIT_RUN_FAILED, str(exc)
            wall_s = time.monotonic() - t_start
            self.log(f"run failed: {exc}")
        except KeyboardInterrupt:
            exit_code, failure = EXIT_INTERRUPTED, "interrupted (Ctrl-C)"
            wall_s = time.monotonic() - t_start
            self.log("interrupted; stopping all nodes, closing the bag")
        finally:
            self._stop_all()
            lease.release()
            for k, v in saved_env.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        if (self.bag_path / "metadata.yaml").exists():
            (self.bag_path / "scenario.yaml").write_text(self.plan.source_text, encoding="utf-8")
        counts = bag_message_counts(self.bag_path)
        if exit_code == 0 and counts != expected:
            exit_code, failure = EXIT_RUN_FAILED, f"message counts differ from {self.plan.n_steps} per topic"
        return RunResult(exit_code, self.run_dir, self.bag_path, self.plan.n_steps, wall_s, counts, expected, failure,
                         sim_s=self.plan.n_steps * self.plan.ts_s)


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


def run_scenario(scenario: Scenario | RunPlan, run_dir: Path, domain_id: int | None = None,
                 echo: bool = True) -> RunResult:
    return Runner(scenario, run_dir, domain_id=domain_id, echo=echo).run()
