"""The graph of a run: which node processes a scenario starts, with which declared ROS parameters, and
which topics the recorder records. Pure (no rclpy): the supervisor (:mod:`heli_bringup.supervisor`) starts
what this module plans.

Every node is configured with ordinary ROS parameters (a parameters file per node): the plant with its
physics and timing, the controller with one parameter per setting (``scheme``, ``theta_gains.k3``, ...),
each estimator with ``estimator`` and ``options.<name>``; the plant's true model under its own names
(``j_eq_p_kgm2``, ``k_pp``, ...), the run's nominal model as ``nominal.*`` on every node that uses it
(docs/decisions.md#plant-and-nominal-model). `ros2 param get` shows them all.

An external plant (``plant: {external: true, name}``, docs/plant.md) is no process of the run: in its place the
``plant_monitor`` node checks what it publishes and ends the run after N steps; every node that reads its topics
waits (``min_publishers.*``) until it has matched the plant's publisher, and the plant's own ``~/start`` is what
the bringup calls.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from heli_common import topics
from heli_common.execution import LAYOUT_SEPARATE, MODE_REALTIME
from heli_common.model_file import RigModel
from heli_common.model_params import nominal_parameters
from heli_common.realtime import RealtimeConfig
from heli_common.sensing import SensorConfig, flatten
from heli_estimator.core.checkpoint_selection import (
    CheckpointChoice,
    CheckpointSelectionError,
    choice_for_estimator,
)
from heli_estimator.core.registry import estimator_entry, needs_truth
from heli_sim.config import LOOP_SCRIPTED, EstimatorChoice
from heli_sim.scenario import Scenario

RECORDER = "recorder"
VIEWER = "viewer"
PLANT_MONITOR = "plant_monitor"
VIEWER_ENDPOINT_FILE = "viewer.json"
REALTIME_VIEW_TICK_HZ = 50.0
COMPOSED = "composed"
LOG_TAIL_LINES = 25


@dataclass
class NodeProcess:
    """One node process of a run: its name, module (``python -m``) and ROS parameters."""

    name: str
    module: str
    params: dict[str, Any]
    gated: bool = True  # answers ~/ready
    hosts: list[str] = field(default_factory=list)  # graph nodes this process runs (default: itself)
    command: list[str] = field(default_factory=list)
    proc: Any = None  # subprocess.Popen once started
    pidfd: int | None = None
    log_path: Path | None = None
    in_loop: bool = False  # on the command's path (plant, the estimator the controller reads, the controller)

    def __post_init__(self) -> None:
        if not self.hosts:
            self.hosts = [self.name]

    def tail(self, lines: int = LOG_TAIL_LINES) -> str:
        if self.log_path is None or not self.log_path.exists():
            return "(no log)"
        text = self.log_path.read_text(encoding="utf-8", errors="replace").splitlines()
        return "\n".join(text[-lines:]) if text else "(empty log)"


@dataclass
class RunPlan:
    """What a run starts and expects: its processes, the recorded topics, N, and the node that drives the
    steps (``plant`` for a scenario, ``player`` for a bag replay; it is started last via ``~/start``)."""

    name: str
    headline: str
    nodes: list[NodeProcess]
    recorded: dict[str, str]
    n_steps: int
    ts_s: float
    executor: str
    timeouts: dict[str, float]
    source_text: str
    driver: str = "plant"
    step_topic: str = topics.MEASUREMENT  # one message per step reached
    layout: str = LAYOUT_SEPARATE
    notes: list[str] = field(default_factory=list)  # printed in the run summary (e.g. the checkpoint choices)
    finisher: str = ""  # the node whose finish ends the run (default: the driver); an external plant's monitor
    external_plant: str = ""  # the name of a plant the user starts (docs/plant.md), '' for heli-sil's
    realtime: bool = False  # the plant runs on the wall clock (its watchdog guards the command)
    realtime_settings: RealtimeConfig = RealtimeConfig()  # applied to the processes of the nodes in the loop

    @property
    def finishing_node(self) -> str:
        return self.finisher or self.driver


def estimator_node_name(estimator: str, shadow: bool) -> str:
    return f"estimator_{estimator}" if shadow else "estimator"


def estimator_process(
    choice: EstimatorChoice,
    shadow: bool,
    ts_s: float,
    readers: int,
    sensors: SensorConfig | None = None,
    nominal: RigModel | None = None,
    extra: dict[str, Any] | None = None,
) -> NodeProcess:
    """An estimator node: in the loop on /heli/estimate, or in shadow on /heli/shadow/<name>/estimate, with the
    run's nominal model (``nominal.*``; default Table 4). An estimator that reads the sensor data sheet gets
    the run's ``sensors.*`` parameters (default: exact)."""
    params = (
        choice.node_parameters()
        | nominal_parameters(nominal if nominal is not None else RigModel())
        | {
            "output_topic": topics.shadow_estimate_topic(choice.name) if shadow else topics.ESTIMATE,
            "ts_s": ts_s,
            "min_subscribers.estimate": readers,
        }
        | dict(extra or {})
    )
    if estimator_entry(choice.name).uses_sensors:
        params |= flatten(sensors if sensors is not None else SensorConfig(), "sensors")
    return NodeProcess(estimator_node_name(choice.name, shadow), "heli_estimator.estimator_node", params)


