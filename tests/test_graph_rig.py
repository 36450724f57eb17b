"""The plant as the third swappable part, safely (docs/plant.md): a plant the user starts — the rig emulator
(examples/rig_emulator) — through the whole chain (the CNN scheme, the recorder, the report, a replay into
another estimator); an external plant that never appears, samples at another Ts or publishes NaN: one line, a
readable bag, nothing left running; the command watchdog when the controller is SIGKILLed in real time (heli-sil's
plant and the emulator: zero PWM within 2·Ts of the last command by the bag's stamps, the run's own exit code
naming the controller); the e-stop from `heli-sil estop` and from the viewer's panel; a second and a third
Ctrl-C while a run stops. Real time, runs of 1-3 s simulated."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from foxglove_client import FoxgloveClient, wait_for_endpoint
from graph_util import assert_readable, scenario
from heli_analysis.report import build_report
from heli_bringup.fault_trials import run_children
from heli_bringup.graph import VIEWER_ENDPOINT_FILE, scenario_plan
from heli_bringup.replay import replay_plan
from heli_bringup.supervisor import Runner, RunResult, run_scenario
from heli_common import topics
from heli_common.bags import read_bag
from heli_common.domains import DomainLease
from heli_common.faults import FAULTS_ENV
from heli_plant.core.safety import EXIT_ESTOP, EXIT_WATCHDOG
from heli_sim.scenario import estimator_choice, load_scenario

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "rig_emulator"
CLI = [sys.executable, "-m", "heli_sil"]
STOP_WAIT_S = 60.0
# Where the watchdog is not what a test is about, a bound this machine's load never reaches (2·Ts is the
# default; a loaded 2-core machine lags a CNN chain by 2 periods now and then, and the watchdog rightly stops).
CALM = {"timeouts": {"watchdog_s": 1.0}}
CALM_RIG = ("-p", "watchdog_s:=1.0")
RIG_MEASUREMENT_READERS = 4


def free_domain() -> int:
    lease = DomainLease()
    domain = lease.domain_id
    lease.release()
    return domain


class Emulator:
    """The rig emulator as a user starts it: its own process on the run's domain (``--ros-args`` as given)."""

    def __init__(self, domain: int, *ros_args: str, environ: dict[str, str] | None = None):
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        env.update(environ or {})
        # Measurement(0) once the run's 4 readers of /heli/measurement (recorder, estimator, controller, monitor)
        # are matched to the emulator's publisher: the graph alone may not show the last one yet (docs/plant.md)
        readers = ("-p", f"measurement_subscribers:={RIG_MEASUREMENT_READERS}")
        cmd = [sys.executable, str(EXAMPLE / "rig_emulator_node.py"), "--ros-args", *readers, *ros_args]
        self.proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.log = ""

    def stop(self) -> str:
        """SIGINT (as Ctrl-C would), then its log; a driver that hangs in DDS teardown must not outlive the test."""
        self.proc.send_signal(signal.SIGINT)
        try:
            self.log, _ = self.proc.communicate(timeout=STOP_WAIT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.log, _ = self.proc.communicate(timeout=STOP_WAIT_S)
        return self.log


def rig_scenario(**overrides: Any):
    return load_scenario(EXAMPLE / "rig_cnn.yaml", {"duration_s": 2.0} | CALM | overrides)


def run_with_emulator(tmp_path: Path, s: Any, *ros_args: str, environ: dict[str, str] | None = None):
    domain = free_domain()
    emulator = Emulator(domain, *ros_args, environ=environ)
    try:
        runner = Runner(s, tmp_path / "run", domain_id=domain, echo=False)
        result = runner.run()
    finally:
        log = emulator.stop()
    return runner, result, log, emulator.proc.returncode


def one_line(result: RunResult) -> str:
    assert "\n" not in result.failure, result.failure
    return result.failure


# --------------------------------------------------------------------------------------- the whole chain
def test_the_rig_emulator_through_the_whole_chain(tmp_path):
    s = rig_scenario()
    runner, result, log, code = run_with_emulator(tmp_path, s, *CALM_RIG)
    assert {n.name for n in runner.plan.nodes} == {"recorder", "estimator", "controller", "plant_monitor"}
    assert result.exit_code == 0, result.summary() + log
    assert result.counts == dict.fromkeys(
        (topics.MEASUREMENT, topics.COMMAND, topics.ESTIMATE, topics.TRACKING), s.n_steps
    )
    assert code == 0 and "amplifier enabled" in log and "0 PWM written, amplifier disabled (exit)" in log, log
    assert any("average rate" in note for note in result.notes), result.notes
    bag = read_bag(result.bag_path)
    assert topics.PLANT_TRUTH not in bag and topics.CLOCK not in bag  # a rig has neither
    m = bag[topics.MEASUREMENT]
    assert list(m["step"]) == list(range(s.n_steps))
    assert np.allclose(m["header.stamp_s"], m["step"] * s.ts_s, atol=1e-9)  # its own clock: k·Ts
    counts = np.asarray(m["theta_rad"]) / (2 * np.pi / 2880)  # its own encoders: 2880 counts/rev on pitch
    assert np.allclose(counts, np.round(counts), atol=1e-6)
    assert float(np.max(np.abs(np.diff(m["theta_rad"])))) > 0.0
    assert set(bag[topics.ESTIMATE]["estimator"]) == {"cnn"}

    report = build_report([result.bag_path], tmp_path / "report")
    text = report.markdown_path.read_text(encoding="utf-8")
    assert "rig_cnn" in text and "against the offline reference (RTS)" in text  # no truth: labelled so
    assert np.isfinite(report.run_metrics[0].whole["theta"].iae_rad_s)

    # the rig's bag into other estimators: measurements only (no truth to copy); the second one in shadow
    others = [estimator_choice("kalman"), estimator_choice("levant")]
    plan = replay_plan(result.bag_path, others, tmp_path / "replay" / "bag", s.ts_s)
    replayed = run_scenario(plan, tmp_path / "replay", echo=False)
    assert replayed.exit_code == 0, replayed.summary()
    shadow = topics.shadow_estimate_topic("levant")
    assert replayed.counts == {topics.MEASUREMENT: s.n_steps, topics.ESTIMATE: s.n_steps, shadow: s.n_steps}
    again = read_bag(replayed.bag_path)
    assert set(again[topics.ESTIMATE]["estimator"]) == {"kalman"} and set(again[shadow]["estimator"]) == {"levant"}
    assert np.array_equal(again[topics.MEASUREMENT]["theta_rad"], m["theta_rad"])
    build_report([result.bag_path, replayed.bag_path], tmp_path / "report-replay")


# ------------------------------------------------------------------------------ an external plant that fails
def test_an_external_plant_that_never_appears_is_named_in_one_line(tmp_path):
    """An 8 s wait, then 30 s if the bringup's own monitor was itself still starting when it ended (a loaded
    machine: then the line cannot say yet what the monitor waits for)."""
    for startup_s in (8.0, 30.0):
        s = rig_scenario(timeouts={"startup_s": startup_s, "watchdog_s": 1.0})
        runner = Runner(s, tmp_path / f"run-{startup_s:g}", echo=False)
        result = runner.run()
        assert result.exit_code == 1
        line = one_line(result)
        if "plant_monitor (no ~/ready service yet)" not in line:
            break
    assert line.startswith(
        f"external plant 'rig_emulator' did not appear within {startup_s} s: no publisher on /heli/measurement"
    ), line
    assert "measurement (external plant 'rig_emulator'): 0/1 publishers matched" in line, line
    assert_readable(result.bag_path)
    assert run_children(os.getpid()) == [] and all(n.proc.poll() is not None for n in runner.processes)


@pytest.mark.parametrize(
    ("ros_args", "environ", "says"),
    [
        (("-p", "ts_s:=0.002", *CALM_RIG), None, "Measurement(1) is stamped 0.002000 s (a period of 2.000 ms)"),
        (CALM_RIG, {FAULTS_ENV: "rig_emulator.nan_at_step=40"}, "Measurement(40) has theta_rad = nan"),
    ],
    ids=["wrong-ts", "nan"],
)
def test_an_external_plant_that_breaks_the_contract_stops_the_run_in_one_line(tmp_path, ros_args, environ, says):
    runner, result, log, _ = run_with_emulator(tmp_path, rig_scenario(), *ros_args, environ=environ)
    assert result.exit_code == 1, result.summary()
    line = one_line(result)
    assert line.startswith("external plant 'rig_emulator': ") and says in line, line
    counts = assert_readable(result.bag_path)
    assert 0 < counts[topics.MEASUREMENT] <= result.n_steps  # what arrived (a 500 Hz plant may fill the run)
    assert run_children(os.getpid()) == [] and all(n.proc.poll() is not None for n in runner.processes)


# ------------------------------------------------------------------------------------------- the watchdog
def zero_pwm_after_the_last_command(bag: dict, ts_s: float) -> tuple[float, dict]:
    """(stamp of the first zero-PWM period − stamp of the last command, the safety event), from the bag."""
    (event_step,) = bag[topics.SAFETY]["step"]
    event = {k: v[0] for k, v in bag[topics.SAFETY].items()}
    last_command = float(bag[topics.COMMAND]["header.stamp_s"][-1])
    m = bag[topics.MEASUREMENT]
    after = np.asarray(m["step"]) > event_step  # Measurement(k+1) holds the PWM applied over [t_k, t_k+1)
    assert after.any() and np.all(m["u_theta_pwm"][after] == 0.0) and np.all(m["u_psi_pwm"][after] == 0.0)
    assert np.all(np.asarray(m["u_theta_pwm"])[np.asarray(m["step"]) <= event_step][-1:] != 0.0)
    return float(event["header.stamp_s"]) - last_command, event


def caught_up_periods(timing: dict, ts_s: float, first: int, last: int) -> int:
    """Periods of steps first..last the plant integrated in a catch-up (a tick one period or more behind, from
    its /heli/timing): the watchdog does not count what it published in such a tick against the controller
    (heli_plant.core.safety.CommandWatchdog), so its bound holds from the periods after it."""
    steps = np.asarray(timing["step"])
    late = np.asarray(timing["lateness_s"])[(steps >= first) & (steps <= last)]
    return int(np.sum(late >= ts_s))


def emulator_overruns(log: str, first: int, last: int) -> int:
    """Periods of steps first..last the emulator integrated in an overrun tick (its 'overrun:' log lines)."""
    total = 0
    for a, b in re.findall(r"overrun: \d+ periods integrated in one tick \(steps (\d+)\.\.(\d+)\)", log):
        lo, hi = max(int(a), first), min(int(b), last)
        total += max(0, hi - lo)
    return total


def test_a_sigkilled_controller_gets_the_rotors_stopped_by_the_plants_watchdog(tmp_path, monkeypatch):
    """heli-sil's plant in real time: the controller dies at step 40; zero PWM from within 2·Ts of its last
    command (the bag's stamps), exit code 5, the line names the controller, the bag readable, nothing left."""
    s = scenario("case2_feedforward_truth", mode="realtime", duration_s=3.0, ts_s=0.02)
    monkeypatch.setenv(FAULTS_ENV, "controller.kill_at_step=40")
    runner = Runner(scenario_plan(s, tmp_path / "run" / "bag"), tmp_path / "run", echo=False)
    result = runner.run()
    assert result.exit_code == EXIT_WATCHDOG, result.summary()
    line = one_line(result)
    assert line.startswith("watchdog: plant applies zero PWM from step "), line
    assert line.endswith("process 'controller' was killed by SIGKILL during the run"), line
    assert_readable(result.bag_path)
    bag = read_bag(result.bag_path)
    gap, event = zero_pwm_after_the_last_command(bag, s.ts_s)
    assert event["kind"] == "watchdog" and event["last_command_step"] == 39 and event["source"] == "plant"
    extra = caught_up_periods(bag[topics.TIMING], s.ts_s, 40, int(event["step"]))  # 0 unless the machine starved it
    assert 0.0 < gap <= (2 + extra) * s.ts_s + 1e-9, (gap, extra)
    assert run_children(os.getpid()) == [] and all(n.proc.poll() is not None for n in runner.processes)


def test_the_emulators_watchdog_stops_the_run_when_the_controller_dies(tmp_path, monkeypatch):
    """The rig emulator as the plant: its watchdog acts, its SafetyEvent ends the run (the monitor), exit 5
    naming the controller."""
    # Ts = 50 ms: the default bound 2·Ts must not trip before the kill on a loaded machine (at 20 ms and load 13 a
    # Kalman chain once left two periods unanswered); the CNN's checkpoints are for 10 ms, so the Kalman filter
    s = rig_scenario(duration_s=3.0, ts_s=0.05, estimator="kalman", timeouts={})
    monkeypatch.setenv(FAULTS_ENV, "controller.kill_at_step=30")  # the emulator reads only rig_emulator.* faults
    _, result, log, _ = run_with_emulator(tmp_path, s, "-p", "ts_s:=0.05")
    assert result.exit_code == EXIT_WATCHDOG, result.summary() + log
    line = one_line(result)
    assert line.startswith("watchdog: external plant 'rig_emulator' applies zero PWM from step"), line
    assert line.endswith("process 'controller' was killed by SIGKILL during the run"), line
    gap, event = zero_pwm_after_the_last_command(read_bag(result.bag_path), s.ts_s)
    extra = emulator_overruns(log, int(event["last_command_step"]) + 1, int(event["step"]))
    assert event["source"] == "rig_emulator" and 0.0 < gap <= (2 + extra) * s.ts_s + 1e-9, (gap, extra, event)


# ---------------------------------------------------------------------------------------------- the e-stop
# 1 s at Ts = 10 ms: the delivery of one message to two processes on a loaded machine (80 ms seen at load 5)
ESTOP_SLACK_STEPS = 100


def _start_cli_run(tmp_path: Path, domain: int, *extra: str) -> tuple[subprocess.Popen, list[str]]:
    run = subprocess.Popen(
        CLI
        + ["run", "case2_feedforward_truth", "--mode", "realtime", "--duration", "60", "--out", str(tmp_path / "run")]
        + ["--domain-id", str(domain), "--set", "timeouts.watchdog_s=1.0", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    lines = []
    for line in run.stdout:
        lines.append(line)
        if "graph connected" in line:
            return run, lines
    raise AssertionError("the run ended before it started:\n" + "".join(lines))


def test_heli_sil_estop_stops_the_rotors_within_one_period(tmp_path):
    domain = free_domain()
    run, lines = _start_cli_run(tmp_path, domain)
    try:
        estop = subprocess.run(
            CLI + ["estop", "--domain-id", str(domain), "--reason", "test"], capture_output=True, text=True, timeout=120
        )
        out, _ = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
    text = "".join(lines) + out
    assert estop.returncode == 0, estop.stdout + estop.stderr
    assert estop.stdout.startswith("e-stop: plant: zero PWM from step "), estop.stdout
    assert run.returncode == EXIT_ESTOP, text
    assert "result        : FAILED (estop: plant applies zero PWM from step" in text and "test" in text, text
    bag = read_bag(tmp_path / "run" / "bag")
    (sent,) = bag[topics.ESTOP]["data"]
    assert sent.startswith("heli-sil estop (pid ") and sent.endswith(": test")
    step = int(bag[topics.SAFETY]["step"][0])
    assert bag[topics.SAFETY]["kind"][0] == "estop"
    # Zero PWM from the period after the plant got the e-stop is the core's rule (test_plant_safety, exact).
    # Here the e-stop reaches the recorder and the plant in two processes, so their order and delay are the
    # machine's: the bound is ESTOP_SLACK_STEPS past the last measurement the recorder had when it got it.
    m = bag[topics.MEASUREMENT]
    before = int(np.asarray(m["step"])[np.asarray(m["log_time_ns"]) <= bag[topics.ESTOP]["log_time_ns"][0]][-1])
    assert 0 < step <= before + ESTOP_SLACK_STEPS, (before, step)
    after = np.asarray(m["step"]) > step
    assert after.any() and np.all(m["u_theta_pwm"][after] == 0.0) and np.all(m["u_psi_pwm"][after] == 0.0)
    assert_readable(tmp_path / "run" / "bag")


def test_the_emulator_obeys_heli_sil_estop(tmp_path):
    """The e-stop reaches an external plant too: `heli-sil estop`, sent while the run starts (it repeats until a
    plant answers), stops the emulator's rotors within one period; the monitor ends the run with exit 6."""
    domain = free_domain()
    emulator = Emulator(domain, *CALM_RIG)
    estop = subprocess.Popen(
        CLI + ["estop", "--domain-id", str(domain), "--reason", "rig test", "--wait", "120"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        result = Runner(rig_scenario(duration_s=60.0), tmp_path / "run", domain_id=domain, echo=False).run()
        said, _ = estop.communicate(timeout=120)
    finally:
        if estop.poll() is None:
            estop.kill()
        log = emulator.stop()
    assert result.exit_code == EXIT_ESTOP, result.summary() + log
    assert one_line(result).startswith("estop: external plant 'rig_emulator' applies zero PWM from step"), log
    assert estop.returncode == 0 and said.startswith("e-stop: rig_emulator: zero PWM from step "), said
    bag = read_bag(result.bag_path)
    event = {k: v[0] for k, v in bag[topics.SAFETY].items()}
    assert event["kind"] == "estop" and event["source"] == "rig_emulator" and "rig test" in event["reason"]
    m = bag[topics.MEASUREMENT]
    sent = bag[topics.ESTOP]["log_time_ns"][-1]  # repeated until answered: the obeyed one or a later repeat
    before = int(np.asarray(m["step"])[np.asarray(m["log_time_ns"]) <= sent][-1])
    assert 0 < int(event["step"]) <= before + ESTOP_SLACK_STEPS, (before, event)  # as for heli-sil's plant
    after = np.asarray(m["step"]) > int(event["step"])
    assert np.all(np.asarray(m["u_theta_pwm"])[after] == 0.0) and np.all(np.asarray(m["u_psi_pwm"])[after] == 0.0)
    assert "0 PWM written, amplifier disabled (estop)" in log, log


def test_the_viewers_estop_parameter_when_writes_are_enabled(tmp_path):
    s = scenario(
        "case2_feedforward_truth",
        duration_s=30.0,
        mode="realtime",
        **CALM,
        **{"view.enabled": True, "view.port": 0, "view.parameter_writes": True},
    )
    box: dict[str, RunResult] = {}
    thread = threading.Thread(target=lambda: box.setdefault("r", run_scenario(s, tmp_path / "run", echo=False)))
    thread.start()
    url = wait_for_endpoint(tmp_path / "run" / "logs" / VIEWER_ENDPOINT_FILE, 90.0, thread.is_alive)
    client = FoxgloveClient(url).open()
    try:
        assert client.until(lambda: topics.MEASUREMENT in client.channels, 30.0)
        client.subscribe([topics.MEASUREMENT])
        assert client.until(lambda: len(client.messages.get(topics.MEASUREMENT, [])) > 20, 60.0), "no start"
        got = client.request({"op": "getParameters", "parameterNames": ["/viewer.estop"], "id": "get"})
        assert [(p["name"], p["value"]) for p in got["parameters"]] == [("/viewer.estop", False)], got
        client.request({"op": "setParameters", "parameters": [{"name": "/viewer.estop", "value": True}], "id": "set"})
        assert client.until(lambda: any("e-stop sent" in r.get("message", "") for r in client.replies), 10.0)
    finally:
        client.close()
    thread.join(240.0)
    result = box["r"]
    assert result.exit_code == EXIT_ESTOP, result.summary()
    assert "e-stop: viewer: a Foxglove client set /viewer.estop" in one_line(result)
    assert read_bag(result.bag_path)[topics.SAFETY]["kind"][0] == "estop"


# ------------------------------------------------------------------------------------------- Ctrl-C, again
def _wait_for_a_flushed_chunk(mcap: Path, run: subprocess.Popen, within_s: float = 60.0) -> None:
    """Until the recorder's MCAP has grown past what it held when the graph connected (header, schemas and
    channels): its first chunk is on disk. Polled: a file's growth has no event here; bounded."""
    deadline = time.monotonic() + within_s
    first = mcap.stat().st_size if mcap.exists() else 0
    while not mcap.exists() or mcap.stat().st_size <= first:
        assert run.poll() is None, "the run ended before its first chunk"
        assert time.monotonic() < deadline, f"no chunk in {mcap} within {within_s} s"
        time.sleep(0.02)


@pytest.mark.parametrize("presses", [2, 3])
def test_ctrl_c_while_the_run_stops_is_one_line_then_a_kill(tmp_path, presses):
    """SIGINT, and once the bringup says it is stopping, SIGINT again (and a third time): one line each, no
    traceback; the stop goes on (2) or every node process left is SIGKILLed (3); exit 130, the bag readable
    (recovered after the kill), no process left."""
    run, lines = _start_cli_run(tmp_path, free_domain())
    try:
        children = run_children(run.pid)
        # The kill must find something on disk to recover: a SIGKILLed recorder loses its open chunk, and a
        # bag killed before its first chunk holds no message ("nothing recoverable", said in one line).
        _wait_for_a_flushed_chunk(tmp_path / "run" / "bag" / "bag.mcap", run)
        run.send_signal(signal.SIGINT)
        for line in run.stdout:
            lines.append(line)
            if "interrupted; stopping all nodes" in line:
                break
        run.send_signal(signal.SIGINT)
        if presses == 3:  # once the second is handled (signals sent together would merge into one)
            for line in run.stdout:
                lines.append(line)
                if "Ctrl-C again" in line:
                    break
            run.send_signal(signal.SIGINT)
        out, _ = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
    text = "".join(lines) + out
    assert run.returncode == 130, text
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
    assert text.count("[bringup] Ctrl-C again: still stopping") == 1, text
    assert ("[bringup] Ctrl-C a third time: SIGKILL to" in text) == (presses == 3), text
    assert_readable(tmp_path / "run" / "bag")
    assert [pid for pid in children if Path(f"/proc/{pid}").exists()] == []


def test_the_watchdog_bench_runs_one_kill(tmp_path):
    """`make bench`'s watchdog figure (heli_bringup.bench_watchdog): one kill, its row in the JSON table."""
    from heli_bringup import bench_watchdog

    assert bench_watchdog.main(["--kills", "1", "--ts", "0.05", "--out", str(tmp_path)]) == 0
    (table,) = [json.loads(p.read_text()) for p in tmp_path.glob("bench-watchdog-*.json")]
    (row,) = table["trials"]
    assert row["exit_code"] == EXIT_WATCHDOG and row["cause"] in ("kill", bench_watchdog.EARLY), row
    if row["cause"] == "kill":
        assert row["named"] and 0 < row["gap_periods"] <= 2, row
