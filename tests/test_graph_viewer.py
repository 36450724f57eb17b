"""The live viewer through the bringup: a Foxglove WebSocket client (subprotocol foxglove.sdk.v1) on a live run
sees the bag's values, every path of the shipped layout exists, parameters set through the viewer and through
the nodes' SetParameters service change the run (or are refused with the reason) and are in the bag, and a
client that reads nothing never slows or breaks the run."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from foxglove_client import FoxgloveClient, wait_for_endpoint
from graph_util import run, scenario
from heli_analysis.report import build_report
from heli_bringup.foxglove_layout import layout_paths
from heli_bringup.graph import VIEWER_ENDPOINT_FILE
from heli_bringup.supervisor import RunResult
from heli_common import topics
from heli_common.bags import read_bag, read_parameter_changes
from heli_common.params import HeliParams
from heli_common.signals import Estimate, Measurement
from heli_controller.core.controller import Controller
from heli_controller.core.gpi import GpiGains

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / "bringup" / "foxglove" / "heli_sil_layout.json"
TRUTH_SCENARIO = "case2_feedforward_truth"
# Real-time runs here are not about the plant's command watchdog (2·Ts by default; tests/test_graph_rig.py):
# a bound the load of a shared machine never reaches.
CALM = {"timeouts": {"watchdog_s": 1.0}}
# Real time: the client gets and sets every parameter within ~1.1 s of the run's start (2-core machine, load 2.4),
# and the run must go on meanwhile; 10 s leave a wide margin for a loaded machine (the fixture says so if not).
LIVE_DURATION_S = 10.0


class RunInThread:
    """run_scenario in a thread, so that the test can be the viewer's client meanwhile."""

    def __init__(self, s: Any, tmp_path: Path):
        self.result: RunResult | None = None
        self.endpoint = tmp_path / "run" / "logs" / VIEWER_ENDPOINT_FILE
        self.thread = threading.Thread(target=self._run, args=(s, tmp_path), daemon=True)
        self.thread.start()

    def _run(self, s: Any, tmp_path: Path) -> None:
        self.result = run(s, tmp_path)

    def alive(self) -> bool:
        return self.thread.is_alive()

    def url(self) -> str:
        return wait_for_endpoint(self.endpoint, 90.0, self.alive)

    def join(self, timeout_s: float = 240.0) -> RunResult:
        self.thread.join(timeout_s)
        assert self.result is not None, "the run did not end"
        return self.result


@dataclasses.dataclass
class LiveRun:
    """One real-time run with the viewer (composed layout, parameter writes on) and what a client saw and
    was answered while it ran."""

    tmp: Path
    scenario: Any
    paths: list[str]
    client: FoxgloveClient
    all_channels: bool
    got: dict[str, Any]
    reply: dict[str, Any]
    service_results: tuple[Any, Any, Any, Any]
    refused: dict[str, Any]
    refusal_status: bool
    result: RunResult


@pytest.fixture(scope="module")
def live_run(tmp_path_factory) -> LiveRun:
    """The run both live tests inspect: a client subscribed to every topic of the shipped layout reads the
    whole run, and meanwhile gets and sets controller gains through the viewer and through the node's
    SetParameters service (as `ros2 param set` does); the run goes on to its end."""
    tmp = tmp_path_factory.mktemp("viewer")
    paths = layout_paths(json.loads(LAYOUT.read_text(encoding="utf-8")))
    wanted = sorted({p.split(".", 1)[0] for p in paths})
    s = scenario(
        TRUTH_SCENARIO,
        duration_s=LIVE_DURATION_S,
        mode="realtime",
        layout="composed",
        **CALM,
        **{"view.enabled": True, "view.port": 0, "view.parameter_writes": True},
    )
    runner = RunInThread(s, tmp)
    url = runner.url()
    domain_id = json.loads(runner.endpoint.read_text())["ros_domain_id"]
    client = FoxgloveClient(url).open()
    all_channels = client.until(lambda: set(wanted) <= set(client.channels), 30.0)
    client.subscribe([t for t in wanted if t in client.channels])
    assert client.until(lambda: len(client.messages.get(topics.MEASUREMENT, [])) > 50, 60.0), "the run did not start"

    got = client.request({"op": "getParameters", "parameterNames": ["/controller.psi_gains.k3"], "id": "get"})
    reply = client.request(
        {"op": "setParameters", "parameters": [{"name": "/controller.psi_gains.k3", "value": 9.0}], "id": "set"}
    )
    setter = ServiceSetter(domain_id, "/controller")
    try:
        service_results = (
            setter.set("theta_gains.k3", 10.0),
            setter.set("theta_gains.k2", -1.0),
            setter.set("scheme", "integral_reconstructor"),
            setter.set("theta_gains.k2", 1.0),
        )
    finally:
        setter.close()
    refused = client.request(
        {"op": "setParameters", "parameters": [{"name": "/controller.psi_gains.k2", "value": -5.0}], "id": "bad"}
    )
    refusal_status = client.until(
        lambda: any(r.get("op") == "status" and "refused" in r["message"] for r in client.replies), 5.0
    )
    assert runner.alive(), f"the {LIVE_DURATION_S} s run ended before the parameters were set"
    while runner.alive() and client.pump(0.2):
        pass
    client.close()
    result = runner.join()
    return LiveRun(tmp, s, paths, client, all_channels, got, reply, service_results, refused, refusal_status, result)