def recorder_process(
    bag_path: Path,
    recorded: dict[str, str],
    n_steps: int,
    source_text: str,
    checkpoints_yaml: str = "",
    external_topics: list[str] | None = None,
) -> NodeProcess:
    """The recorder; with ``external_topics`` (published by a user's own node) it is gated: its ``~/ready``
    waits until it has matched a publisher on each (:class:`heli_bringup.recorder.Recorder`)."""
    external = list(external_topics or [])
    return NodeProcess(
        RECORDER,
        "heli_bringup.recorder",
        {
            "bag_path": str(bag_path),
            "topics": list(recorded),
            "types": list(recorded.values()),
            "expected_messages": n_steps,
            "event_topics": list(EVENT_TYPES),
            "event_types": list(EVENT_TYPES.values()),
            "scenario_yaml": source_text,
            "checkpoints_yaml": checkpoints_yaml,
            "external_topics": external or [""],
        },
        gated=bool(external),
    )


# What the recorder records as it comes, not counted: every parameter change, and the safety topics (a plant's
# watchdog / e-stop action, the e-stop itself: docs/plant.md#stale-command-and-e-stop).
EVENT_TYPES = {
    topics.PARAMETER_EVENTS: topics.PARAMETER_EVENT_TYPE,
    topics.SAFETY: topics.MSG_TYPES[topics.SAFETY],
    topics.ESTOP: topics.MSG_TYPES[topics.ESTOP],
}


def plant_monitor_process(s: Scenario, gated: list[str]) -> NodeProcess:
    """The stand-in for an external plant (:mod:`heli_bringup.plant_monitor`): it checks every measurement of
    the user's plant (steps, stamps, finite, rate) and its safety events, and finishes after N steps."""
    assert s.external_plant is not None
    return NodeProcess(
        PLANT_MONITOR,
        "heli_bringup.plant_monitor",
        {
            "plant_name": s.external_plant.name,
            "ts_s": s.ts_s,
            "n_steps": s.n_steps,
            "mode": s.mode,
            "stale_s": s.timeouts["command_s"],
            "gated_nodes": [*gated, PLANT_MONITOR],
        },
    )


def checkpoint_choices(s: Scenario) -> dict[str, CheckpointChoice]:
    """{estimator node name: which checkpoints it loads and why} for the learned estimators of a run
    (heli_estimator.core.checkpoint_selection). One whose selection fails is left out: its node fails at
    start-up naming the cause."""
    config = s.config
    out: dict[str, CheckpointChoice] = {}
    for choice, shadow in config.estimators():
        if choice.external:
            continue
        try:
            found = choice_for_estimator(choice.name, s.ts_s, config.plant.config.sensors, choice.options)
        except CheckpointSelectionError:
            continue
        if found is not None:
            out[estimator_node_name(choice.name, shadow)] = found
    return out


def checkpoints_yaml(choices: dict[str, CheckpointChoice]) -> str:
    """The recorder's ``checkpoints_yaml`` (the bag's ``custom_data``): {node: choice record}; '' for none."""
    import yaml

    return yaml.safe_dump({node: c.record() for node, c in choices.items()}, sort_keys=True) if choices else ""


