"""The ROS graph through the bringup: exact bag contents, equality with the in-process reference, and the
failure paths (hung and killed nodes, NaN commands, Ctrl-C) — each leaves a readable bag. Tests that are not
about node processes run the composed layout (one process; test_graph_layouts proves it records the same bags);
the failure paths that name or kill a node process run the separate one."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from rosbags.highlevel import AnyReader

from graph_util import assert_readable, max_abs_diff, run, scenario
from heli_common import topics
from heli_common.bags import read_bag
from heli_common.faults import FAULTS_ENV
from heli_sim.scenario_run import run_inprocess

pytestmark = pytest.mark.graph
OPENLOOP = "openloop_excitation"
PER_STEP = (topics.MEASUREMENT, topics.PLANT_TRUTH, topics.CLOCK, topics.COMMAND)


@pytest.mark.parametrize("ts_s, n_steps", [(0.01, 3000), (0.001, 3000)])
def test_openloop_bag_is_exact_and_equals_inprocess(tmp_path, ts_s, n_steps):
    s = scenario(OPENLOOP, ts_s=ts_s, duration_s=n_steps * ts_s, layout="composed")
    result = run(s, tmp_path)
    assert result.exit_code == 0, result.summary()
    assert result.counts == dict.fromkeys(PER_STEP, n_steps)

    meta = yaml.safe_load((result.bag_path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    with AnyReader([result.bag_path]) as reader:  # definitions come from the bag itself
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types[topics.MEASUREMENT] == "heli_msgs/msg/Measurement"
        assert "theta_rad" in reader.connections[0].msgdef.data or any(
            "theta_rad" in c.msgdef.data for c in reader.connections
        )

    bag = read_bag(result.bag_path)
    ref = run_inprocess(s.config)
    m = bag[topics.MEASUREMENT]
    assert list(m["step"]) == list(range(n_steps))
    for name in ("theta_rad", "psi_rad", "u_theta_pwm", "u_psi_pwm", "tau_theta_nominal_nm"):
        assert max_abs_diff(m[name], ref.measurement[name]) <= 1e-9, name
    for name in ("theta_dot_rad_s", "psi_dot_rad_s", "friction_theta_nm", "phi_rad"):
        assert max_abs_diff(bag[topics.PLANT_TRUTH][name], ref.truth[name]) <= 1e-9, name
    assert max_abs_diff(bag[topics.CLOCK]["clock_s"], m["header.stamp_s"]) == 0.0


def _failed(result, *needles: str) -> None:
    assert result.exit_code != 0
    for needle in needles:
        assert needle in result.failure, result.failure


def test_hung_commander_makes_the_plant_time_out(tmp_path, monkeypatch):
    monkeypatch.setenv(FAULTS_ENV, "scripted_commander.stop_at_step=500")
    # the default 5 s: a loaded machine never stalls a normal step that long, so the time-out fires at step 500
    s = scenario(OPENLOOP, duration_s=30.0, timeouts={"command_s": 5.0})
    result = run(s, tmp_path)
    _failed(result, "process 'plant' exited with code 1", "timed out", topics.COMMAND, "step 500")
    counts = assert_readable(result.bag_path)
    assert counts[topics.MEASUREMENT] == 501 and counts[topics.COMMAND] == 500


def test_killed_commander_stops_the_run_and_is_named(tmp_path):
    s = scenario(OPENLOOP, duration_s=30.0, timeouts={"command_s": 60.0})

    # Kill the commander from outside the moment supervision begins (the plant has been started): a real
    # SIGKILL, no cooperation from the node.
    from heli_bringup.supervisor import Runner

    runner = Runner(s, tmp_path / "run", echo=False)
    original = runner._supervise

    def supervise_and_kill(deadline):
        commander = next(n for n in runner.nodes if n.name == "scripted_commander")
        os.kill(commander.proc.pid, signal.SIGKILL)
        return original(deadline)

    runner._supervise = supervise_and_kill
    result = runner.run()
    _failed(result, "scripted_commander", "killed by SIGKILL")
    assert_readable(result.bag_path)


def test_nan_command_is_rejected_and_stops_the_run(tmp_path, monkeypatch):
    monkeypatch.setenv(FAULTS_ENV, "scripted_commander.nan_at_step=200")
    s = scenario(OPENLOOP, duration_s=30.0)
    result = run(s, tmp_path)
    _failed(result, "plant", "non-finite PWM")
    counts = assert_readable(result.bag_path)
    assert counts[topics.MEASUREMENT] == 201  # the plant never advanced past the NaN
    log = (result.run_dir / "logs" / "plant.log").read_text()
    assert "rejected command on /heli/command" in log and "for step 200" in log


def wait_for_step(domain_id: int, step: int, timeout_s: float) -> int:
    """Subscribe to /heli/measurement in the run's domain (like `ros2 topic echo`) until `step` is seen."""
    import time

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from heli_common.ros import STEP_DATA_QOS
    from heli_msgs.msg import Measurement

    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    seen = [-1]
    try:
        node = rclpy.create_node("probe", context=context)
        node.create_subscription(Measurement, topics.MEASUREMENT, lambda m: seen.__setitem__(0, m.step), STEP_DATA_QOS)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + timeout_s
        while seen[0] < step and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.5)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    return seen[0]


