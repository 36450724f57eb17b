"""Topic names and message types of the heli-sil graph (one place, used by nodes, bringup, analysis)."""

from __future__ import annotations

MEASUREMENT = "/heli/measurement"
PLANT_TRUTH = "/heli/plant_truth"
COMMAND = "/heli/command"
ESTIMATE = "/heli/estimate"
TRACKING = "/heli/tracking"
CLOCK = "/clock"
TIMING = "/heli/timing"  # real-time mode: the plant's schedule, one StepTiming per step
# real-time mode: each loop node's step timing, one NodeTiming per step (heli_common.step_timing)
ESTIMATOR_TIMING = "/heli/timing/estimator"
CONTROLLER_TIMING = "/heli/timing/controller"
NODE_TIMING_TOPICS = {"estimator": ESTIMATOR_TIMING, "controller": CONTROLLER_TIMING}
# Safety (docs/plant.md#stale-command-and-e-stop): the plant's watchdog or e-stop action, once, when it applies
# zero PWM; and the e-stop itself, any message on it (std_msgs/String: who and why), latched. Recorded as events.
SAFETY = "/heli/safety"
ESTOP = "/heli/estop"
SHADOW_PREFIX = "/heli/shadow"
# Every node's parameter changes (rclpy publishes them): recorded, not one per step, so not counted.
PARAMETER_EVENTS = "/parameter_events"
PARAMETER_EVENT_TYPE = "rcl_interfaces/msg/ParameterEvent"
# Readiness: each gated node publishes its name here once its publishers have matched their readers
# (heli_common.ros.ReadinessGate); the bringup starts the run when every gated node has. Not recorded.
READY = "/heli/ready"
READY_TYPE = "std_msgs/msg/String"

MSG_TYPES = {
    MEASUREMENT: "heli_msgs/msg/Measurement",
    PLANT_TRUTH: "heli_msgs/msg/PlantTruth",
    COMMAND: "heli_msgs/msg/Command",
    ESTIMATE: "heli_msgs/msg/Estimate",
    TRACKING: "heli_msgs/msg/Tracking",
    CLOCK: "rosgraph_msgs/msg/Clock",
    TIMING: "heli_msgs/msg/StepTiming",
    ESTIMATOR_TIMING: "heli_msgs/msg/NodeTiming",
    CONTROLLER_TIMING: "heli_msgs/msg/NodeTiming",
    SAFETY: "heli_msgs/msg/SafetyEvent",
    ESTOP: "std_msgs/msg/String",
}
# Topics recorded as they come, not counted (no fixed number per run): the recorder's event topics.
EVENT_TOPICS = (PARAMETER_EVENTS, SAFETY, ESTOP)

HELI_MSG_NAMES = (
    "Measurement",
    "PlantTruth",
    "Command",
    "Estimate",
    "Tracking",
    "StepTiming",
    "NodeTiming",
    "SafetyEvent",
)


def shadow_estimate_topic(estimator_name: str) -> str:
    """Topic of an estimator running in shadow (recorded, never read by the controller)."""
    return f"{SHADOW_PREFIX}/{estimator_name}/estimate"
