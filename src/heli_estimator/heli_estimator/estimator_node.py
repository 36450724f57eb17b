"""ROS 2 node ``estimator``: runs one estimator core, picked by name, at every control step.

Subscribes to ``/heli/measurement`` (and, for the ``truth`` oracle only, ``/heli/plant_truth``); publishes
``heli_msgs/Estimate`` on ``output_topic`` (``/heli/estimate`` for the estimator in the loop, a
``/heli/shadow/<name>/estimate`` topic for estimators in shadow). Every estimator publishes the same message,
so the controller cannot tell which one runs. A non-finite estimate is a fault: it is not published and the
node stops with exit code 1 naming the step.
"""
from __future__ import annotations

import sys

from heli_common import topics
from heli_common.params import HeliParams
from heli_common.paramspec import ParamSpec, min_subscriber_specs, parse_yaml_mapping
from heli_common.ros import (
    EXIT_RUNTIME_FAULT, STEP_DATA_QOS, FinishableNode, ParameterValidationError, ReadinessGate, RunFault,
    declare_parameters, estimate_to_msg, measurement_from_msg, run_node, truth_from_msg,
)
from heli_common.signals import NonFiniteSignal
from heli_estimator.core.base import make_estimator

ESTIMATOR_PARAMS = [
    ParamSpec("estimator", "truth", "estimator to run, by name (cnn, mlp, dnn, reconstructor, truth)"),
    ParamSpec("options_yaml", "", "estimator options as a YAML mapping (e.g. checkpoint paths)"),
    ParamSpec("output_topic", topics.ESTIMATE, "topic of the heli_msgs/Estimate output"),
    ParamSpec("ts_s", 0.01, "control / estimation sample period Ts [s]", 1e-4, 1.0),
    ParamSpec("fault_nan_at_step", -1, "fault injection for tests: publish a NaN estimate at this step "
              "(-1: never)", -1, 10_000_000),
] + min_subscriber_specs(("estimate",))


class EstimatorNode(FinishableNode):
    def __init__(self):
        super().__init__("estimator")
        self.p = declare_parameters(self, ESTIMATOR_PARAMS)
        try:
            self.core = make_estimator(self.p["estimator"], ts_s=self.p["ts_s"], params=HeliParams(),
                                       options=parse_yaml_mapping(self.p["options_yaml"], "options_yaml"))
        except (ValueError, TypeError) as exc:
            raise ParameterValidationError(f"parameter 'estimator' = {self.p['estimator']!r}: {exc}") from exc
        except (OSError, RuntimeError) as exc:  # missing / corrupt weights and the like
            raise RunFault(f"estimator {self.p['estimator']!r} failed to start: {exc}") from exc
        from heli_msgs.msg import Estimate as EstimateMsg, Measurement as MeasurementMsg, PlantTruth as TruthMsg

        self._pending_measurements: dict[int, object] = {}
        self._pending_truths: dict[int, object] = {}
        self.pub_estimate = self.create_publisher(EstimateMsg, self.p["output_topic"], STEP_DATA_QOS)
        self.sub_measurement = self.create_subscription(MeasurementMsg, topics.MEASUREMENT, self._on_measurement,
                                                        STEP_DATA_QOS)
        self.sub_truth = None
        if self.core.needs_truth:
            self.sub_truth = self.create_subscription(TruthMsg, topics.PLANT_TRUTH, self._on_truth, STEP_DATA_QOS)
        self.gate = ReadinessGate(self, {"estimate": (self.pub_estimate, self.p["min_subscribers.estimate"])})
        self.get_logger().info(f"estimator {self.core.name!r} publishing on {self.p['output_topic']}")

    def _on_measurement(self, msg) -> None:
        if self.sub_truth is None:
            self._estimate(measurement_from_msg(msg, self.p["ts_s"]), None)
            return
        self._pending_measurements[msg.step] = msg
        self._try_pair(msg.step)

    def _on_truth(self, msg) -> None:
        self._pending_truths[msg.step] = msg
        self._try_pair(msg.step)

    def _try_pair(self, step: int) -> None:
        if step in self._pending_measurements and step in self._pending_truths:
            m = measurement_from_msg(self._pending_measurements.pop(step), self.p["ts_s"])
            t = truth_from_msg(self._pending_truths.pop(step), self.p["ts_s"])
            self._estimate(m, t)

    def _estimate(self, measurement, truth) -> None:
        if self.exit_code is not None:
            return
        try:
            estimate = self.core.update(measurement, truth)
            estimate.check_finite()
        except (NonFiniteSignal, ValueError, FloatingPointError) as exc:
            self.finish(EXIT_RUNTIME_FAULT, f"estimator {self.core.name!r} at step {measurement.step}: {exc}")
            return
        msg = estimate_to_msg(estimate)
        if measurement.step == self.p["fault_nan_at_step"]:
            self.get_logger().warning(f"fault injection: NaN estimate at step {measurement.step}")
            msg.theta_dot_rad_s = float("nan")
        self.pub_estimate.publish(msg)


def main(argv: list[str] | None = None) -> int:
    return run_node(EstimatorNode, argv)


if __name__ == "__main__":
    sys.exit(main())
