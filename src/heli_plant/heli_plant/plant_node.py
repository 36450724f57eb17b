"""ROS 2 node ``plant``: the simulated 2-DOF helicopter.

Publishes, once per control step k: ``/heli/measurement`` (what a rig measures), ``/heli/plant_truth``
(evaluation only) and ``/clock`` (simulated time t_k). Subscribes to ``/heli/command``.

* ``lockstep`` (default): sample k → k+1 only after a valid Command(k) arrived; if none arrives within
  ``command_timeout_s`` of wall-clock time the run stops with exit code 1 and an error naming the topic.
* ``realtime``: a wall-clock timer at Ts advances the plant with the latest valid command held. The schedule
  t0 + (k+1)·Ts is anchored on the timer's own phase (:class:`RealtimeSchedule`), and every step's timing is
  published on ``/heli/timing``. Its command watchdog applies zero PWM, held, when no valid command arrived
  within ``watchdog_s`` (default 2·Ts), and the run stops with exit code 5.
* An e-stop (any message on ``/heli/estop``) applies zero PWM from the next period integrated (lockstep: at
  once), held; the run stops with exit code 6. Either action is published once on ``/heli/safety``
  (:mod:`heli_plant.plant_safety`, :mod:`heli_plant.core.safety`).

A command that is non-finite or for another step is rejected (logged, counted, never integrated); more than
``max_rejected_commands`` rejections stop the run. All physics is in :mod:`heli_plant.core`.
"""

from __future__ import annotations

import math
import time
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import Trigger

from heli_common import topics
from heli_common.realtime import GcDelta, gc_safe_point
from heli_common.ros import (
    CLOCK_QOS,
    EXIT_OK,
    EXIT_RUNTIME_FAULT,
    STEP_DATA_QOS,
    FinishableNode,
    ReadinessGate,
    RecordMessage,
    declare_parameters,
    exit_process,
    kill_self_at,
    node_faults,
    run_node,
    set_stamp,
)
from heli_common.signals import Measurement, PlantTruth
from heli_plant.core.safety import ZERO_PWM
from heli_plant.plant_config import PLANT_PARAMS, WATCHDOG_PERIOD_S, PlantSetup
from heli_plant.plant_safety import PlantSafety


class RealtimeSchedule:
    """The timing path of real-time mode: sample k+1 is due at t0 + (k+1)·Ts of the steady clock, and what
    ``/heli/timing`` (``heli_msgs/StepTiming``) records for each step advanced (docs/decisions.md#real-time-scheduling).

    * t0 is read from the timer once it exists — the instant its period began, so the ticks fall on the due
      instants. (It was taken before sample 0 was published and the timer made: the first publish takes
      40-600 ms — each reliable writer's first send to each reader — and the timer's phase, fixed at its
      creation, trailed the schedule by that time modulo Ts: every step of a run was that much late, e.g. a
      120 s run with a p50 of 5.26 ms and every step later than Ts/2.)
    * Start-up (:meth:`pre_roll`): the schedule begins once the loop has answered sample 0 — t0 moves on by
      whole periods until Command(0) is in, at most ``limit_s`` (at once when no command publisher is
      matched). The first message over each connection is slow (a first send; a reader that matches its
      writer after the writer matched it gets the samples from the next heartbeat on: the controller's first
      input arrived 200 ms late), which cost the first 20-30 steps of every run before."""

    def __init__(self, ts_s: float, msg_cls: type, limit_s: float) -> None:
        self.ts_s = ts_s
        self.limit_s = limit_s
        self.t0_s = 0.0
        self.rolling = True  # start-up: waiting for the loop's answer to sample 0
        self.pre_roll_s = 0.0  # how long the start-up waited
        self._since_s = 0.0
        self._msg = msg_cls()  # reused: rclpy serialises on publish
        self._stamp = self._msg.header.stamp
        self._gc = GcDelta()
        self._sample_started_s = 0.0
        self.sample_published_s = 0.0  # publishing the latest sample ended (steady clock)
        self.sample_publish_s = 0.0  # and took this long

    def anchor(self, timer: Timer) -> None:
        """t0 from the timer: its next call is due at t0 + Ts."""
        until_s = timer.time_until_next_call()
        now = time.monotonic()
        self.t0_s = now + (until_s or 0) * 1e-9 - self.ts_s
        self._since_s = now
        self._gc.take()  # what came before the run (the start-up collections) is no step's

    def pre_roll(self, now_s: float, answered: bool) -> bool:
        """Start-up: True while the schedule waits for Command(0) (``answered``: it is in), t0 moved on by the
        periods gone so that the ticks stay on the due instants; False once the schedule runs (also when
        ``limit_s`` has passed without an answer: step 0 is then a miss, as any other)."""
        if not self.rolling:
            return False
        if answered or now_s - self._since_s > self.limit_s:
            self.rolling = False
            self.pre_roll_s = now_s - self._since_s
            return False
        self.t0_s += (math.floor((now_s - self.due_s(0)) / self.ts_s) + 1) * self.ts_s
        return True

    def due_s(self, step: int) -> float:
        """When the advance from ``step`` to ``step`` + 1 is due (steady clock)."""
        return self.t0_s + (step + 1) * self.ts_s

    def sample_publishing(self) -> None:
        self._sample_started_s = time.monotonic()

    def sample_published(self, now_s: float) -> None:
        self.sample_published_s = now_s
        self.sample_publish_s = now_s - self._sample_started_s

    def message(self, step: int, t_s: float, tick_s: float, due_s: float, command_step: int, missed: bool) -> Any:
        msg = self._msg
        set_stamp(self._stamp, t_s)
        msg.step = step
        msg.lateness_s = tick_s - due_s
        msg.command_step = max(command_step, 0)
        msg.deadline_missed = missed
        msg.tick_s = tick_s
        msg.sample_published_s = self.sample_published_s
        msg.publish_s = self.sample_publish_s
        msg.gc_s, msg.gc_collections = self._gc.take()
        return msg