def build_graph(s: Scenario, bag_path: Path) -> tuple[list[NodeProcess], dict[str, str]]:
    """Processes of a scenario with their parameters, and the recorded topics with their types."""
    config = s.config
    external_plant = config.external_plant
    # An external plant (docs/plant.md) publishes the measurement (and truth, if it says so), never /clock.
    plant_topics = (
        (topics.MEASUREMENT, topics.PLANT_TRUTH, topics.CLOCK)
        if external_plant is None
        else (topics.MEASUREMENT, *((topics.PLANT_TRUTH,) if external_plant.truth else ()))
    )
    recorded: dict[str, str] = {t: topics.MSG_TYPES[t] for t in (*plant_topics, topics.COMMAND)}
    estimators = config.estimators()
    control = config.controller_choice
    external_controller = control is not None and control.external
    external_topics = [topics.COMMAND] if external_controller else []  # published by a user's own node
    # the readers of an external plant's topics wait until they have matched its publishers
    from_plant: dict[str, Any] = {}
    if external_plant is not None:
        external_topics += list(plant_topics)
        from_plant = {"min_publishers.measurement": 1}
    controller_uses_estimate = control is not None and control.reads_estimate and not control.external
    if control is not None and not external_controller:
        recorded[topics.TRACKING] = topics.MSG_TYPES[topics.TRACKING]
    realtime = s.mode == MODE_REALTIME and external_plant is None  # heli-sil's plant keeps the schedule
    if realtime:
        recorded[topics.TIMING] = topics.MSG_TYPES[topics.TIMING]
    n_measurement_readers = 1 + 1 + len(estimators)  # recorder, loop node, estimators
    n_truth_readers = 1 + sum(needs_truth(c.name) for c, _ in estimators if not c.external)
    nodes = []
    if external_plant is None:
        nodes.append(
            NodeProcess(
                "plant",
                "heli_plant.plant_node",
                dict(s.plant_node)
                | {
                    "min_subscribers.measurement": n_measurement_readers,
                    "min_subscribers.truth": n_truth_readers,
                    "min_subscribers.clock": 1,
                    # the user's own controller: the plant waits (bounded) for its /heli/command publisher
                    "min_publishers.command": int(external_controller),
                },
                in_loop=True,
            )
        )
    for choice, shadow in estimators:
        if choice.external:  # the user's own node: recorded and waited for, not started
            recorded[topics.ESTIMATE] = topics.MSG_TYPES[topics.ESTIMATE]
            external_topics.append(topics.ESTIMATE)
            continue
        node = estimator_process(
            choice,
            shadow,
            s.ts_s,
            readers=1 + (1 if (not shadow and controller_uses_estimate) else 0),
            sensors=config.plant.config.sensors,
            nominal=config.nominal,
            extra=from_plant | ({"min_publishers.truth": 1} if from_plant and needs_truth(choice.name) else {}),
        )
        recorded[node.params["output_topic"]] = topics.MSG_TYPES[topics.ESTIMATE]
        node.in_loop = not shadow and controller_uses_estimate
        if realtime and node.in_loop:
            _time_steps(node, topics.ESTIMATOR_TIMING, recorded)
        nodes.append(node)
    if config.loop == LOOP_SCRIPTED:
        nodes.append(
            NodeProcess(
                "scripted_commander",
                "heli_controller.scripted_commander",
                dict(config.scripted) | config.nominal_parameters() | {"min_subscribers.command": 2} | from_plant,
                in_loop=True,
            )
        )
    elif not external_controller:  # an external controller is the user's node: recorded, waited for, not started
        assert control is not None
        nodes.append(
            NodeProcess(
                "controller",
                "heli_controller.controller_node",
                control.node_parameters(s.ts_s, config.nominal)
                | {
                    "min_subscribers.command": 2,
                    "min_subscribers.tracking": 1,
                    "min_publishers.estimate": int(config.estimator is not None and config.estimator.external),
                }
                | from_plant,
                in_loop=True,
            )
        )
        if realtime:
            _time_steps(nodes[-1], topics.CONTROLLER_TIMING, recorded)
    if external_plant is not None:
        nodes.append(plant_monitor_process(s, [n.name for n in nodes if n.gated] + [RECORDER]))
    nodes.insert(
        0,
        recorder_process(
            bag_path,
            recorded,
            s.n_steps,
            s.source_text,
            checkpoints_yaml(checkpoint_choices(s)),
            external_topics,
        ),
    )
    if s.view.enabled:
        nodes.append(viewer_process(s, nodes, recorded, bag_path.parent / "logs" / VIEWER_ENDPOINT_FILE))
    return nodes, recorded


