"""A plant's command safety, without rclpy: the command watchdog, the e-stop request and the zero-PWM latch.

One definition for every plant that holds a command on the wall clock: heli-sil's plant node in real time
(:mod:`heli_plant.plant_node`) and the rig emulator (``examples/rig_emulator``), and what a driver of a real rig
is asked to do (docs/plant.md#stale-command-and-e-stop). Times are seconds of any monotonic clock the caller
passes in (the node's steady clock; a fake one in the tests), so the rules are tested without ROS.

* **Watchdog** (:class:`CommandWatchdog`, docs/decisions.md#command-watchdog): no valid command within
  ``watchdog_s`` (default :data:`WATCHDOG_PERIODS` · Ts), counted in the plant's periods → zero PWM, applied
  from the period the plant integrates next and held until the run stops. It arms with the first valid command
  (before it the plant applies zero anyway); the plant's own lateness is not the controller's.
* **E-stop** (docs/decisions.md#e-stop): a message on ``/heli/estop`` → zero PWM from the next step the plant
  integrates (within one period), held.
* Either way the plant publishes one :class:`SafetyStop` (``heli_msgs/SafetyEvent`` on ``/heli/safety``) and
  the run stops with :data:`EXIT_WATCHDOG` or :data:`EXIT_ESTOP`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# Exit codes of a plant stopped by its safety (and of `heli-sil run` for such a run):
# docs/running.md#faults-and-exit-codes.
EXIT_WATCHDOG = 5
EXIT_ESTOP = 6
KIND_WATCHDOG = "watchdog"
KIND_ESTOP = "estop"
EXIT_CODES = {KIND_WATCHDOG: EXIT_WATCHDOG, KIND_ESTOP: EXIT_ESTOP}
WATCHDOG_PERIODS = 2  # the default bound: 2·Ts
ZERO_PWM = (0.0, 0.0)


def watchdog_bound_s(watchdog_s: float, ts_s: float) -> float:
    """The watchdog's bound: ``watchdog_s`` when > 0, else the default :data:`WATCHDOG_PERIODS` · Ts."""
    if not ts_s > 0.0:
        raise ValueError(f"the sample period must be > 0, got {ts_s!r}")
    return float(watchdog_s) if watchdog_s > 0.0 else WATCHDOG_PERIODS * float(ts_s)


class CommandWatchdog:
    """Expired when no valid command arrived within ``timeout_s``, counted in the plant's own periods: the
    measurements it published at earlier ticks of its clock that no valid command has answered since
    (module docstring). ``timeout_s`` = W periods (rounded up; default 2): zero PWM once W are unanswered.

    The plant calls :meth:`begin_tick` at each tick of its clock (a tick may integrate several periods when it
    catches up), :meth:`measurement` for each measurement it publishes, :meth:`command` at each valid command's
    arrival and :meth:`expired` before each period it integrates. Counting the plant's own measurements, not
    wall time, makes the bound the same whatever the plant's lateness: a plant late at every tick still stops a
    dead controller's rotors from t_j + 2·Ts on, and one that catches up several periods in one tick (it was
    starved) does not blame the controller for what it published in that tick, which nothing could answer yet
    (the bound then holds from the periods after the catch-up)."""

    def __init__(self, timeout_s: float, period_s: float):
        if not (timeout_s > 0.0 and period_s > 0.0):
            raise ValueError(f"watchdog: timeout_s and period_s must be > 0, got {timeout_s!r}, {period_s!r}")
        self.timeout_s = float(timeout_s)
        self.period_s = float(period_s)
        self.periods = max(1, math.ceil(self.timeout_s / self.period_s - 1e-9))
        self.armed = False
        self.newest_step = -1  # the newest valid command's step
        self._arrived_s = 0.0  # when the newest valid command arrived
        self._tick = 0
        self._unanswered: list[tuple[int, int]] = []  # (tick, step) of measurements newer than the command

    def begin_tick(self) -> None:
        self._tick += 1

    def command(self, step: int, now_s: float) -> None:
        """A valid command for ``step`` arrived (any step the plant accepts)."""
        self.armed = True
        self._arrived_s = now_s
        self.newest_step = max(self.newest_step, step)
        self._unanswered = [(tick, s) for tick, s in self._unanswered if s > self.newest_step]

    def measurement(self, step: int) -> None:
        """The plant published Measurement(step) at this tick."""
        if self.armed and step > self.newest_step:
            self._unanswered.append((self._tick, step))

    def unanswered_periods(self) -> int:
        """Measurements published at ticks before this one that no valid command has answered."""
        return sum(1 for tick, _ in self._unanswered if tick < self._tick)

    def age_s(self, now_s: float) -> float:
        """Wall time since the newest valid command arrived (0 before the first)."""
        return now_s - self._arrived_s if self.armed else 0.0

    def expired(self) -> bool:
        return self.armed and self.unanswered_periods() >= self.periods