class PlantNode(FinishableNode):
    def __init__(self, **node_kwargs: object) -> None:
        super().__init__("plant", **node_kwargs)
        self.p = declare_parameters(self, PLANT_PARAMS)
        self.faults = node_faults(self)  # test-only, from the environment (heli_common.faults)
        self.sim = PlantSetup.from_parameters(self.p).simulator()
        # A throwaway period on a second simulator: the RK4 kernel's JIT load (1-4 s under load) happens here,
        # before ~/ready, not in the run's first step (where it also delayed any stop by as much).
        PlantSetup.from_parameters(self.p).simulator().advance(0.0, 0.0)
        self.n_steps = self.p["n_steps"]
        self.lockstep = self.p["mode"] == "lockstep"
        self.rejected_commands = 0
        self.started = False
        self._latest_u = (0.0, 0.0)
        self._latest_command_step = -1  # real time: step of the latest valid command (-1: none yet)
        self.deadline_misses = 0
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)

        self.pub_measurement = self.create_publisher(self._msg("Measurement"), topics.MEASUREMENT, STEP_DATA_QOS)
        self.pub_truth = self.create_publisher(self._msg("PlantTruth"), topics.PLANT_TRUTH, STEP_DATA_QOS)
        self.pub_clock = self.create_publisher(ClockMsg, topics.CLOCK, CLOCK_QOS)
        self._out_clock = ClockMsg()  # reused: rclpy serialises on publish
        self._out_measurement = RecordMessage(Measurement, self._msg("Measurement"))
        self._out_truth = RecordMessage(PlantTruth, self._msg("PlantTruth"))
        self.pub_timing = None
        self.schedule: RealtimeSchedule | None = None
        if not self.lockstep:
            self.pub_timing = self.create_publisher(self._msg("StepTiming"), topics.TIMING, STEP_DATA_QOS)
            self.schedule = RealtimeSchedule(self.p["ts_s"], self._msg("StepTiming"), self.p["command_timeout_s"])
        self.sub_command = self.create_subscription(
            self._msg("Command"), topics.COMMAND, self._on_command, STEP_DATA_QOS
        )
        self.safety = PlantSafety(self, self.p["ts_s"], self.p["watchdog_s"], self._on_estop)
        self.gate = ReadinessGate(
            self,
            {
                "measurement": (self.pub_measurement, self.p["min_subscribers.measurement"]),
                "truth": (self.pub_truth, self.p["min_subscribers.truth"]),
                "clock": (self.pub_clock, self.p["min_subscribers.clock"]),
            }
            | ({"timing": (self.pub_timing, self.p["min_subscribers.clock"])} if self.pub_timing else {}),
            {"command (external controller)": (self.sub_command, self.p["min_publishers.command"])}
            if self.p["min_publishers.command"] > 0
            else {},
        )
        self.srv_start = self.create_service(Trigger, "~/start", self._on_start)
        self._last_progress_wall_s = self._now_wall_s()
        self.watchdog = self.create_timer(WATCHDOG_PERIOD_S, self._on_watchdog, clock=self._wall)
        self.realtime_timer: Timer | None = None
        self.get_logger().info(
            f"plant ready to start: {self.n_steps} steps, Ts={self.p['ts_s']} s, dt={self.p['dt_s']} s, "
            f"mode={self.p['mode']}, disturbance case {self.p['disturbance_case']}"
        )

    @staticmethod
    def _msg(name: str):
        import heli_msgs.msg

        return getattr(heli_msgs.msg, name)

    @staticmethod
    def _now_wall_s() -> float:
        return time.monotonic()  # the steady clock (CLOCK_MONOTONIC), without building an rclpy Time

    # ------------------------------------------------------------------------------------ start
    def _on_start(self, request: Any, response: Any):
        ready, why = self.gate.status()
        if self.started:
            response.success, response.message = True, "already started"
        elif not ready:
            response.success, response.message = False, f"not ready: {why}"
        elif self.safety.core.estop_pending:
            response.success, response.message = False, f"e-stop received before the start ({topics.ESTOP})"
        else:
            self._start()
            response.success, response.message = True, "started"
        return response

    def _start(self) -> None:
        self.started = True
        self.wall_start_s = time.perf_counter()
        self._publish_sample()
        if self.schedule is not None:
            self.realtime_timer = self.create_timer(self.p["ts_s"], self._on_realtime_tick, clock=self._wall)
            self.schedule.anchor(self.realtime_timer)

    # --------------------------------------------------------------------------------- stepping
    def _publish_sample(self) -> None:
        kill_self_at(self.sim.step, self.faults.kill_at_step)
        if self.schedule is not None:
            self.schedule.sample_publishing()
        self.pub_measurement.publish(self._out_measurement.fill(self.sim.measurement()))
        self.pub_truth.publish(self._out_truth.fill(self.sim.truth()))
        set_stamp(self._out_clock.clock, self.sim.t_s)
        self.pub_clock.publish(self._out_clock)
        self.safety.measurement(self.sim.step)
        self._last_progress_wall_s = self._now_wall_s()
        if self.schedule is not None:
            self.schedule.sample_published(self._last_progress_wall_s)

    def _advance(self, u_theta_pwm: float, u_psi_pwm: float) -> None:
        try:
            self.sim.advance(u_theta_pwm, u_psi_pwm)
        except FloatingPointError as exc:
            self.finish(EXIT_RUNTIME_FAULT, str(exc))
            return
        if self.sim.step >= self.n_steps:
            self._complete()
        else:
            self._publish_sample()

    def _complete(self) -> None:
        wall = time.perf_counter() - self.wall_start_s
        misses = "" if self.lockstep else f"; {self.deadline_misses} deadline misses (last command held)"
        self.finish(
            EXIT_OK,
            f"{self.n_steps} steps simulated in {wall:.3f} s wall "
            f"({self.n_steps * self.p['ts_s'] / wall:.1f}x real time); "
            f"{self.rejected_commands} commands rejected{misses}",
        )

    def _reject(self, why: str) -> None:
        self.rejected_commands += 1
        self.get_logger().error(
            f"rejected command on {topics.COMMAND}: {why} ({self.rejected_commands} rejected so far)"
        )
        if self.rejected_commands > self.p["max_rejected_commands"]:
            self.finish(EXIT_RUNTIME_FAULT, f"rejected command on {topics.COMMAND}: {why}")

    def _on_command(self, msg: Any) -> None:
        if not self.started or self.exit_code is not None:
            return
        u = (msg.u_theta_pwm, msg.u_psi_pwm)
        if not all(math.isfinite(v) for v in u):
            self._reject(f"non-finite PWM (u_theta_pwm={u[0]!r}, u_psi_pwm={u[1]!r}) for step {msg.step}")
            return
        if self.lockstep:
            if msg.step != self.sim.step:
                self._reject(f"command for step {msg.step} while waiting for step {self.sim.step}")
                return
            self._advance_safely(u)
        elif msg.step <= self.sim.step:
            if msg.step >= self._latest_command_step:
                self._latest_u, self._latest_command_step = u, msg.step
                self.safety.command(msg.step)
        else:
            self._reject(f"command for future step {msg.step} (plant at step {self.sim.step})")

    def _on_realtime_tick(self) -> None:
        """Real time: sample k+1 is due at t0 + (k+1)·Ts of the steady clock. A late tick advances every
        step that is due (the schedule never drifts); each advance applies the latest valid command, and one
        whose Command(k) has not arrived is a deadline miss: the last command is held, as on a rig. Both
        are published per step on /heli/timing and counted."""
        if self.exit_code is not None:
            return
        assert self.pub_timing is not None and self.schedule is not None  # real time, the only mode with this tick
        now = self._now_wall_s()
        if self.schedule.rolling and not self._end_pre_roll(now):
            return
        self.safety.begin_tick()
        while self.exit_code is None and self.sim.step < self.n_steps:
            due = self.schedule.due_s(self.sim.step)
            if now < due:
                break
            missed = self._latest_command_step != self.sim.step
            self.deadline_misses += int(missed)
            self.pub_timing.publish(
                self.schedule.message(self.sim.step, self.sim.t_s, now, due, self._latest_command_step, missed)
            )
            self._advance_safely(self._latest_u)
        gc_safe_point(self.get_name())  # sample k+1 is out: idle until the next tick (docs/decisions.md)

    # ---------------------------------------------------------------------------- command safety
    def _advance_safely(self, u: tuple[float, float]) -> None:
        """Advance with ``u`` unless the command safety (watchdog, e-stop) has stopped the plant: then zero PWM
        over this period, the stop published once on /heli/safety, and the run ends with its exit code
        (docs/decisions.md#command-watchdog, docs/decisions.md#e-stop)."""
        applied, stop = self.safety.apply(u, self.sim.step)
        if stop is not None:
            self.prompt_exit = True  # its controller may be dead: no 2 s wait for a reader that never answers
            self.finish(stop.exit_code, stop.line(self.get_name()))
        self._advance(*applied)

    def _on_estop(self) -> None:
        """An e-stop: in real time the next period integrated applies it (within one period); a lockstep plant
        waits for no command and applies it now."""
        if self.started and self.lockstep and self.exit_code is None:
            self._advance_safely(ZERO_PWM)

    def _end_pre_roll(self, now: float) -> bool:
        """Start-up of real time (:meth:`RealtimeSchedule.pre_roll`): True once the schedule runs."""
        assert self.schedule is not None
        nobody = self.sub_command.get_publisher_count() == 0  # a plant run by hand, without a controller
        if self.schedule.pre_roll(now, self._latest_command_step >= 0 or nobody):
            return False
        waited = f"the loop answered sample 0 after {self.schedule.pre_roll_s:.3f} s"
        if nobody:
            self.get_logger().info("real time: no /heli/command publisher; the schedule starts at once")
        elif self._latest_command_step < 0:
            self.get_logger().warning(f"real time: no Command(0) within {self.schedule.limit_s} s; the schedule starts")
        else:
            self.get_logger().info(f"real time: {waited}; the schedule starts")
        return True

    def destroy_node(self) -> None:
        # The step reached, in the log whatever ended the run (fault trials compare it with the bag).
        self.get_logger().info(f"stopped at step {self.sim.step} (samples 0..{self.sim.step} published)")
        super().destroy_node()

    def _on_watchdog(self) -> None:
        if self.exit_code is not None:
            return
        if not self.started:
            if self.p["autostart"] and self.gate.status()[0]:
                self._start()
            return
        if self.lockstep and self._now_wall_s() - self._last_progress_wall_s > self.p["command_timeout_s"]:
            self.finish(
                EXIT_RUNTIME_FAULT,
                f"timed out after {self.p['command_timeout_s']} s waiting on {topics.COMMAND} "
                f"for the command of step {self.sim.step} "
                f"({self.rejected_commands} commands rejected so far)",
            )


NODE_CLASS = PlantNode  # what the composed layout instantiates (heli_bringup.composed)


def main(argv: list[str] | None = None) -> int:
    return run_node(PlantNode, argv)


if __name__ == "__main__":
    exit_process(main())