# with pytest-xdist (--dist loadgroup): the tests of one shared run go to one worker, so the run is made once
@pytest.mark.xdist_group("viewer_live_run")
def test_live_values_equal_the_bag_and_the_layout_paths_exist(live_run):
    client, result, s, paths = live_run.client, live_run.result, live_run.scenario, live_run.paths
    wanted = sorted({p.split(".", 1)[0] for p in paths})
    assert {"parameters", "time"} <= set(client.server_info["capabilities"])
    assert live_run.all_channels, sorted(client.channels)
    assert result.exit_code == 0, result.summary()

    bag = read_bag(result.bag_path)
    for topic in (topics.MEASUREMENT, topics.ESTIMATE):
        live = client.decoded(topic)
        assert len(live) >= 100, (topic, len(live))  # realtime: every step from the viewer's attaching on
        rows = {int(step): i for i, step in enumerate(bag[topic]["step"])}
        fields = [f.name for f in dataclasses.fields(Measurement if topic == topics.MEASUREMENT else Estimate)]
        for msg in live:
            i = rows[int(msg.step)]
            for name in fields:
                if name in ("step", "t_s"):
                    continue
                assert getattr(msg, name) == bag[topic][name][i], (topic, msg.step, name)
        # log time = simulated time of the stamp
        stamps = [ns for ns, _ in client.messages[topic]]
        assert stamps == [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in live]
    assert client.times and client.times == sorted(client.times)  # server time follows /clock

    for path in paths:  # every series of the shipped layout is a field of a message of this run
        topic, field = path.split(".", 1)
        decoded = client.decoded(topic)
        assert decoded, f"no message on {topic}"
        assert hasattr(decoded[0], field), path
        assert field in bag[topic], path

    # heli-sil view BAG: the same server on the recorded bag, every message at its simulated time
    endpoint = live_run.tmp / "view.json"
    server = subprocess.Popen(
        [sys.executable, "-m", "heli_bringup.view", str(result.bag_path), "--port", "0", "--speed", "10"]
        + ["--endpoint-file", str(endpoint), "--exit-at-end"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        replay = FoxgloveClient(wait_for_endpoint(endpoint, 60.0, lambda: server.poll() is None)).open()
        assert {"time", "playbackControl"} <= set(replay.server_info["capabilities"])
        assert replay.until(lambda: set(wanted) <= set(replay.channels), 10.0)
        assert replay.channels[topics.MEASUREMENT]["schema"] == client.channels[topics.MEASUREMENT]["schema"]
        replay.subscribe([topics.MEASUREMENT])
        while replay.pump(0.5):
            pass
        served = replay.decoded(topics.MEASUREMENT)
        assert [int(m.step) for m in served] == list(range(s.n_steps))
        assert [m.theta_rad for m in served] == bag[topics.MEASUREMENT]["theta_rad"].tolist()
    finally:
        server.kill()
        server.wait()


class ServiceSetter:
    """What ``ros2 param set`` does: SetParameters calls on a node's service, from a node of our own."""

    def __init__(self, domain_id: int, node: str):
        import rclpy
        from rcl_interfaces.srv import SetParameters

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("param_setter", context=self.context)
        self.client = self.node.create_client(SetParameters, f"{node}/set_parameters")
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        assert self.client.wait_for_service(timeout_sec=30.0)

    def set(self, name: str, value: float | str) -> Any:
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        future = self.client.call_async(
            SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        )
        self.executor.spin_until_future_complete(future, timeout_sec=30.0)
        assert future.done(), f"no answer to setting {name}"
        return future.result().results[0]

    def close(self) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _replay_commands(bag: dict, ts_s: float, switches: list[tuple[int, str, float]], config: Any) -> np.ndarray:
    """Command U_θ, U_ψ of every step from the controller core on the bag's measurements and estimates, with
    the gains changed at the given steps (``(step, "theta_gains.k3", value)``)."""
    controller = Controller(config, HeliParams())
    m_cols, e_cols = bag[topics.MEASUREMENT], bag[topics.ESTIMATE]
    m_fields = [f.name for f in dataclasses.fields(Measurement) if f.name != "t_s"]
    e_fields = [f.name for f in dataclasses.fields(Estimate) if f.name != "t_s"]
    out = np.zeros((len(m_cols["step"]), 2))
    pending = sorted(switches)
    for i in range(len(m_cols["step"])):
        step = int(m_cols["step"][i])
        while pending and pending[0][0] == step:
            _, name, value = pending.pop(0)
            axis, gain = name.split(".")
            gains = getattr(controller.config, axis)
            controller.config = dataclasses.replace(
                controller.config, **{axis: GpiGains(**(dataclasses.asdict(gains) | {gain: value}))}
            )
        m = Measurement(**{f: m_cols[f][i].item() for f in m_fields}, t_s=step * ts_s)
        e = Estimate(**{f: e_cols[f][i].item() for f in e_fields}, t_s=step * ts_s)
        command, _ = controller.step(m, e)
        out[i] = command.u_theta_pwm, command.u_psi_pwm
    return out


def _first_difference(a: np.ndarray, b: np.ndarray) -> int | None:
    differs = np.nonzero(np.any(np.abs(a - b) > 1e-9 * (1.0 + np.abs(b)), axis=1))[0]
    return int(differs[0]) if differs.size else None


@pytest.mark.xdist_group("viewer_live_run")
def test_parameters_live_through_the_viewer_and_the_service(live_run):
    got, reply, refused = live_run.got, live_run.reply, live_run.refused
    ok, low, fixed, unstable = live_run.service_results
    result, s = live_run.result, live_run.scenario
    assert got["parameters"] == [{"name": "/controller.psi_gains.k3", "type": "float64", "value": 7.69}]
    # through the viewer's Parameters capability: the node's ROS parameter changes
    assert reply["parameters"][0]["value"] == 9.0, reply
    # through the node's SetParameters service (what `ros2 param set` calls): in range, out of range, read-only,
    # and in range but unstable (eq. (33))
    assert ok.successful, ok.reason
    assert not low.successful and "range" in low.reason, low.reason
    assert not fixed.successful and "read-only" in fixed.reason.lower(), fixed.reason
    assert not unstable.successful and "(33)" in unstable.reason, unstable.reason
    assert refused["parameters"][0]["value"] == 18.93  # unchanged; the client got a status with the reason
    assert live_run.refusal_status
    assert result.exit_code == 0, result.summary()
    assert set(result.counts.values()) == {s.n_steps}

    changes = [c for c in read_parameter_changes(result.bag_path) if c.node == "/controller"]
    assert [(c.name, c.value) for c in changes] == [("psi_gains.k3", 9.0), ("theta_gains.k3", 10.0)]
    # each change took effect at one step: the bag's commands equal the core's with the old gains up to it,
    # and with the new gains from it on
    bag = read_bag(result.bag_path)
    recorded = np.column_stack([bag[topics.COMMAND]["u_theta_pwm"], bag[topics.COMMAND]["u_psi_pwm"]])
    assert np.array_equal(bag[topics.COMMAND]["step"], bag[topics.MEASUREMENT]["step"])
    switches: list[tuple[int, str, float]] = []
    for change in changes:
        first = _first_difference(_replay_commands(bag, s.ts_s, switches, s.config.controller), recorded)
        assert first is not None and first > 0, change
        assert abs(first - (change.after_step + 1)) <= 50, (first, change)  # where the bag says it happened
        switches.append((int(bag[topics.MEASUREMENT]["step"][first]), change.name, float(change.value)))
    assert _first_difference(_replay_commands(bag, s.ts_s, switches, s.config.controller), recorded) is None
    assert switches[0][0] < switches[1][0]

    # the report marks both changes, at the step where the bag has them
    report = build_report([result.bag_path], live_run.tmp / "report").markdown_path.read_text(encoding="utf-8")
    section = report.split("## Parameter changes during the runs", 1)[1].split("\n## ", 1)[0]
    for change in changes:
        assert f"| /controller | `{change.name}` | {change.value!r} | {change.after_step} |" in section, section


def test_a_client_that_reads_nothing_never_slows_or_breaks_the_run(tmp_path):
    s = scenario(
        TRUTH_SCENARIO,
        duration_s=60.0,
        layout="composed",
        **{"view.enabled": True, "view.port": 0, "view.lockstep_rate_hz": 1000.0, "view.backlog": 16},
    )
    runner = RunInThread(s, tmp_path)
    client = FoxgloveClient(runner.url()).open()
    assert client.until(lambda: topics.MEASUREMENT in client.channels, 30.0)
    client.subscribe(sorted(client.channels))
    # ... and then never reads again: the server's queue for this client fills and drops
    result = runner.join()
    client.close()
    assert result.exit_code == 0, result.summary()
    assert len(result.expected_counts) == 6 and result.counts == dict.fromkeys(result.expected_counts, s.n_steps)
    log = (result.run_dir / "logs" / "composed.log").read_text()
    forwarded = [line for line in log.splitlines() if "messages forwarded" in line]
    assert forwarded, log[-2000:]
