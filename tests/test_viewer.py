"""The live viewer's pure parts: the shipped Foxglove layout (generated, and every path a field of a message),
the ``view`` scenario field, the simulated time read from CDR bytes, parameter names, the live-gain specs."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from rosbags.typesys import Stores, get_typestore

from heli_bringup.foxglove_layout import build_layout, layout_json, layout_paths
from heli_bringup.graph import VIEWER, build_graph
from heli_bringup.view_server import message_definition, stamp_ns
from heli_common import topics
from heli_common.bags import heli_typestore
from heli_common.view_config import ViewConfig
from heli_controller.core.controller import GAIN_RANGE, controller_param_specs
from heli_sil.cli import VERBS
from heli_sim.scenario import ScenarioError, load_scenario
from heli_sim.shipped import shipped_scenario

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / "bringup" / "foxglove" / "heli_sil_layout.json"


def test_the_shipped_layout_is_the_generated_one():
    assert LAYOUT.read_text(encoding="utf-8") == layout_json(), (
        "regenerate: python -m heli_bringup.foxglove_layout > bringup/foxglove/heli_sil_layout.json"
    )
    layout = json.loads(LAYOUT.read_text(encoding="utf-8"))
    assert set(layout) == {"configById", "globalVariables", "userNodes", "playbackConfig", "layout"}


def _leaves(tree: object) -> list[str]:
    if isinstance(tree, str):
        return [tree]
    assert isinstance(tree, dict)
    return _leaves(tree["first"]) + _leaves(tree["second"])


def test_every_layout_path_is_a_field_of_its_topics_message():
    layout = build_layout()
    assert sorted(_leaves(layout["layout"])) == sorted(layout["configById"])  # every panel placed once
    store = heli_typestore()
    for path in layout_paths(layout):
        topic, field = path.split(".", 1)
        msgtype = topics.MSG_TYPES[topic]
        assert field in [name for name, _ in store.fielddefs[msgtype][1]], path
    wanted = {
        "/heli/measurement.theta_rad",
        "/heli/tracking.theta_ref_rad",
        "/heli/measurement.psi_rad",
        "/heli/tracking.psi_ref_rad",
        "/heli/tracking.e_theta_rad",
        "/heli/estimate.beta_theta_nm",
        "/heli/plant_truth.friction_theta_nm",
        "/heli/estimate.theta_dot_rad_s",
        "/heli/plant_truth.theta_dot_rad_s",
        "/heli/measurement.u_theta_pwm",
        "/heli/measurement.u_psi_pwm",
        "/heli/timing.lateness_s",
    }
    assert wanted <= set(layout_paths(layout))


def test_view_field_and_its_errors(tmp_path):
    s = load_scenario(shipped_scenario("case2_feedforward_truth"), {"view": {"enabled": True, "port": 0}})
    assert s.view == ViewConfig(enabled=True, port=0)
    nodes, recorded = build_graph(s, tmp_path / "bag")
    viewer = next(n for n in nodes if n.name == VIEWER)
    assert not viewer.gated and viewer.params["topics"] == list(recorded)
    assert set(viewer.params["gated_nodes"]) == {n.name for n in nodes if n.gated}
    assert viewer.params["every_step"] is False and viewer.params["parameter_writes"] is False
    assert VIEWER not in {
        n.name for n in build_graph(load_scenario(shipped_scenario("case2_feedforward_truth")), tmp_path / "b")[0]
    }
    for bad, words in (
        ({"view": {"port": 70000}}, "field 'view.port' = 70000 is above its maximum"),
        ({"view": {"colour": 1}}, "view.colour"),
        ({"view": {"enabled": "yes"}}, "field 'view.enabled' must be of type bool"),
        ({"controller": {"options": {"theta_gains": {"k3": -1.0}}}}, "'theta_gains.k3' = -1.0 is below its minimum"),
        ({"controller.options.theta_gains.k3": 1e8}, "'theta_gains.k3' = 100000000.0 is above its maximum"),
    ):
        with pytest.raises(ScenarioError, match=re.escape(words)):
            load_scenario(shipped_scenario("case2_feedforward_truth"), bad)


def test_stamp_of_cdr_bytes_and_definitions():
    store = heli_typestore()
    msgtype = topics.MSG_TYPES[topics.MEASUREMENT]
    cls = store.types[msgtype]
    time_cls = store.types["builtin_interfaces/msg/Time"]
    header = store.types["std_msgs/msg/Header"](stamp=time_cls(sec=12, nanosec=340_000_000), frame_id="")
    raw = store.serialize_cdr(cls(header, 1234, 0.1, 0.2, 1.0, 2.0, 0.01, 0.02), msgtype)
    assert stamp_ns(bytes(raw)) == 12_340_000_000
    text = message_definition(msgtype)
    assert "float64 theta_rad" in text and "MSG: std_msgs/Header" in text
    assert message_definition("rosgraph_msgs/msg/Clock", get_typestore(Stores.ROS2_JAZZY)).startswith(
        "builtin_interfaces/Time"
    )


def test_live_gains_are_ranged_and_everything_else_is_read_only():
    specs = controller_param_specs()
    live = {s.name for s in specs if s.live}
    assert live == {f"{axis}_gains.{k}" for axis in ("theta", "psi") for k in ("k3", "k2", "k1", "k0")}
    for s in specs:
        if s.live:
            assert (s.min_value, s.max_value) == GAIN_RANGE and s.min_value > 0


def test_parameter_names_and_the_view_verb():
    pytest.importorskip("rclpy")
    from heli_bringup.viewer import split_name

    assert split_name("/controller.theta_gains.k3") == ("/controller", "theta_gains.k3")
    for bad in ("controller.k3", "/controller", "/controller."):
        with pytest.raises(ValueError):
            split_name(bad)
    assert VERBS["view"].module == "heli_bringup.view" and VERBS["param"].module == "heli_bringup.param_tools"
