"""The in-process reference: the same cores as the ROS graph, in one Python loop, no rclpy.

For a scenario it builds the plant exactly as the ``plant`` node does (:func:`heli_plant.plant_config.
build_simulator` from the same parameter values), and the loop node's core, and steps them in the lockstep
order of the graph. The graph's bag must equal this run to 1e-9 (tests/test_graph.py), which is what makes
fast in-process sweeps and training-data generation trustworthy stand-ins for graph runs.
"""
from __future__ import annotations

from dataclasses import asdict

import numpy as np

from heli_bringup.scenario import Scenario
from heli_common.params import HeliParams
from heli_controller.scripted import make_profile, scripted_command
from heli_plant.plant_config import build_simulator


def _stack(records: list) -> dict[str, np.ndarray]:
    if not records:
        return {}
    rows = [asdict(r) for r in records]
    return {k: np.asarray([row[k] for row in rows]) for k in rows[0]}


def run_inprocess(s: Scenario) -> dict[str, dict[str, np.ndarray]]:
    """Run a scenario in-process; returns ``{'measurement'|'truth'|'command'|...: {field: array}}``."""
    plant = build_simulator(s.plant)
    if s.loop == "scripted":
        return _run_scripted(s, plant)
    return _run_controller(s, plant)


def _run_scripted(s: Scenario, plant) -> dict[str, dict[str, np.ndarray]]:
    profile = make_profile(s.scripted)
    nominal = HeliParams()
    measurements, truths, commands = [], [], []
    for _ in range(s.n_steps):
        m = plant.measurement()
        measurements.append(m)
        truths.append(plant.truth())
        cmd = scripted_command(profile, nominal, m.step, m.t_s)
        commands.append(cmd)
        plant.advance(cmd.u_theta_pwm, cmd.u_psi_pwm)
    return {"measurement": _stack(measurements), "truth": _stack(truths), "command": _stack(commands)}


def _run_controller(s: Scenario, plant) -> dict[str, dict[str, np.ndarray]]:
    """Closed loop with the scenario's estimator in the loop; shadow estimators are fed the same
    measurements (they never influence the loop) and returned under ``shadow/<name>``."""
    import yaml

    from heli_controller.controller_node import controller_config
    from heli_controller.core.closed_loop import run_closed_loop
    from heli_controller.core.controller import Controller
    from heli_estimator.core.base import make_estimator

    config = controller_config(yaml.safe_dump(s.controller) if s.controller else "", s.ts_s)
    controller = Controller(config, HeliParams())
    estimator = None
    if s.estimator is not None:
        estimator = make_estimator(s.estimator.name, ts_s=s.ts_s, params=HeliParams(), options=s.estimator.options)
    result = run_closed_loop(plant, estimator, controller, s.n_steps)
    for choice in s.shadow_estimators:
        shadow = make_estimator(choice.name, ts_s=s.ts_s, params=HeliParams(), options=choice.options)
        result[f"shadow/{choice.name}"] = replay_estimator(shadow, result["measurement"], result["truth"], s.ts_s)
    return result


def replay_estimator(estimator, measurement: dict[str, np.ndarray], truth: dict[str, np.ndarray] | None,
                     ts_s: float) -> dict[str, np.ndarray]:
    """Run an estimator over recorded per-step measurement (and truth) columns; returns estimate columns."""
    from heli_common.signals import Measurement, PlantTruth

    m_fields = [f for f in Measurement.__dataclass_fields__]
    t_fields = [f for f in PlantTruth.__dataclass_fields__]
    estimates = []
    for i in range(len(measurement["step"])):
        row = {f: measurement[f][i] for f in m_fields if f in measurement}
        row["step"] = int(row["step"])
        row["t_s"] = row["step"] * ts_s
        m = Measurement(**{f: (row[f] if f == "step" else float(row[f])) for f in m_fields})
        t = None
        if estimator.needs_truth and truth is not None:
            t = PlantTruth(**{f: (int(truth[f][i]) if f == "step" else float(truth[f][i]) if f != "t_s"
                                  else int(truth["step"][i]) * ts_s) for f in t_fields})
        estimates.append(estimator.update(m, t))
    return _stack(estimates)
