"""ROS 2 node ``estimator``: runs one estimator core, picked by name, at every control step.

Subscribes to ``/heli/measurement`` (and, for the ``truth`` oracle only, ``/heli/plant_truth``); publishes
``heli_msgs/Estimate`` on ``output_topic`` (``/heli/estimate`` for the estimator in the loop, a
``/heli/shadow/<name>/estimate`` topic for estimators in shadow). Every estimator publishes the same message,
so the controller cannot tell which one runs. A non-finite estimate is a fault: it is not published and the
node stops with exit code 1 naming the step.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

from heli_common import topics
from heli_common.model_params import NOMINAL_PARAMS, nominal_from_parameters
from heli_common.paramspec import ParamSpec, min_publisher_specs, min_subscriber_specs
from heli_common.realtime import gc_safe_point
from heli_common.ros import (
    EXIT_RUNTIME_FAULT,
    STEP_DATA_QOS,
    FinishableNode,
    LoopStepTiming,
    ParameterValidationError,
    ReadinessGate,
    RecordMessage,
    RunFault,
    declare_parameters,
    exit_process,
    kill_self_at,
    measurement_from_msg,
    node_faults,
    run_node,
    truth_from_msg,
)
from heli_common.sensing import SENSOR_PARAMS, sensor_from_parameters
from heli_common.signals import Estimate, NonFiniteSignal
from heli_common.timing import DEFAULT_TS_S
from heli_estimator.core.base import OPTION_PREFIX, warm_up
from heli_estimator.core.registry import estimator_entry

ESTIMATOR_PARAMS = [
    ParamSpec(
        "estimator",
        "truth",
        "estimator to run, by name (cnn, mlp, dnn, reconstructor, truth, or a "
        "third-party entry point of heli_sil.estimators)",
    ),
    ParamSpec("output_topic", topics.ESTIMATE, "topic of the heli_msgs/Estimate output"),
    ParamSpec("ts_s", DEFAULT_TS_S, "control / estimation sample period Ts [s]", 1e-4, 1.0),
    ParamSpec(
        "max_pending_steps", 1000, "measurements / truths buffered while waiting for their pair [samples]", 1, 1_000_000
    ),
    ParamSpec("timing_topic", "", "real-time runs: topic of this node's heli_msgs/NodeTiming per step ('' for none)"),
    *NOMINAL_PARAMS,  # the nominal model (B̄ of eq. (7), a filter's model): heli_common.model_params
] + min_subscriber_specs(("estimate", "timing"))
ESTIMATOR_PARAMS += min_publisher_specs(("measurement", "truth"))  # an external plant's topics (docs/plant.md)


class EstimatorNode(FinishableNode):
    def __init__(self, **node_kwargs: object) -> None:
        super().__init__("estimator", **node_kwargs)
        self.p = declare_parameters(self, ESTIMATOR_PARAMS)
        nominal = nominal_from_parameters(self.p).params
        self.faults = node_faults(self)  # test-only, from the environment (heli_common.faults)
        name = self.p["estimator"]
        try:
            entry = estimator_entry(name)
        except ValueError as exc:
            raise ParameterValidationError(f"parameter 'estimator' = {name!r}: {exc}") from exc
        # The chosen estimator's options are ROS parameters of their own: options.<name>.
        option_specs = [replace(spec, name=OPTION_PREFIX + spec.name) for spec in entry.options]
        values = declare_parameters(self, option_specs)
        self.options = {spec.name: values[OPTION_PREFIX + spec.name] for spec in entry.options}
        # An estimator that reads the sensor data sheet gets the plant's sensors.* parameters too.
        sensors = sensor_from_parameters(declare_parameters(self, SENSOR_PARAMS)) if entry.uses_sensors else None
        try:
            self.core = entry.build(ts_s=self.p["ts_s"], params=nominal, options=self.options, sensors=sensors)
        except (ValueError, TypeError) as exc:
            raise ParameterValidationError(f"parameter 'estimator' = {name!r}: {exc}") from exc
        except (OSError, RuntimeError) as exc:  # missing / corrupt weights and the like
            raise RunFault(f"estimator {name!r} failed to start: {exc}") from exc
        warm_up(self.core)  # kernels compiled/loaded before ~/ready, not in the run's first steps
        from heli_msgs.msg import Estimate as EstimateMsg
        from heli_msgs.msg import Measurement as MeasurementMsg
        from heli_msgs.msg import PlantTruth as TruthMsg

        self._pending_measurements: dict[int, object] = {}
        self._pending_truths: dict[int, object] = {}
        self.pub_estimate = self.create_publisher(EstimateMsg, self.p["output_topic"], STEP_DATA_QOS)
        self._out = RecordMessage(Estimate, EstimateMsg)
        self.sub_measurement = self.create_subscription(
            MeasurementMsg, topics.MEASUREMENT, self._on_measurement, STEP_DATA_QOS
        )
        self.sub_truth = None
        if self.core.needs_truth:
            self.sub_truth = self.create_subscription(TruthMsg, topics.PLANT_TRUTH, self._on_truth, STEP_DATA_QOS)
        self.step_timing = LoopStepTiming(self, self.p["timing_topic"]) if self.p["timing_topic"] else None
        sources = {}  # an external plant's topics: this node waits to have matched its publishers
        if self.p["min_publishers.measurement"] > 0:
            sources["measurement (external plant)"] = (self.sub_measurement, self.p["min_publishers.measurement"])
        if self.sub_truth is not None and self.p["min_publishers.truth"] > 0:
            sources["truth (external plant)"] = (self.sub_truth, self.p["min_publishers.truth"])
        self.gate = ReadinessGate(
            self,
            {"estimate": (self.pub_estimate, self.p["min_subscribers.estimate"])}
            | (
                {"timing": (self.step_timing.publisher, self.p["min_subscribers.timing"])}
                if self.step_timing is not None
                else {}
            ),
            sources,
        )
        self.get_logger().info(f"estimator {self.core.name!r} publishing on {self.p['output_topic']}")
        choice = getattr(self.core, "checkpoint_choice", None)  # a learned estimator: which checkpoints, why
        if choice is not None:
            self.get_logger().info(choice.describe())

    def _on_measurement(self, msg: Any) -> None:
        if self.sub_truth is None:
            self._estimate(measurement_from_msg(msg, self.p["ts_s"]), None)
            return
        self._pending_measurements[msg.step] = msg
        self._try_pair(msg.step)

    def _on_truth(self, msg: Any) -> None:
        self._pending_truths[msg.step] = msg
        self._try_pair(msg.step)

    def _try_pair(self, step: int) -> None:
        pending = max(len(self._pending_measurements), len(self._pending_truths))
        if pending > self.p["max_pending_steps"] and self.exit_code is None:
            self.finish(
                EXIT_RUNTIME_FAULT,
                f"{pending} unpaired samples of {topics.MEASUREMENT} and "
                f"{topics.PLANT_TRUTH} buffered (limit max_pending_steps)",
            )
            return
        if step in self._pending_measurements and step in self._pending_truths:
            m = measurement_from_msg(self._pending_measurements.pop(step), self.p["ts_s"])
            t = truth_from_msg(self._pending_truths.pop(step), self.p["ts_s"])
            self._estimate(m, t)

    def _estimate(self, measurement: Any, truth: Any) -> None:
        if self.exit_code is not None:
            return
        received = time.monotonic()
        kill_self_at(measurement.step, self.faults.kill_at_step)
        try:
            estimate = self.core.update(measurement, truth)
            estimate.check_finite()
        except (NonFiniteSignal, ValueError, FloatingPointError) as exc:
            self.finish(EXIT_RUNTIME_FAULT, f"estimator {self.core.name!r} at step {measurement.step}: {exc}")
            return
        msg = self._out.fill(estimate)
        if measurement.step == self.faults.nan_at_step:
            self.get_logger().warning(f"fault injection: NaN estimate at step {measurement.step}")
            msg.theta_dot_rad_s = float("nan")
        computed = time.monotonic()
        self.pub_estimate.publish(msg)
        if self.step_timing is not None:
            self.step_timing.publish(measurement.step, measurement.t_s, received, computed, computed, time.monotonic())
        gc_safe_point(self.get_name())  # the estimate is out: idle until the next measurement


NODE_CLASS = EstimatorNode  # what the composed layout instantiates (heli_bringup.composed)


def main(argv: list[str] | None = None) -> int:
    return run_node(EstimatorNode, argv)


if __name__ == "__main__":
    exit_process(main())
