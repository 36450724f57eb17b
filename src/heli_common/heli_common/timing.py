"""The sampling convention of every heli-sil run: one definition of the default periods and of the grid check.

Ts is the control / estimation sample period (10 ms by default, 1 ms works); dt is the plant's RK4 step
(1 ms). Ts must be a whole multiple of dt, so that each control period holds a whole number of RK4 steps
(docs/decisions.md#ts-and-dt).
"""

from __future__ import annotations

DEFAULT_TS_S = 0.010
DEFAULT_DT_S = 0.001
DEFAULT_DURATION_S = 120.0  # scenario length of Section IV-B
GRID_TOLERANCE = 1e-9
TS_MATCH_TOLERANCE_S = 1e-9  # two sample periods are "the same Ts" within this
NS_PER_S = 1_000_000_000  # ROS time stamps and bag log times are integer nanoseconds


def is_whole_multiple(ts_s: float, dt_s: float) -> bool:
    """True when ``ts_s`` is a whole multiple (≥ 1) of ``dt_s``, to :data:`GRID_TOLERANCE` relative."""
    if not (ts_s > 0.0 and dt_s > 0.0):
        return False
    ratio = ts_s / dt_s
    return round(ratio) >= 1 and abs(ratio - round(ratio)) <= GRID_TOLERANCE * max(1.0, ratio)


def substeps(ts_s: float, dt_s: float) -> int:
    """Number of RK4 steps of ``dt_s`` in one control period ``ts_s`` (ValueError if not whole)."""
    if not is_whole_multiple(ts_s, dt_s):
        raise ValueError(f"ts_s ({ts_s}) must be a whole multiple of dt_s ({dt_s})")
    return int(round(ts_s / dt_s))


def same_ts(a_s: float, b_s: float) -> bool:
    """True when two sample periods are equal to :data:`TS_MATCH_TOLERANCE_S`."""
    return abs(a_s - b_s) <= TS_MATCH_TOLERANCE_S