def _time_steps(node: NodeProcess, topic: str, recorded: dict[str, str]) -> None:
    """Real time: a loop node publishes its step timing on ``topic`` (recorded; its gate waits for the recorder)."""
    node.params |= {"timing_topic": topic, "min_subscribers.timing": 1}
    recorded[topic] = topics.MSG_TYPES[topic]


def viewer_note(s: Scenario) -> str:
    """Where the viewer listens, for the bringup's first line (the viewer's own log has it too)."""
    if not s.view.enabled:
        return ""
    where = f"ws://{s.view.host}:{s.view.port}" if s.view.port else f"a free port (logs/{VIEWER_ENDPOINT_FILE})"
    return f", viewer on {where} (Foxglove WebSocket)"


def viewer_process(s: Scenario, nodes: list[NodeProcess], recorded: dict[str, str], endpoint: Path) -> NodeProcess:
    """The live viewer (:mod:`heli_bringup.viewer`): every recorded topic, the parameters of every node; it
    subscribes once the gated nodes are ready, so it is not gated itself and nothing waits for it. Lockstep
    runs are shown as the newest sample of each topic, ``view.lockstep_rate_hz`` times per wall second;
    realtime runs at every step (forwarded in batches, ``REALTIME_VIEW_TICK_HZ`` times a second)."""
    return NodeProcess(
        VIEWER,
        "heli_bringup.viewer",
        {
            "topics": list(recorded),
            "types": list(recorded.values()),
            # /heli/estop (std_msgs/String) has no stamp of its own: recorded, not shown live
            "event_topics": [t for t in EVENT_TYPES if t != topics.ESTOP],
            "event_types": [m for t, m in EVENT_TYPES.items() if t != topics.ESTOP],
            "host": s.view.host,
            "port": s.view.port,
            "endpoint_file": str(endpoint),
            "rate_hz": REALTIME_VIEW_TICK_HZ if s.mode == MODE_REALTIME else s.view.lockstep_rate_hz,
            "every_step": s.mode == MODE_REALTIME,
            "backlog": s.view.backlog,
            "gated_nodes": [n.name for n in nodes if n.gated],
            "parameter_nodes": [n.name for n in nodes],
            "parameter_writes": s.view.parameter_writes,
        },
        gated=False,
    )


def scenario_plan(s: Scenario, bag_path: Path) -> RunPlan:
    nodes, recorded = build_graph(s, bag_path)
    headline = (
        f"scenario '{s.name}': {s.n_steps} steps at Ts={s.ts_s} s, {s.mode}, loop={s.loop}, "
        f"estimators={s.estimator_names() or 'none'}"
    )
    choice = s.config.controller_choice
    if choice is not None:
        headline += f", controller={choice.name}{' (external node)' if choice.external else ''}"
    external = s.external_plant
    if external is not None:
        headline += f", plant={external.name} (external node)"
    return RunPlan(
        s.name,
        headline
        + f", layout={s.layout}"
        + (f", rt: {s.realtime.describe()}" if s.realtime.enabled else "")
        + viewer_note(s),
        nodes,
        recorded,
        s.n_steps,
        s.ts_s,
        s.executor,
        s.timeouts,
        s.source_text,
        layout=s.layout,
        notes=[c.describe() for c in checkpoint_choices(s).values()],
        driver=external.name if external is not None else "plant",
        finisher=PLANT_MONITOR if external is not None else "",
        external_plant=external.name if external is not None else "",
        realtime=s.mode == MODE_REALTIME,
        realtime_settings=s.realtime,
    )