@dataclass(frozen=True)
class SafetyStop:
    """What a plant's safety did: from ``step`` on it applies zero PWM (the fields of ``heli_msgs/SafetyEvent``)."""

    kind: str  # KIND_WATCHDOG | KIND_ESTOP
    step: int  # zero PWM over [t_step, t_step+1) and after
    last_command_step: int  # newest valid command (-1: none)
    command_age_s: float  # wall time from its arrival to the stop [s]
    watchdog_s: float
    reason: str

    @property
    def exit_code(self) -> int:
        return EXIT_CODES[self.kind]

    def line(self, plant: str = "plant") -> str:
        """The run's one line for this stop."""
        return f"{self.kind}: {plant} applies zero PWM from step {self.step} and holds it: {self.reason}"


class CommandSafety:
    """The watchdog, a pending e-stop and the latch a plant consults before each period it integrates:
    :meth:`apply` returns the PWM to apply (the latest valid command, or zero once stopped) and, once, the
    :class:`SafetyStop` to publish."""

    def __init__(self, watchdog_s: float, period_s: float):
        self.watchdog = CommandWatchdog(watchdog_s, period_s)
        self.stop: SafetyStop | None = None
        self.last_command_step = -1
        self._estop: str | None = None

    def command(self, step: int, now_s: float) -> None:
        """A valid command for ``step`` arrived (ignored once stopped: zero is held)."""
        if self.stop is None:
            self.last_command_step = max(self.last_command_step, step)
            self.watchdog.command(step, now_s)

    def begin_tick(self) -> None:
        self.watchdog.begin_tick()

    def measurement(self, step: int) -> None:
        self.watchdog.measurement(step)

    def request_estop(self, reason: str) -> None:
        """An e-stop arrived: zero PWM from the next period integrated (the first request's reason is kept)."""
        if self._estop is None:
            self._estop = reason or "(no reason given)"

    @property
    def estop_pending(self) -> bool:
        return self.stop is None and self._estop is not None

    def apply(self, u: tuple[float, float], step: int, now_s: float) -> tuple[tuple[float, float], SafetyStop | None]:
        """The PWM to apply over [t_step, t_step+1), and the stop if it happens now (None otherwise)."""
        if self.stop is not None:
            return ZERO_PWM, None
        age = self.watchdog.age_s(now_s)
        bound = self.watchdog.timeout_s
        if self._estop is not None:
            self.stop = SafetyStop(KIND_ESTOP, step, self.last_command_step, age, bound, f"e-stop: {self._estop}")
        elif self.watchdog.expired():
            newest = f"Command({self.last_command_step})"
            periods = self.watchdog.periods
            self.stop = SafetyStop(
                KIND_WATCHDOG,
                step,
                self.last_command_step,
                age,
                bound,
                f"no valid command within {bound * 1e3:.1f} ms ({periods} periods unanswered; the newest, {newest}, "
                f"arrived {age * 1e3:.1f} ms ago)",
            )
        else:
            return u, None
        return ZERO_PWM, self.stop
