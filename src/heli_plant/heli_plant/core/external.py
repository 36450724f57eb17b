"""What a plant that is not heli-sil's must publish, checked (pure): the rules of docs/plant.md#the-contract
that a measurement alone can break. The bringup's ``plant_monitor`` node applies them to every
``/heli/measurement`` of an external plant (a rig's driver, another simulator) and stops the run with one line
naming the first broken rule.

* **Steps**: 0, 1, 2, … without gaps or repeats.
* **Stamps**: Measurement(k) is stamped t_k = k·Ts of the scenario (a rig: its sample count times its period,
  the hardware clock), to :data:`STAMP_TOLERANCE` of a period — a plant sampling at another Ts fails here at
  step 1.
* **Finite**: every number of the measurement.
* **Rate** (real time only): over the run so far, the mean wall-clock period between measurements within
  [1/:data:`RATE_BAND`, :data:`RATE_BAND`]·Ts once :data:`RATE_MIN_SAMPLES` samples and
  :data:`RATE_MIN_WALL_S` have passed — for a plant that stamps by the scenario's Ts but samples at its own.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

STAMP_TOLERANCE = 0.01  # of a period
RATE_BAND = 2.0
RATE_MIN_SAMPLES = 50
RATE_MIN_WALL_S = 0.5
MEASUREMENT_NUMBERS = (
    "theta_rad",
    "psi_rad",
    "u_theta_pwm",
    "u_psi_pwm",
    "tau_theta_nominal_nm",
    "tau_psi_nominal_nm",
)


class MeasurementCheck:
    """Feed every measurement of an external plant to :meth:`check`; it returns '' or the first broken rule,
    one line (module docstring). ``realtime``: the wall-clock rate is checked too."""

    def __init__(self, ts_s: float, realtime: bool):
        if not ts_s > 0.0:
            raise ValueError(f"ts_s must be > 0, got {ts_s!r}")
        self.ts_s = float(ts_s)
        self.realtime = realtime
        self.next_step = 0
        self._first_wall_s: float | None = None

    def check(self, step: int, stamp_s: float, values: Mapping[str, float], wall_s: float) -> str:
        if step != self.next_step:
            before = f"after step {self.next_step - 1}" if self.next_step else "first"
            return f"Measurement({step}) arrived {before}: steps must be 0, 1, 2, ... without gaps or repeats"
        for name in MEASUREMENT_NUMBERS:
            value = values[name]
            if not math.isfinite(value):
                return f"Measurement({step}) has {name} = {value!r}: every number must be finite"
        expected = step * self.ts_s
        if abs(stamp_s - expected) > STAMP_TOLERANCE * self.ts_s:
            implied = f" (a period of {stamp_s / step * 1e3:.3f} ms)" if step else ""
            return (
                f"Measurement({step}) is stamped {stamp_s:.6f} s{implied}, not step·Ts = {expected:.6f} s: "
                f"it samples at another Ts than the scenario's {self.ts_s * 1e3:g} ms"
            )
        if self._first_wall_s is None:
            self._first_wall_s = wall_s
        elapsed = wall_s - self._first_wall_s
        if self.realtime and step >= RATE_MIN_SAMPLES and elapsed >= RATE_MIN_WALL_S:
            period = elapsed / step
            if not (self.ts_s / RATE_BAND <= period <= self.ts_s * RATE_BAND):
                return (
                    f"Measurement({step}): {step} periods in {elapsed:.3f} s of wall time, one every "
                    f"{period * 1e3:.3f} ms: it runs at another rate than the scenario's Ts = {self.ts_s * 1e3:g} ms"
                )
        self.next_step = step + 1
        return ""