def test_ctrl_c_leaves_a_complete_readable_bag(tmp_path):
    import re

    scenario_file = tmp_path / "long.yaml"
    data = yaml.safe_load(
        (Path(__file__).resolve().parents[1] / "bringup/scenarios/openloop_excitation.yaml").read_text()
    )
    scenario_file.write_text(yaml.safe_dump(data | {"duration_s": 3600.0}))
    run_dir = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "heli_bringup.run", str(scenario_file), "--out", str(run_dir)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    domain_id = None
    for line in proc.stdout:
        found = re.search(r"ROS_DOMAIN_ID=(\d+)", line)
        domain_id = int(found.group(1)) if found else domain_id
        if "plant started" in line:
            break
    else:
        pytest.fail(f"bringup never started the plant (exit {proc.wait()})")
    assert wait_for_step(domain_id, 2000, timeout_s=60.0) >= 2000
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out
    counts = assert_readable(run_dir / "bag")
    assert counts[topics.MEASUREMENT] >= 2000
    # Cut between steps: every per-step topic holds the same steps, give or take the one in flight.
    assert max(counts.values()) - min(counts.values()) <= 1, counts


def test_realtime_mode_steps_on_the_wall_clock_and_holds_the_latest_command(tmp_path):
    n_steps, ts_s = 300, 0.01
    s = scenario(
        OPENLOOP, mode="realtime", duration_s=n_steps * ts_s, layout="composed", timeouts={"watchdog_s": 1.0}
    )  # the watchdog is not this test's subject
    result = run(s, tmp_path)
    assert result.exit_code == 0, result.summary()
    assert result.counts == dict.fromkeys((*PER_STEP, topics.TIMING), n_steps)
    assert result.wall_s >= 0.95 * n_steps * ts_s  # paced by the wall clock, not faster
    assert result.real_time_factor < 1.2
    bag = read_bag(result.bag_path)
    commanded = set(zip(bag[topics.COMMAND]["u_theta_pwm"], bag[topics.COMMAND]["u_psi_pwm"], strict=True))
    applied = list(zip(bag[topics.MEASUREMENT]["u_theta_pwm"], bag[topics.MEASUREMENT]["u_psi_pwm"], strict=True))
    assert applied[0] == (0.0, 0.0)
    assert all(u in commanded or u == (0.0, 0.0) for u in applied)  # only commands ever sent, held
    # The schedule is recorded step by step: lateness never negative, misses counted and consistent.
    timing = bag[topics.TIMING]
    assert list(timing["step"]) == list(range(n_steps)) and min(timing["lateness_s"]) >= 0.0
    held = timing["command_step"] != timing["step"]  # (step 0 before any command reports command_step 0)
    assert list(held[1:]) == list(timing["deadline_missed"][1:])
    summary = result.summary()
    assert "deadline misses of 300 steps" in summary and "average rate" in summary, summary


def test_rt_settings_reach_every_loop_process_and_the_summary_attributes_the_steps(tmp_path):
    """``realtime: true`` (what --rt sets) in the separate layout: each loop process says in one line what it
    applied and what was refused; the loop nodes record their steps; the summary gives p99.9 and the misses."""
    n_steps = 200
    s = scenario("case1_feedforward_truth", mode="realtime", duration_s=n_steps * 0.01, realtime=True)
    result = run(s, tmp_path)
    assert result.exit_code == 0, result.summary()
    for topic in (topics.TIMING, *topics.NODE_TIMING_TOPICS.values()):
        assert result.counts[topic] == n_steps, (topic, result.counts)
    summary = result.summary()
    for who in ("plant", "estimator", "controller"):
        line = next((x for x in summary.splitlines() if f"realtime ({who}): applied " in x), "")
        assert " | refused " in line, summary  # what was refused (or "nothing") said on the same line
    assert "p99.9" in summary and f"deadline misses of {n_steps} steps" in summary, summary
    timing = read_bag(result.bag_path, [topics.NODE_TIMING_TOPICS["controller"]])
    controller = timing[topics.NODE_TIMING_TOPICS["controller"]]
    assert list(controller["step"]) == list(range(n_steps)) and min(controller["compute_s"]) > 0.0


def test_missing_weights_file_stops_start_up_naming_the_file(tmp_path):
    missing = tmp_path / "no_such_cnn_theta.pt"
    s = scenario(
        "case1_feedforward_truth",
        duration_s=5.0,
        estimator={"name": "cnn", "options": {"checkpoint_theta": str(missing)}},
    )
    result = run(s, tmp_path)
    _failed(result, "process 'estimator' exited with code 1", str(missing))
    assert (result.bag_path / "metadata.yaml").exists()
    assert_readable(result.bag_path)


def test_a_lost_start_response_is_made_again(tmp_path, monkeypatch):
    """~/start is idempotent: when its reply is lost (possible while the reply's writer and reader discover
    each other), the supervisor calls again and the run goes on."""
    from heli_bringup.supervisor import Runner

    dropped = []
    real_call = Runner._call

    def lossy_call(self, node, client, deadline):
        response = real_call(self, node, client, deadline)
        if client.srv_name.endswith("/start") and not dropped:
            dropped.append(response.message if response is not None else None)
            return None  # as if the reply never arrived
        return response

    monkeypatch.setattr(Runner, "_call", lossy_call)
    result = run(scenario(OPENLOOP, duration_s=2.0, layout="composed"), tmp_path)
    assert result.exit_code == 0, result.summary()
    assert dropped == ["started"]  # the first call did start the plant; the second heard "already started"
    assert set(result.counts.values()) == {200}
