#!/usr/bin/env python3
"""A rig emulator: a stand-alone rclpy node that behaves like the driver of a real 2-DOF helicopter, for a run
whose plant is external (``plant: {external: true, name: rig_emulator}``; the contract: docs/plant.md).

What makes it a rig's driver rather than heli-sil's plant:

* its own clock: a wall-clock timer at its own ``ts_s`` (a rig samples on its hardware clock; Quanser's Aero 2
  reads at 500 Hz), Measurement(k) stamped k·ts_s — a scenario of another Ts is refused by the bringup;
* its own model: a model file (``model_file``, default ``rig_a.yaml`` beside this file: a twin of a rig that
  differs from Table 4 the way an identified rig does) integrated by heli-sil's plant core, no disturbance;
* its own encoders (``counts_theta``, ``counts_psi``: 2880 and 4096 counts/rev, the Aero 2's pitch and yaw);
* no truth: it publishes no /heli/plant_truth and no /clock;
* an amplifier: enabled on ``~/start`` (std_srvs/Trigger, as the bringup calls it), zero PWM written and the
  amplifier disabled on a watchdog trip, an e-stop and at exit (SIGINT/SIGTERM);
* a command watchdog and the e-stop, with heli-sil's rules (``heli_plant.core.safety``): no valid command within
  ``watchdog_s`` (0: 2·ts_s) or a message on /heli/estop → zero PWM held, one heli_msgs/SafetyEvent on
  /heli/safety, the loop stopped until ``~/start`` again (which starts a new run from step 0).

    heli-sil run examples/rig_emulator/rig_cnn.yaml --domain-id 43 &
    ROS_DOMAIN_ID=43 python examples/rig_emulator/rig_emulator_node.py
    ROS_DOMAIN_ID=43 python examples/rig_emulator/rig_emulator_node.py --ros-args -p ts_s:=0.002

It imports what a third party may: heli_msgs, the model file reader and the plant core (docs/decisions.md#
examples-and-the-plant-core); the QoS are written out as any node would.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger

from heli_common.faults import injected_faults
from heli_common.model_file import ModelFileError, read_model
from heli_common.params import HeliParams
from heli_common.sensing import AxisSensor, SensorConfig
from heli_msgs.msg import Command, Measurement, SafetyEvent
from heli_plant.core import PlantConfig, PlantSimulator
from heli_plant.core.safety import CommandSafety, SafetyStop, watchdog_bound_s

HERE = Path(__file__).resolve().parent
START_MATCH_WAIT_S = 5.0  # ~/start's wait for the measurement subscribers to be matched (begin_when_matched)
START_SETTLE_S = 0.3  # without measurement_subscribers: no new subscriber for this long once all seen match
STEP_QOS = QoSProfile(  # the per-step topics: reliable, keep-all, volatile (docs/plant.md#the-contract)
    history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE
)
LATCHED_QOS = QoSProfile(  # /heli/safety: reliable, transient local
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
ESTOP_QOS = QoSProfile(  # /heli/estop as read: volatile, so that any reliable writer matches
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
RK4_STEP_S = 0.001


def _stamp(header: Any, t_s: float) -> None:
    header.stamp.sec, header.stamp.nanosec = divmod(int(round(t_s * 1e9)), 1_000_000_000)


class RigEmulator(Node):
    def __init__(self) -> None:
        super().__init__("rig_emulator")
        self.declare_parameter("model_file", str(HERE / "rig_a.yaml"))
        self.declare_parameter("ts_s", 0.01)
        self.declare_parameter("counts_theta", 2880)
        self.declare_parameter("counts_psi", 4096)
        self.declare_parameter("watchdog_s", 0.0)
        self.declare_parameter("theta0_rad", 0.92)
        # How many /heli/measurement subscribers to wait for at ~/start (0: as many as the graph shows, held
        # for START_SETTLE_S): the run's readers (recorder, estimator, controller, monitor: 4 for rig_cnn.yaml).
        self.declare_parameter("measurement_subscribers", 0)
        p = {name: self.get_parameter(name).value for name in self._parameters}
        self.ts_s = float(p["ts_s"])
        model = read_model(p["model_file"])  # a mistake: one line (ModelFileError) naming the file and field
        dt = RK4_STEP_S if self.ts_s >= RK4_STEP_S else self.ts_s
        self.config = PlantConfig(
            ts_s=self.ts_s,
            dt_s=dt,
            theta0_rad=float(p["theta0_rad"]),
            saturation=model.limits,
            sensors=SensorConfig(AxisSensor(int(p["counts_theta"])), AxisSensor(int(p["counts_psi"]))),
            actuators=model.actuators,
        )
        self.model = model
        # The measurement's nominal torques K(0)·U: the rig's software computes them with the model it believes
        # in, Table 4 here (the run's nominal model by default), not the emulated rig's true K.
        self.nominal = HeliParams()
        self.watchdog_s = watchdog_bound_s(float(p["watchdog_s"]), self.ts_s)
        self.measurement_subscribers = int(p["measurement_subscribers"])
        # One throwaway period: the RK4 kernel's load (seconds under load) happens here, not in the first step.
        PlantSimulator(model.params, self.config, None, self.nominal).advance(0.0, 0.0)
        self.faults = injected_faults(self.get_name())  # test-only (HELI_SIL_TEST_FAULTS), none in a real run
        self.pub_measurement = self.create_publisher(
            Measurement,
            "/heli/measurement",
            STEP_QOS,
            event_callbacks=PublisherEventCallbacks(matched=lambda _status: self.begin_when_matched()),
        )
        self.pub_safety = self.create_publisher(SafetyEvent, "/heli/safety", LATCHED_QOS)
        self.create_subscription(Command, "/heli/command", self.on_command, STEP_QOS)
        self.create_subscription(String, "/heli/estop", self.on_estop, ESTOP_QOS)
        self.create_service(Trigger, "~/start", self.on_start)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.timer: Any = None
        self.match_timer: Any = None  # from ~/start until Measurement(0) is out (begin_when_matched)
        self.match_deadline = 0.0
        self.amplifier = False
        self.sim: PlantSimulator | None = None
        self.get_logger().info(
            f"rig emulator: model {model.name!r} ({p['model_file']}), Ts = {self.ts_s * 1e3:g} ms, encoders "
            f"{p['counts_theta']}/{p['counts_psi']} counts/rev, watchdog {self.watchdog_s * 1e3:g} ms; "
            "waiting for ~/start"
        )

    # ------------------------------------------------------------------------------ start and stop
    def on_start(self, request: Any, response: Any) -> Any:
        if self.timer is not None or self.match_timer is not None:
            response.success, response.message = True, "already running"
            return response
        self.sim = PlantSimulator(self.model.params, self.config, None, self.nominal)
        self.safety = CommandSafety(self.watchdog_s, self.ts_s)
        self.latest_u, self.latest_step = (0.0, 0.0), -1
        self.lateness_s: list[float] = []
        self.amplifier = True
        self.get_logger().info("amplifier enabled")
        # Measurement(0) once the measurement publisher has matched every subscriber this node can see: DDS
        # discovery is not symmetric, a reader can know this writer before the writer knows the reader, and a
        # volatile sample published in between never reaches it (the bringup's monitor would then see
        # Measurement(1) first and stop the run). Bounded: after START_MATCH_WAIT_S it samples anyway, saying so.
        self.match_deadline = time.monotonic() + START_MATCH_WAIT_S
        self.match_since: tuple[int, float] | None = None  # (count, since when) all seen subscribers matched
        self.match_timer = self.create_timer(0.05, self.begin_when_matched, clock=self.steady)
        self.begin_when_matched()
        response.success, response.message = True, "started"
        return response

    def begin_when_matched(self) -> None:
        """Start sampling (Measurement(0), then the period timer) once every subscriber of /heli/measurement
        that the graph shows is matched to this publisher, or at the bound of ~/start's wait."""
        if self.match_timer is None:
            return
        now = time.monotonic()
        matched = self.pub_measurement.get_subscription_count()
        seen = self.count_subscribers("/heli/measurement")
        if self.measurement_subscribers > 0:
            needed = self.measurement_subscribers
            ready = matched >= needed
        else:  # the graph may not show a subscriber yet: all it shows matched, and no new one for a while
            needed = max(1, seen)
            if matched < needed:
                self.match_since = None
            elif self.match_since is None or self.match_since[0] != matched:
                self.match_since = (matched, now)
            ready = self.match_since is not None and now - self.match_since[1] >= START_SETTLE_S
        timed_out = now >= self.match_deadline
        if not ready and not timed_out:
            return
        if not ready:
            self.get_logger().warning(
                f"sampling after {START_MATCH_WAIT_S:g} s with {matched} of {needed} measurement subscribers matched"
            )
        self._drop_timer(self.match_timer)
        self.match_timer = None
        self.get_logger().info(f"sampling ({matched} measurement subscribers matched)")
        self.t0 = time.monotonic()
        self.publish_measurement()
        self.timer = self.create_timer(self.ts_s, self.on_tick, clock=self.steady)

    def _drop_timer(self, timer: Any) -> None:
        """Cancel and destroy ``timer`` (None: nothing)."""
        if timer is not None:
            timer.cancel()
            self.destroy_timer(timer)

    def stop_rotors(self, why: str) -> None:
        """Zero PWM written, the amplifier disabled, the loop stopped (until ~/start)."""
        self._drop_timer(self.match_timer)
        self._drop_timer(self.timer)
        self.match_timer = self.timer = None
        if self.amplifier or why == "exit":  # at exit always, as Quanser's terminate() writes 0 V and disables
            if self.amplifier:
                self.get_logger().info(self.lateness_line())
            self.amplifier = False
            self.get_logger().info(f"0 PWM written, amplifier disabled ({why})")

    # ------------------------------------------------------------------------------------ the loop
    def on_command(self, msg: Command) -> None:
        if self.timer is None or self.sim is None:
            return
        u = (msg.u_theta_pwm, msg.u_psi_pwm)
        if not all(math.isfinite(v) for v in u) or msg.step > self.sim.step or msg.step < self.latest_step:
            return  # not valid: never applied, never feeds the watchdog
        self.latest_u, self.latest_step = u, msg.step
        self.safety.command(msg.step, time.monotonic())

    def on_estop(self, msg: String) -> None:
        if self.timer is not None:
            self.get_logger().warning(f"e-stop received: {msg.data!r}")
            self.safety.request_estop(msg.data)

    def on_tick(self) -> None:
        """Sample k+1 is due at t0 + (k+1)·Ts: integrate [t_k, t_k+1) with the command held (or zero), sample
        the encoders, publish Measurement(k+1); late ticks catch up on the schedule."""
        assert self.sim is not None
        now = time.monotonic()
        self.safety.begin_tick()  # the watchdog counts periods in the ticks of this clock
        first = self.sim.step
        while self.timer is not None and now >= self.t0 + (self.sim.step + 1) * self.ts_s:
            self.lateness_s.append(now - (self.t0 + (self.sim.step + 1) * self.ts_s))
            u, stop = self.safety.apply(self.latest_u, self.sim.step, now)
            self.sim.advance(*u)
            self.publish_measurement()
            if stop is not None:
                self.publish_stop(stop)
                self.stop_rotors(stop.kind)
        if self.sim.step - first > 1:  # an overrun: as a rig's driver reports samples it could not keep
            self.get_logger().warning(
                f"overrun: {self.sim.step - first} periods integrated in one tick (steps {first}..{self.sim.step - 1})"
            )

    def lateness_line(self) -> str:
        """The schedule kept, over the periods integrated: p50 / p99 / p99.9 / max of the lateness after each
        period's due instant t0 + (k+1)·Ts, and how many were later than Ts/2."""
        if not self.lateness_s:
            return "lateness: no period integrated"
        late = sorted(self.lateness_s)

        def pct(q: float) -> float:
            return late[min(len(late) - 1, int(q / 100.0 * len(late)))] * 1e3

        half = sum(1 for x in late if x > 0.5 * self.ts_s)
        return (
            f"lateness over {len(late)} periods at Ts = {self.ts_s * 1e3:g} ms: p50 {pct(50):.3f} ms, "
            f"p99 {pct(99):.3f} ms, p99.9 {pct(99.9):.3f} ms, max {late[-1] * 1e3:.3f} ms; "
            f"{half} later than Ts/2"
        )

    def publish_measurement(self) -> None:
        assert self.sim is not None
        m = self.sim.measurement()
        msg = Measurement()
        _stamp(msg.header, m.step * self.ts_s)  # the hardware clock: sample count times its period
        msg.step = m.step
        msg.theta_rad, msg.psi_rad = m.theta_rad, m.psi_rad
        if m.step == self.faults.nan_at_step:
            msg.theta_rad = float("nan")
        msg.u_theta_pwm, msg.u_psi_pwm = m.u_theta_pwm, m.u_psi_pwm
        msg.tau_theta_nominal_nm, msg.tau_psi_nominal_nm = m.tau_theta_nominal_nm, m.tau_psi_nominal_nm
        self.pub_measurement.publish(msg)
        self.safety.measurement(m.step)

    def publish_stop(self, stop: SafetyStop) -> None:
        msg = SafetyEvent()
        _stamp(msg.header, stop.step * self.ts_s)
        msg.step, msg.kind, msg.reason, msg.source = stop.step, stop.kind, stop.reason, self.get_name()
        msg.last_command_step, msg.command_age_s, msg.watchdog_s = (
            stop.last_command_step,
            stop.command_age_s,
            stop.watchdog_s,
        )
        self.pub_safety.publish(msg)
        self.get_logger().error(stop.line(self.get_name()))


def main() -> int:
    rclpy.init()
    node = None
    try:
        node = RigEmulator()
        rclpy.spin(node)
    except ModelFileError as exc:  # one line naming the file and the field
        print(f"[ERROR] rig_emulator: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.stop_rotors("exit")
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
