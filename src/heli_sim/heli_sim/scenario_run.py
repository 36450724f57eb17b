"""A :class:`~heli_sim.config.RunConfig` stepped in-process: the same cores as the ROS graph, no rclpy.

The plant is built exactly as the ``plant`` node builds it (:class:`heli_plant.plant_config.PlantSetup`), the
loop node's core and the estimators from the same typed configuration, stepped in the lockstep order of the
graph. The graph's bag must equal this run to 1e-9 (tests/test_graph.py), which is what makes in-process
sweeps and training-data generation trustworthy stand-ins for graph runs.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from heli_common.record import RunRecord
from heli_common.signals import Command, Measurement
from heli_controller.core.catalogue import make_controller
from heli_controller.scripted import make_profile, scripted_command
from heli_estimator.core.registry import make_estimator
from heli_sim.closed_loop import replay_estimator, run_closed_loop, run_open_loop
from heli_sim.config import LOOP_SCRIPTED, RunConfig


def run_inprocess(config: RunConfig, scenario: Mapping[str, Any] | None = None) -> RunRecord:
    """Run a configuration in-process; ``scenario`` (the scenario mapping) labels the record. Shadow
    estimators are fed the same measurements (they never influence the loop) and land in ``shadows``."""
    if config.external_plant is not None:
        raise ValueError(f"plant {config.external_plant.name!r} is an external node: it runs only in the graph")
    plant = config.plant.simulator()
    sensors = config.plant.config.sensors
    nominal = config.nominal.params  # docs/decisions.md#plant-and-nominal-model
    if config.loop == LOOP_SCRIPTED:
        profile = make_profile(config.scripted)

        def command(m: Measurement) -> Command:
            return scripted_command(profile, nominal, m.step, m.t_s)

        record = run_open_loop(plant, command, config.n_steps)
    else:
        control = config.controller_choice
        assert control is not None  # RunConfig guarantees it for loop 'controller'
        if control.external:
            raise ValueError(f"controller {control.name!r} is an external node: it runs only in the graph")
        estimator = None
        if config.estimator is not None and config.estimator.external:
            raise ValueError(f"estimator {config.estimator.name!r} is an external node: it runs only in the graph")
        if config.estimator is not None:
            estimator = make_estimator(
                config.estimator.name,
                ts_s=config.ts_s,
                params=nominal,
                options=config.estimator.options,
                sensors=sensors,
            )
        controller = make_controller(control.name, control.setup(config.ts_s, config.nominal), control.options)
        record = run_closed_loop(plant, estimator, controller, config.n_steps, control.reference)
        for choice in config.shadows:
            shadow = make_estimator(
                choice.name, ts_s=config.ts_s, params=nominal, options=choice.options, sensors=sensors
            )
            record.shadows[choice.name] = replay_estimator(shadow, record, config.ts_s)
    record.scenario = dict(scenario or {})
    return record
