"""The plant's model and the nominal model through the ROS graph (docs/decisions.md#plant-and-nominal-model): a
scenario with a plant model file and another nominal model reaches the nodes' parameters — asked the way
`ros2 param get` asks (GetParameters), in one composed run, before the plant starts — and its bag equals the
in-process run to 1e-9."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from graph_util import SCENARIO_DIR, max_abs_diff
from heli_bringup.supervisor import Runner
from heli_common import topics
from heli_common.bags import read_bag
from heli_common.model_file import RigModel, write_model
from heli_sim.scenario import load_scenario
from heli_sim.scenario_run import run_inprocess

pytestmark = pytest.mark.graph
RECORDS = {
    "measurement": topics.MEASUREMENT,
    "truth": topics.PLANT_TRUTH,
    "estimate": topics.ESTIMATE,
    "command": topics.COMMAND,
    "tracking": topics.TRACKING,
}
SERVICE_WAIT_S = 60.0


def get_parameters(probe: Any, wanted: dict[str, list[str]], deadline: float) -> dict[str, dict[str, Any]]:
    """{node: {name: value}}: each node's GetParameters service (what `ros2 param get` calls), asked from
    ``probe`` (the bringup's own node) once every node has declared its parameters (its ~/ready service,
    created after them, exists)."""
    import rclpy
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    from std_srvs.srv import Trigger

    clients = []
    try:
        out: dict[str, dict[str, Any]] = {}
        for node, names in wanted.items():
            ready = probe.create_client(Trigger, f"/{node}/ready")
            getter = probe.create_client(GetParameters, f"/{node}/get_parameters")
            clients += [ready, getter]
            assert ready.wait_for_service(timeout_sec=max(0.1, deadline - time.monotonic())), node
            assert getter.wait_for_service(timeout_sec=max(0.1, deadline - time.monotonic())), node
            values = None
            while values is None and time.monotonic() < deadline:  # a response can be lost during discovery
                future = getter.call_async(GetParameters.Request(names=names))
                rclpy.spin_until_future_complete(probe, future, timeout_sec=5.0)
                if future.done() and future.result() is not None:
                    values = future.result().values
            assert values is not None, f"no answer from /{node}/get_parameters"
            out[node] = {n: parameter_value_to_python(v) for n, v in zip(names, values, strict=True)}
        return out
    finally:
        for client in clients:
            probe.destroy_client(client)


class ProbingRunner(Runner):
    """The bringup's runner, asking the nodes for their parameters before it starts the plant."""

    def __init__(self, *args: Any, wanted: dict[str, list[str]], **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.wanted = wanted
        self.got: dict[str, dict[str, Any]] = {}

    def _graph_ready(self, node: Any, deadline: float) -> None:
        self.got = get_parameters(node, self.wanted, min(deadline, time.monotonic() + SERVICE_WAIT_S))


def test_a_plant_model_file_and_another_nominal_reach_the_nodes_and_the_bag_equals_in_process(tmp_path: Path):
    rig = RigModel(name="rig_b").with_values({"j_eq_p_kgm2": 0.104, "k_pp": 0.74, "k_yy": -0.47, "tau_psi_s": 0.015})
    write_model(rig, tmp_path / "rig.yaml")
    base = yaml.safe_load((SCENARIO_DIR / "case2_feedforward_truth.yaml").read_text(encoding="utf-8"))
    scenario = base | {
        "duration_s": 5.0,
        "layout": "composed",
        "plant": {"disturbance_case": 2, "model": {"file": "rig.yaml", "m_h_kg": 1.06}},
        "nominal_model": {"j_eq_p_kgm2": 0.098, "k_pp": 0.77, "b_theta_nms_rad": 0.75},
        "estimator": "kalman",
        "shadow_estimators": ["reconstructor"],
    }
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(scenario, sort_keys=False), encoding="utf-8")
    s = load_scenario(path)
    wanted = {
        "plant": ["j_eq_p_kgm2", "k_pp", "m_h_kg", "actuators.tau_psi_s", "nominal.k_pp"],
        "controller": ["nominal.k_pp", "nominal.j_eq_p_kgm2", "nominal.b_theta_nms_rad", "nominal.k_yy"],
        "estimator": ["nominal.k_pp", "nominal.b_theta_nms_rad"],
        "estimator_reconstructor": ["nominal.j_eq_p_kgm2"],
    }
    runner = ProbingRunner(s, tmp_path / "run", echo=False, wanted=wanted)
    result = runner.run()
    assert result.exit_code == 0, result.summary()
    assert runner.got == {
        "plant": {
            "j_eq_p_kgm2": 0.104,
            "k_pp": 0.74,
            "m_h_kg": 1.06,
            "actuators.tau_psi_s": 0.015,
            "nominal.k_pp": 0.77,
        },
        "controller": {
            "nominal.k_pp": 0.77,
            "nominal.j_eq_p_kgm2": 0.098,
            "nominal.b_theta_nms_rad": 0.75,
            "nominal.k_yy": -0.5078,
        },
        "estimator": {"nominal.k_pp": 0.77, "nominal.b_theta_nms_rad": 0.75},
        "estimator_reconstructor": {"nominal.j_eq_p_kgm2": 0.098},
    }
    assert set(result.counts.values()) == {s.n_steps}
    bag, ref = read_bag(result.bag_path), run_inprocess(s.config)
    for key, topic in RECORDS.items():
        for name, column in getattr(ref, key).items():
            if name in ("t_s", "estimator", "warmed_up") or name not in bag[topic]:
                continue
            assert max_abs_diff(bag[topic][name], column) <= 1e-9, f"{topic}.{name}"
    shadow = bag[topics.shadow_estimate_topic("reconstructor")]
    assert max_abs_diff(shadow["theta_dot_rad_s"], ref.shadows["reconstructor"]["theta_dot_rad_s"]) <= 1e-9
    # the bag's scenario holds the model file's values: it stands alone
    recorded = yaml.safe_load((tmp_path / "run" / "scenario.yaml").read_text(encoding="utf-8"))
    assert recorded["plant"]["model"]["file"]["parameters"]["j_eq_p_kgm2"] == 0.104
