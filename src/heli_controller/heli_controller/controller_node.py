"""ROS 2 node ``controller``: the controller of the run, any entry of the controller catalogue
(:mod:`heli_controller.core.catalogue`: the paper's feedforward-GPI, the integral-reconstructor scheme, ``pid``,
``lqr``, or a plug-in), stepped through the controller contract (:mod:`heli_controller.core.contract`).

Subscribes to ``/heli/measurement`` and, for a controller that reads an estimate, to ``/heli/estimate``;
publishes ``/heli/command`` and ``/heli/tracking`` once per step. Command(k) is computed only from
Measurement(k) and Estimate(k) (paired by step index). An estimate that is NaN/inf, for another step, or
missing is a fault, and so is a controller that raises or returns a non-finite PWM: nothing is published for
that step and the node stops with exit code 1 naming the cause (the lockstep plant then cannot advance
either, so the run stops).

Parameters: ``scheme`` (the controller's catalogue name), ``ts_s``, ``pwm_limits.*``, ``reference.*`` (the run's
reference, :mod:`heli_controller.core.references`), ``nominal.*`` (the nominal model the controller is built
from, :mod:`heli_common.model_params`; default Table 4) and each option of the chosen controller under its own
name (``theta_gains.k3`` of the GPI schemes, ``omega_theta_rad_s`` of ``pid``, ...), each with a descriptor.

Live tuning: the GPI gains (``theta_gains.k3`` ... ``psi_gains.k0``) of the paper's schemes can be changed while
the node runs (``ros2 param set /controller theta_gains.k3 10.0``, or through the live viewer's parameter panel).
A change is checked (the descriptor's range; every root of (33) in the left half-plane) and refused with the
reason, or applied from the next step (the integrator states carry on). Every other parameter is ``read_only``.
rclpy publishes each accepted change on ``/parameter_events``, which the recorder keeps in the bag.
"""

from __future__ import annotations

import time
from dataclasses import fields
from typing import Any

import numpy as np
from rcl_interfaces.msg import SetParametersResult

from heli_common import topics
from heli_common.model_params import NOMINAL_PARAMS, nominal_from_parameters
from heli_common.params import PwmLimits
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
    declare_parameters,
    estimate_from_msg,
    exit_process,
    kill_self_at,
    measurement_from_msg,
    node_faults,
    run_node,
)
from heli_common.schemes import SCHEME_FEEDFORWARD_ESTIMATES
from heli_common.signals import Command, Tracking
from heli_controller.core.catalogue import ControllerPluginError, controller_entry, known_controllers
from heli_controller.core.contract import ControllerEntry, ControllerFault, ControllerSetup, control_step
from heli_controller.core.controller import ControllerConfig, EstimateFault
from heli_controller.core.gpi_poles import roots, unstable_roots
from heli_controller.core.gpi_schemes import GpiScheme
from heli_controller.core.references import ReferenceSpec, reference_param_specs

PWM_LIMIT_PARAMS = [
    ParamSpec(f"pwm_limits.{f.name}", f.default, f"controller output limit {f.name} [%PWM]", -100.0, 100.0)
    for f in fields(PwmLimits)
]
# Parameters every controller node has; the chosen controller's options are declared after ``scheme`` is read.
COMMON_PARAMS = [
    ParamSpec("ts_s", 0.01, "control sample period Ts [s]", 1e-4, 1.0),
    *PWM_LIMIT_PARAMS,
    *reference_param_specs(),
    *NOMINAL_PARAMS,
    ParamSpec(
        "max_pending_steps", 1000, "measurements buffered while waiting for their estimate [samples]", 1, 1_000_000
    ),
    ParamSpec(
        "min_publishers.estimate",
        0,
        "matched /heli/estimate publishers required before the node reports "
        "ready (1 when the estimator is an external node the bringup does not start)",
        0,
        64,
    ),
    ParamSpec("timing_topic", "", "real-time runs: topic of this node's heli_msgs/NodeTiming per step ('' for none)"),
] + min_subscriber_specs(("command", "tracking", "timing"))
COMMON_PARAMS += min_publisher_specs(("measurement",))  # an external plant's topics (docs/plant.md)


