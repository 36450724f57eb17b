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
    """Run an estimator over recorded per-step measurement (and truth) columns; returns estimate columns.
    Time is k·Ts, exactly as the nodes compute it from the step index."""
    from heli_common.signals import Measurement, PlantTruth

    def record(cls, columns: dict[str, np.ndarray], i: int):
        step = int(columns["step"][i])
        values = {f: float(columns[f][i]) for f in cls.__dataclass_fields__ if f not in ("step", "t_s")}
        return cls(step=step, t_s=step * ts_s, **values)

    estimates = []
    for i in range(len(measurement["step"])):
        t = record(PlantTruth, truth, i) if (estimator.needs_truth and truth is not None) else None
        estimates.append(estimator.update(record(Measurement, measurement, i), t))
    return _stack(estimates)
