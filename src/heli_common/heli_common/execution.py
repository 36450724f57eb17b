"""How a run executes, one definition each: the stepping modes, the rclpy executors, the process layouts and
the status of a finished run (pure, no rclpy)."""

from __future__ import annotations

MODE_LOCKSTEP = "lockstep"  # the plant advances only on the command of the current step (deterministic)
MODE_REALTIME = "realtime"  # a wall-clock timer at Ts advances the plant with the latest command held
MODES = (MODE_LOCKSTEP, MODE_REALTIME)

EXECUTOR_EVENTS = "events"  # rclpy.experimental.EventsExecutor (about 2x lower latency here)
EXECUTOR_SINGLE_THREADED = "single_threaded"
EXECUTOR_CHOICES = (EXECUTOR_EVENTS, EXECUTOR_SINGLE_THREADED)

# Set by the bringup in every node process it starts: the node exits when that process dies (no orphans).
PARENT_PID_ENV = "HELI_SIL_PARENT_PID"

# Process layouts of a run: one process per node, or every node in one process and one executor.
LAYOUT_SEPARATE = "separate"
LAYOUT_COMPOSED = "composed"
LAYOUTS = (LAYOUT_SEPARATE, LAYOUT_COMPOSED)

# How a run ended, as a sweep's results table and a comparison's status record it.
STATUS_OK = "ok"
STATUS_FAILED = "failed"
