"""Controllers of the catalogue through the ROS graph: `pid` and `lqr` chosen with `--controller` on the paper's
CNN scenario complete in both layouts and equal their in-process runs; a user's own controller node
(examples/external_controller) closes the loop; without it the start-up wait names it; a controller fault stops
the run with the bag readable."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from graph_util import assert_readable, max_abs_diff, run_without_the_external_node
from heli_bringup.run import main as run_main
from heli_bringup.supervisor import Runner, run_scenario
from heli_common import topics
from heli_common.bags import read_bag
from heli_common.domains import DomainLease
from heli_sim.scenario import load_scenario
from heli_sim.scenario_run import run_inprocess

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[1]
CASE2_CNN = ROOT / "bringup" / "scenarios" / "case2_feedforward_cnn.yaml"
EXAMPLE = ROOT / "examples" / "external_controller"


def _equals_in_process(s, bag_path: Path, controller: str) -> None:
    bag = read_bag(bag_path)
    ref = run_inprocess(s.config)
    for field in ("u_theta_pwm", "u_psi_pwm", "u_theta_unsat_pwm"):
        assert max_abs_diff(bag[topics.COMMAND][field], ref.command[field]) < 1e-9
    assert set(bag[topics.COMMAND]["source"]) == {controller}
    assert max_abs_diff(bag[topics.TRACKING]["e_theta_rad"], ref.tracking["e_theta_rad"]) < 1e-9


def _baseline(controller: str, layout: str):
    return load_scenario(CASE2_CNN, {"duration_s": 3.0, "layout": layout}, replace={"controller": {"name": controller}})


@pytest.fixture(scope="module")
def cli_lqr_run(tmp_path_factory) -> tuple[int, Path]:
    """The command of the issue, `heli-sil run case2_feedforward_cnn.yaml --controller lqr` (3 s, one process
    per node): its exit code and run directory, inspected by two tests."""
    out = tmp_path_factory.mktemp("cli_lqr") / "run"
    code = run_main(
        [str(CASE2_CNN), "--controller", "lqr", "--duration", "3", "--layout", "separate", "--out", str(out)]
    )
    return code, out


# with pytest-xdist (--dist loadgroup): the tests of one shared run go to one worker, so the run is made once
@pytest.mark.xdist_group("cli_lqr_run")
def test_a_baseline_controller_runs_through_the_graph_and_equals_in_process_lqr_separate(tmp_path, cli_lqr_run):
    code, out = cli_lqr_run
    assert code == 0
    s = _baseline("lqr", "separate")
    nodes = {n.name: n for n in Runner(s, tmp_path / "plan", echo=False).plan.nodes}
    assert nodes["controller"].params["scheme"] == "lqr"
    _equals_in_process(s, out / "bag", "lqr")


def test_a_baseline_controller_runs_through_the_graph_and_equals_in_process_pid_composed(tmp_path):
    s = _baseline("pid", "composed")
    result = run_scenario(s, tmp_path / "run", echo=False)
    assert result.exit_code == 0, result.summary()
    nodes = {n.name: n for n in Runner(s, tmp_path / "plan", echo=False).plan.nodes}
    assert nodes["controller"].params["scheme"] == "pid"
    _equals_in_process(s, result.bag_path, "pid")


@pytest.mark.xdist_group("cli_lqr_run")
def test_heli_sil_run_takes_controller(cli_lqr_run):
    """The command of the issue: `heli-sil run case2_feedforward_cnn.yaml --controller lqr` (shortened)."""
    code, out = cli_lqr_run
    assert code == 0
    assert_readable(out / "bag")


def test_a_users_own_controller_node_closes_the_loop(tmp_path):
    lease = DomainLease()
    domain = lease.domain_id
    lease.release()
    # the bringup's own nodes in one process (the test is about the user's node, not the layout)
    s = load_scenario(EXAMPLE / "case2_external.yaml", {"duration_s": 10.0, "layout": "composed"})
    assert s.config.controller_choice is not None and s.config.controller_choice.external
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    node = subprocess.Popen(
        [sys.executable, str(EXAMPLE / "external_controller_node.py")],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        runner = Runner(s, tmp_path / "run", domain_id=domain, echo=False)
        assert "controller" not in {n.name for n in runner.plan.nodes}  # the bringup starts none
        result = runner.run()
    finally:
        node.send_signal(signal.SIGINT)
        try:
            out, _ = node.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            node.kill()
            out, _ = node.communicate(timeout=10)
    assert result.exit_code == 0, result.summary() + out
    bag = read_bag(result.bag_path)
    cmd = bag[topics.COMMAND]
    assert list(cmd["step"]) == list(range(s.n_steps)) and set(cmd["source"]) == {"my_pd"}
    theta = np.asarray(bag[topics.MEASUREMENT]["theta_rad"])
    assert abs(theta[-1] - (-0.7)) < 0.05  # the PD brought the pitch to its set point


def test_the_recorder_waits_for_the_users_own_nodes(tmp_path):
    """The plant matching a user's controller says nothing about the recorder having matched it too (in one CI
    run it had not, and /heli/command went unrecorded): the recorder is gated on each external topic."""
    external = load_scenario(EXAMPLE / "case2_external.yaml", {"duration_s": 1.0})
    nodes = {n.name: n for n in Runner(external, tmp_path / "a", echo=False).plan.nodes}
    assert nodes["recorder"].gated and nodes["recorder"].params["external_topics"] == [topics.COMMAND]
    estimator = load_scenario(ROOT / "examples" / "external_estimator" / "case2_external.yaml", {"duration_s": 1.0})
    nodes = {n.name: n for n in Runner(estimator, tmp_path / "b", echo=False).plan.nodes}
    assert nodes["recorder"].gated and nodes["recorder"].params["external_topics"] == [topics.ESTIMATE]
    own = load_scenario(CASE2_CNN, {"duration_s": 1.0})
    nodes = {n.name: n for n in Runner(own, tmp_path / "c", echo=False).plan.nodes}
    assert not nodes["recorder"].gated and nodes["recorder"].params["external_topics"] == [""]


def test_without_the_external_controller_the_start_up_wait_names_it(tmp_path):
    result = run_without_the_external_node(EXAMPLE / "case2_external.yaml", tmp_path)
    assert result.exit_code == 1
    assert "command (external controller): 0/1 publishers matched" in result.failure, result.failure
    assert "recorder (/heli/command (external node): 0/1 publishers matched)" in result.failure, result.failure
    assert "\n" not in result.failure.strip().splitlines()[0]


def test_a_controller_returning_nan_stops_the_run_named_and_the_bag_is_readable(tmp_path):
    """A reference that jumps to 1e308 makes the PID's torque overflow: the controller is named, the run stops,
    the bag written so far is readable."""
    csv = tmp_path / "ref.csv"
    csv.write_text("t_s,theta_rad,psi_rad\n0,-0.7,0\n0.5,-0.7,0\n0.51,1e308,0\n1,1e308,0\n", encoding="utf-8")
    s = load_scenario(
        CASE2_CNN,
        {"duration_s": 2.0, "layout": "composed", "reference": {"kind": "csv", "path": str(csv)}},
        replace={"controller": {"name": "pid"}},
    )
    result = run_scenario(s, tmp_path / "run", echo=False)
    assert result.exit_code == 1
    assert "returned non-finite u_theta_unsat_pwm = inf at step 50" in result.failure, result.failure
    counts = assert_readable(result.bag_path)
    assert 0 < counts[topics.COMMAND] < s.n_steps
