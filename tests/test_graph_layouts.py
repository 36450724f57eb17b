"""Two process layouts, the same nodes: `separate` (a process per node) and `composed` (every node in one
process and one executor) give equal bags, and a fault in the composed layout still names the node."""

from __future__ import annotations

import numpy as np
import pytest

from graph_util import run, scenario
from heli_bringup.bench import plant_stepping_s
from heli_bringup.graph import scenario_plan
from heli_bringup.supervisor import Runner
from heli_common import topics
from heli_common.bags import read_bag
from heli_common.faults import FAULTS_ENV

pytestmark = pytest.mark.graph
RECEIVE_TIME = "log_time_ns"  # the only field that may differ: when the recorder received the message


def test_composed_and_separate_layouts_give_equal_bags(tmp_path):
    base = {"duration_s": 8.0, "shadow_estimators": [{"name": "kalman"}, {"name": "reconstructor"}]}
    separate = run(scenario("case2_feedforward_cnn", layout="separate", **base), tmp_path, "separate")
    composed = run(scenario("case2_feedforward_cnn", layout="composed", **base), tmp_path, "composed")
    assert separate.exit_code == 0, separate.summary()
    assert composed.exit_code == 0, composed.summary()
    assert separate.counts == composed.counts and set(separate.counts.values()) == {800}
    a, b = read_bag(separate.bag_path), read_bag(composed.bag_path)
    assert a.keys() == b.keys() and topics.shadow_estimate_topic("kalman") in a
    for topic in a:
        assert a[topic].keys() == b[topic].keys(), topic
        for name in a[topic]:
            if name == RECEIVE_TIME:
                continue
            x, y = a[topic][name], b[topic][name]
            assert x.dtype == y.dtype and np.array_equal(x, y), f"{topic}.{name}"
    # make bench times a graph by the plant's own stepping time, read from either layout's logs
    for result in (separate, composed):
        steps, seconds = plant_stepping_s(result.run_dir)
        # (no bound against the supervisor's wall_s: the two clocks start in different processes, and a
        # loaded machine can delay the supervisor's start mark past the plant's first sample)
        assert steps == 800 and seconds > 0.0


def test_a_fault_in_the_composed_layout_names_the_node(tmp_path, monkeypatch):
    s = scenario("case1_feedforward_truth", duration_s=10.0, layout="composed")
    plan = scenario_plan(s, tmp_path / "run" / "bag")
    monkeypatch.setenv(FAULTS_ENV, "estimator.nan_at_step=300")
    result = Runner(plan, tmp_path / "run", echo=False).run()
    assert result.exit_code == 1, result.summary()
    assert "node 'controller' (composed layout)" in result.failure, result.failure
    assert "invalid estimate" in result.failure
    assert result.counts[topics.COMMAND] == 300 and result.counts[topics.ESTIMATE] == 301
