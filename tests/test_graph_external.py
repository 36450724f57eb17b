"""An estimator that is a user's own node (examples/external_estimator), started outside the bringup: the
scenario says `estimator: {external: true}`, the bringup starts no estimator and waits for a publisher on
/heli/estimate, and the run is recorded as any other."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from graph_util import run_without_the_external_node
from heli_bringup.supervisor import Runner
from heli_common import topics
from heli_common.bags import read_bag
from heli_common.domains import DomainLease
from heli_sim.scenario import load_scenario

pytestmark = pytest.mark.graph
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "external_estimator"


def test_a_users_own_estimator_node_drives_the_loop(tmp_path):
    lease = DomainLease()
    domain = lease.domain_id
    lease.release()
    # the bringup's own nodes in one process (the test is about the user's node, not the layout)
    s = load_scenario(EXAMPLE / "case2_external.yaml", {"duration_s": 10.0, "layout": "composed"})
    assert s.estimator is not None and s.estimator.external
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    node = subprocess.Popen(
        [sys.executable, str(EXAMPLE / "external_estimator_node.py")],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        runner = Runner(s, tmp_path / "run", domain_id=domain, echo=False)
        assert "estimator" not in {n.name for n in runner.plan.nodes}  # the bringup starts none
        result = runner.run()
    finally:
        node.send_signal(signal.SIGINT)
        try:
            out, _ = node.communicate(timeout=10)
        except subprocess.TimeoutExpired:  # a user's node that hangs in DDS teardown must not outlive the test
            node.kill()
            out, _ = node.communicate(timeout=10)
    assert result.exit_code == 0, result.summary() + out
    bag = read_bag(result.bag_path)
    est = bag[topics.ESTIMATE]
    assert list(est["step"]) == list(range(s.n_steps)) and set(est["estimator"]) == {"alpha_beta"}
    assert result.counts[topics.COMMAND] == s.n_steps


def test_without_the_external_node_the_start_up_wait_names_it(tmp_path):
    result = run_without_the_external_node(EXAMPLE / "case2_external.yaml", tmp_path)
    assert result.exit_code == 1
    assert "estimate (external estimator): 0/1 publishers matched" in result.failure, result.failure
