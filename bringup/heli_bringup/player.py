"""ROS 2 node ``player``: replays the measurements (and plant truth) of a recorded bag into a graph of
estimators, in lockstep: step k+1 is published only once every estimator answered step k. A bag without plant
truth (a rig's, docs/plant.md) replays its measurements alone.

The recorded CDR bytes are published unchanged, so an estimator sees exactly the messages it saw live; no
plant and no controller run. Started by :mod:`heli_bringup.replay` (``~/start``, like the plant).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rosbags.rosbag2 import Reader
from std_srvs.srv import Trigger

from heli_common import topics
from heli_common.bags import heli_typestore
from heli_common.paramspec import ParamSpec, min_subscriber_specs
from heli_common.ros import (
    EXIT_OK,
    EXIT_RUNTIME_FAULT,
    STEP_DATA_QOS,
    FinishableNode,
    ParameterValidationError,
    ReadinessGate,
    declare_parameters,
    exit_process,
    run_node,
)

PLAYED_TOPICS = {"measurement": topics.MEASUREMENT, "truth": topics.PLANT_TRUTH}
PLAYER_PARAMS = [
    ParamSpec("source_bag", "", "bag directory whose measurements (and truth) are replayed"),
    ParamSpec("wait_topics", [""], "estimate topics that must answer step k before step k+1 is published"),
    ParamSpec("autostart", False, "start as soon as matched (false: wait for ~/start)"),
] + min_subscriber_specs(PLAYED_TOPICS)


OPTIONAL_TOPICS = ("truth",)  # a rig records no plant truth


def load_steps(bag: Path) -> dict[str, list[bytes]]:
    """Raw CDR messages of the played topics the bag has, in step order (steps must be 0..N-1 without gaps);
    the measurement is required, the plant truth is not (:data:`OPTIONAL_TOPICS`)."""
    store = heli_typestore()
    out: dict[str, list[bytes]] = {}
    with Reader(bag) as reader:
        for label, topic in PLAYED_TOPICS.items():
            conns = [c for c in reader.connections if c.topic == topic and c.msgcount > 0]
            if not conns and label in OPTIONAL_TOPICS:
                continue
            if not conns:
                raise ParameterValidationError(f"parameter 'source_bag': {bag} has no topic {topic}")
            rows = []
            for conn, _, raw in reader.messages(connections=conns):
                msg: Any = store.deserialize_cdr(raw, conn.msgtype)  # a heli_msgs class, registered at run time
                rows.append((msg.step, bytes(raw)))
            rows.sort()
            if [s for s, _ in rows] != list(range(len(rows))):
                raise ParameterValidationError(f"parameter 'source_bag': {topic} in {bag} has gaps in its steps")
            out[label] = [raw for _, raw in rows]
    if len({len(v) for v in out.values()}) != 1:
        raise ParameterValidationError(f"parameter 'source_bag': topics of {bag} differ in length")
    return out


class Player(FinishableNode):
    def __init__(self, **node_kwargs: object) -> None:
        super().__init__("player", **node_kwargs)
        self.p = declare_parameters(self, PLAYER_PARAMS)
        bag = Path(self.p["source_bag"])
        if not (bag / "metadata.yaml").exists():
            raise ParameterValidationError(f"parameter 'source_bag': {bag} is not a rosbag2 directory")
        self.steps = load_steps(bag)
        self.n_steps = len(self.steps["measurement"])
        from heli_msgs.msg import Estimate, Measurement, PlantTruth

        types = {"measurement": Measurement, "truth": PlantTruth}
        self.pubs = {
            label: self.create_publisher(types[label], PLAYED_TOPICS[label], STEP_DATA_QOS) for label in self.steps
        }
        wait = [t for t in self.p["wait_topics"] if t]
        self.answered = dict.fromkeys(wait, -1)
        self.subs = [self.create_subscription(Estimate, t, self._answer_callback(t), STEP_DATA_QOS) for t in wait]
        self.gate = ReadinessGate(
            self, {label: (pub, self.p[f"min_subscribers.{label}"]) for label, pub in self.pubs.items()}
        )
        self.srv_start = self.create_service(Trigger, "~/start", self._on_start)
        self.k = -1
        self.get_logger().info(f"replaying {self.n_steps} steps of {bag}")

    def _on_start(self, request: Any, response: Any):
        ready, why = self.gate.status()
        response.success = ready
        response.message = "started" if ready else f"not ready: {why}"
        if ready and self.k < 0:
            self._publish_next()
        return response

    def _publish_next(self) -> None:
        self.k += 1
        if self.k >= self.n_steps:
            self.finish(EXIT_OK, f"replayed {self.n_steps} steps")
            return
        for label, pub in self.pubs.items():
            pub.publish(self.steps[label][self.k])
        if not self.answered:
            self._publish_next()

    def _answer_callback(self, topic: str):
        def on_estimate(msg: Any) -> None:
            if msg.step != self.answered[topic] + 1:
                self.finish(
                    EXIT_RUNTIME_FAULT, f"{topic}: estimate for step {msg.step} after step {self.answered[topic]}"
                )
                return
            self.answered[topic] = msg.step
            if all(v >= self.k for v in self.answered.values()):
                self._publish_next()

        return on_estimate


NODE_CLASS = Player  # what the composed layout instantiates (heli_bringup.composed)


def main(argv: list[str] | None = None) -> int:
    return run_node(Player, argv)


if __name__ == "__main__":
    exit_process(main())