def scheme_spec() -> ParamSpec:
    """The ``scheme`` parameter: the controller's catalogue name (built-ins and installed plug-ins)."""
    return ParamSpec(
        "scheme",
        SCHEME_FEEDFORWARD_ESTIMATES,
        "controller (catalogue name)",
        choices=tuple(sorted(known_controllers())),
    )


def controller_params(entry: ControllerEntry) -> list[ParamSpec]:
    """Every parameter of a controller node running ``entry``."""
    return [scheme_spec(), *COMMON_PARAMS, *entry.options]


def build_controller(entry: ControllerEntry, values: dict[str, Any]) -> tuple[Any, ReferenceSpec]:
    """The controller and the reference from the node's declared parameter values."""
    try:
        limits = PwmLimits(*(float(values[s.name]) for s in PWM_LIMIT_PARAMS))
        setup = ControllerSetup(float(values["ts_s"]), nominal_from_parameters(values).params, limits)
        reference = ReferenceSpec.from_parameters(values)
        return entry.build(setup, {s.name: values[s.name] for s in entry.options}), reference
    except ValueError as exc:
        raise ParameterValidationError(str(exc)) from exc


class ControllerNode(FinishableNode):
    def __init__(self, **node_kwargs: object) -> None:
        super().__init__("controller", **node_kwargs)
        scheme = declare_parameters(self, [scheme_spec()])["scheme"]
        try:
            self.entry = controller_entry(scheme)
        except (ValueError, ControllerPluginError) as exc:
            raise ParameterValidationError(f"parameter 'scheme': {exc}") from exc
        self.p = {"scheme": scheme} | declare_parameters(self, COMMON_PARAMS + list(self.entry.options))
        self.faults = node_faults(self)  # test-only, from the environment (heli_common.faults)
        self.core, self.reference = build_controller(self.entry, self.p)
        self.source = scheme
        from heli_msgs.msg import Command as CommandMsg
        from heli_msgs.msg import Estimate as EstimateMsg
        from heli_msgs.msg import Measurement as MeasurementMsg
        from heli_msgs.msg import Tracking as TrackingMsg

        self._measurements: dict[int, object] = {}
        self._estimates: dict[int, object] = {}
        self.pub_command = self.create_publisher(CommandMsg, topics.COMMAND, STEP_DATA_QOS)
        self.pub_tracking = self.create_publisher(TrackingMsg, topics.TRACKING, STEP_DATA_QOS)
        self._out_command = RecordMessage(Command, CommandMsg, source=self.source)
        self._out_tracking = RecordMessage(Tracking, TrackingMsg)
        self.sub_measurement = self.create_subscription(
            MeasurementMsg, topics.MEASUREMENT, self._on_measurement, STEP_DATA_QOS
        )
        self.sub_estimate = None
        if self.core.reads_estimate:
            self.sub_estimate = self.create_subscription(EstimateMsg, topics.ESTIMATE, self._on_estimate, STEP_DATA_QOS)
        self.step_timing = LoopStepTiming(self, self.p["timing_topic"]) if self.p["timing_topic"] else None
        sources = {}
        if self.sub_estimate is not None and self.p["min_publishers.estimate"] > 0:
            sources["estimate (external estimator)"] = (self.sub_estimate, self.p["min_publishers.estimate"])
        if self.p["min_publishers.measurement"] > 0:
            sources["measurement (external plant)"] = (self.sub_measurement, self.p["min_publishers.measurement"])
        self.gate = ReadinessGate(
            self,
            {
                "command": (self.pub_command, self.p["min_subscribers.command"]),
                "tracking": (self.pub_tracking, self.p["min_subscribers.tracking"]),
            }
            | (
                {"timing": (self.step_timing.publisher, self.p["min_subscribers.timing"])}
                if self.step_timing is not None
                else {}
            ),
            sources,
        )
        self._last_step = -1
        self.add_on_set_parameters_callback(self._check_live_change)
        self.add_post_set_parameters_callback(self._apply_live_change)
        self.get_logger().info(f"controller {scheme!r} ({self.entry.description}), reference {self.reference.kind!r}")

    def _live_names(self) -> frozenset[str]:
        return frozenset(s.name for s in self.entry.options if getattr(s, "live", False))

    def _live_config(self, params: list[Any]) -> ControllerConfig | None:
        """The GPI configuration with the live parameters among ``params`` changed (None: none of them, or a
        controller without live parameters)."""
        live = self._live_names()
        changes = {p.name: p.value for p in params if p.name in live}
        if not changes or not isinstance(self.core, GpiScheme):
            return None
        try:
            return ControllerConfig.from_mapping(self.core.config.to_parameters() | changes, where="parameter")
        except ValueError as exc:
            raise ParameterValidationError(str(exc)) from exc

    def _check_live_change(self, params: list[Any]) -> SetParametersResult:
        """Refuse a change whose gains would make (33) unstable (rclpy has checked type, range, read_only)."""
        try:
            config = self._live_config(params)
        except ParameterValidationError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if config is not None:
            for axis, gains in (("theta_gains", config.theta_gains), ("psi_gains", config.psi_gains)):
                if unstable_roots(gains):
                    return SetParametersResult(
                        successful=False,
                        reason=f"{axis}: s^4 + k3 s^3 + k2 s^2 + k1 s + k0 of eq. (33) has roots "
                        f"{np.round(roots(gains), 3).tolist()} not in the left half-plane",
                    )
        return SetParametersResult(successful=True)

    def _apply_live_change(self, params: list[Any]) -> None:
        """An accepted change: the GPI law reads the new gains from the next step on."""
        config = self._live_config(params)
        if config is None or not isinstance(self.core, GpiScheme):
            return
        live = self._live_names()
        self.p.update({p.name: p.value for p in params if p.name in live})
        self.core.config = config
        self.core.core.config = config  # the core reads its config's gains at every step
        changed = ", ".join(f"{p.name} = {p.value}" for p in params if p.name in live)
        self.get_logger().info(f"live change: {changed}, from step {self._last_step + 1}")

    def _on_measurement(self, msg: Any) -> None:
        self._measurements[msg.step] = msg
        self._try_step(msg.step)

    def _on_estimate(self, msg: Any) -> None:
        self._estimates[msg.step] = msg
        self._try_step(msg.step)

    def _try_step(self, step: int) -> None:
        if self.exit_code is not None or step not in self._measurements:
            return
        if self.sub_estimate is not None and step not in self._estimates:
            if len(self._measurements) > self.p["max_pending_steps"]:
                self.finish(
                    EXIT_RUNTIME_FAULT,
                    f"no estimate on {topics.ESTIMATE} for {len(self._measurements)} "
                    f"buffered measurements (oldest step {min(self._measurements)})",
                )
            return
        received = time.monotonic()
        kill_self_at(step, self.faults.kill_at_step)
        m = measurement_from_msg(self._measurements.pop(step), self.p["ts_s"])
        self._last_step = step
        est_msg = self._estimates.pop(step, None)
        est = None if est_msg is None else estimate_from_msg(est_msg, self.p["ts_s"])
        try:
            command, tracking = control_step(self.core, self.reference, m, est)
            command.check_finite()
        except EstimateFault as exc:
            self.finish(EXIT_RUNTIME_FAULT, f"invalid estimate on {topics.ESTIMATE}: {exc}")
            return
        except ControllerFault as exc:
            self.finish(EXIT_RUNTIME_FAULT, str(exc))
            return
        except ValueError as exc:
            self.finish(EXIT_RUNTIME_FAULT, f"controller {self.source!r} fault at step {step}: {exc}")
            return
        out = self._out_command.fill(command)
        computed = time.monotonic()
        self.pub_command.publish(out)
        published = time.monotonic()
        self.pub_tracking.publish(self._out_tracking.fill(tracking))
        if self.step_timing is not None:
            self.step_timing.publish(step, m.t_s, received, computed, computed, published)
        gc_safe_point(self.get_name())  # the command is out: idle until the next measurement


NODE_CLASS = ControllerNode  # what the composed layout instantiates (heli_bringup.composed)


def main(argv: list[str] | None = None) -> int:
    return run_node(ControllerNode, argv)


if __name__ == "__main__":
    exit_process(main())
