"""ROS 2 node ``plant_monitor``: the bringup's stand-in for a plant it does not start (``plant: {external: true,
name}``; docs/plant.md) — a rig's driver or another simulator, started by the user.

* Readiness: its gate opens once it has matched the external plant's ``/heli/measurement`` publisher (the
  recorder, the estimators and the controller wait for that publisher too, ``min_publishers.*``), so the
  start-up wait names the plant when it never appears.
* The start: the bringup calls the external plant's own ``~/start``; the monitor counts the run from the moment
  every gated node has announced itself on ``/heli/ready`` (the bringup's signal to start).
* Every measurement is checked (:class:`heli_plant.core.external.MeasurementCheck`: steps 0, 1, 2, …, stamps
  k·Ts of the scenario, finite numbers, in real time the wall-clock rate); the first broken rule stops the run
  with exit code 1 and one line naming the plant. So does no measurement for ``stale_s`` of wall time (the
  scenario's ``timeouts.command_s``), before the first or after the last.
* A safety event of the plant (``/heli/safety``: its watchdog or an e-stop applied zero PWM) stops the run with
  the plant's exit code for it (5 watchdog, 6 e-stop) and its reason.
* After N measurements (steps 0..N−1) it finishes with exit code 0: the run is complete once the recorder has
  N messages of every topic (it keeps no more, however long the plant runs on).
"""

from __future__ import annotations

import time
from typing import Any

from rclpy.clock import Clock, ClockType
from std_msgs.msg import String

from heli_common import topics
from heli_common.execution import MODE_REALTIME, MODES
from heli_common.paramspec import ParamSpec
from heli_common.ros import (
    ESTOP_READER_QOS,
    EXIT_OK,
    EXIT_RUNTIME_FAULT,
    READY_READER_QOS,
    STEP_DATA_QOS,
    FinishableNode,
    ReadinessGate,
    declare_parameters,
    exit_process,
    run_node,
)
from heli_common.timing import DEFAULT_TS_S, NS_PER_S
from heli_plant.core.external import MEASUREMENT_NUMBERS, MeasurementCheck
from heli_plant.core.safety import EXIT_CODES

CHECK_PERIOD_S = 0.05

MONITOR_PARAMS = [
    ParamSpec("plant_name", "plant", "node name of the external plant (whose ~/start the bringup calls)"),
    ParamSpec("ts_s", DEFAULT_TS_S, "the scenario's sample period Ts [s]", 1e-4, 1.0),
    ParamSpec("n_steps", 1, "steps of the run: the monitor finishes after Measurement(N-1) [samples]", 1, 10_000_000),
    ParamSpec("mode", "lockstep", "the scenario's mode (realtime: the wall-clock rate is checked too)", choices=MODES),
    ParamSpec("stale_s", 5.0, "wall time without a measurement after which the run stops [s]", 0.01, 3600.0),
    ParamSpec("gated_nodes", [""], "nodes whose announcements on /heli/ready mark the run's start"),
]


class PlantMonitor(FinishableNode):
    def __init__(self, **node_kwargs: object) -> None:
        super().__init__("plant_monitor", **node_kwargs)
        from heli_msgs.msg import Measurement, SafetyEvent

        self.p = declare_parameters(self, MONITOR_PARAMS)
        self.plant = self.p["plant_name"]
        self.check = MeasurementCheck(self.p["ts_s"], self.p["mode"] == MODE_REALTIME)
        self.received = 0
        self._started_s: float | None = None  # every gated node announced: the bringup starts the plant
        self._last_s = 0.0
        self._pending = {f"/{n}" for n in self.p["gated_nodes"] if n}
        self.sub_measurement = self.create_subscription(
            Measurement, topics.MEASUREMENT, self._on_measurement, STEP_DATA_QOS
        )
        self.sub_safety = self.create_subscription(SafetyEvent, topics.SAFETY, self._on_safety, ESTOP_READER_QOS)
        self._ready_sub = self.create_subscription(String, topics.READY, self._on_announcement, READY_READER_QOS)
        self.gate = ReadinessGate(self, {}, {f"measurement (external plant '{self.plant}')": (self.sub_measurement, 1)})
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.timer = self.create_timer(CHECK_PERIOD_S, self._on_timer, clock=self._wall)
        self.get_logger().info(
            f"monitoring the external plant '{self.plant}': {self.p['n_steps']} steps at Ts={self.p['ts_s']} s, "
            f"{self.p['mode']}"
        )

    def _on_announcement(self, msg: Any) -> None:
        self._pending.discard(msg.data)
        if not self._pending and self._started_s is None:
            self._started_s = self._last_s = time.monotonic()

    def _on_measurement(self, msg: Any) -> None:
        if self.exit_code is not None:
            return
        now = time.monotonic()
        self._last_s = now
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec / NS_PER_S
        problem = self.check.check(msg.step, stamp, {n: getattr(msg, n) for n in MEASUREMENT_NUMBERS}, now)
        if problem:
            self.finish(EXIT_RUNTIME_FAULT, f"external plant '{self.plant}': {problem} (docs/plant.md#the-contract)")
            return
        self.received += 1
        if self.received == self.p["n_steps"]:
            self.finish(EXIT_OK, f"external plant '{self.plant}': {self.received} measurements checked")

    def _on_safety(self, msg: Any) -> None:
        if self.exit_code is not None:
            return
        code = EXIT_CODES.get(msg.kind, EXIT_RUNTIME_FAULT)
        self.finish(
            code,
            f"{msg.kind}: external plant '{msg.source or self.plant}' applies zero PWM from step {msg.step} "
            f"and holds it: {msg.reason}",
        )

    def _on_timer(self) -> None:
        if self.exit_code is not None or self._started_s is None:
            return
        quiet = time.monotonic() - self._last_s
        if quiet > self.p["stale_s"]:
            since = f"after Measurement({self.received - 1})" if self.received else "since the start"
            self.finish(
                EXIT_RUNTIME_FAULT,
                f"external plant '{self.plant}' published no measurement for {quiet:.1f} s {since} "
                f"(timeouts.command_s = {self.p['stale_s']} s)",
            )


NODE_CLASS = PlantMonitor  # what the composed layout instantiates (heli_bringup.composed)


def main(argv: list[str] | None = None) -> int:
    return run_node(PlantMonitor, argv)


if __name__ == "__main__":
    exit_process(main())
