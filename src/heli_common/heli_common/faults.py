"""Fault injection for tests, outside every node's public surface (no ROS parameter, nothing in
``ros2 param list``): the test harness sets one environment variable in the run's environment,

    HELI_SIL_TEST_FAULTS="estimator.nan_at_step=300,plant.kill_at_step=1200"

and each node reads the entries for its own name when it starts (:func:`injected_faults`). Faults:

* ``kill_at_step``: SIGKILL the node's process on reaching this step, before publishing it (plant, estimator,
  controller);
* ``nan_at_step``: publish a NaN at this step (estimator: the estimate; scripted_commander: the command);
* ``stop_at_step``: stop answering from this step on, like a hung node (scripted_commander).

Without the variable (every real run) every fault is off (-1).
"""

from __future__ import annotations

import os
import signal
from collections.abc import Mapping
from dataclasses import dataclass, fields

FAULTS_ENV = "HELI_SIL_TEST_FAULTS"
NEVER = -1


@dataclass(frozen=True)
class InjectedFaults:
    """The faults one node injects (steps; -1: never)."""

    kill_at_step: int = NEVER
    nan_at_step: int = NEVER
    stop_at_step: int = NEVER


FAULT_NAMES = tuple(f.name for f in fields(InjectedFaults))


def parse_faults(text: str, node_name: str) -> InjectedFaults:
    """The faults of ``node_name`` in a ``HELI_SIL_TEST_FAULTS`` value; ValueError naming a bad entry."""
    found: dict[str, int] = {}
    for entry in filter(None, (e.strip() for e in text.split(","))):
        key, sep, value = entry.partition("=")
        node, dot, fault = key.strip().rpartition(".")
        if not sep or not dot or fault not in FAULT_NAMES:
            raise ValueError(
                f"{FAULTS_ENV}: entry {entry!r} is not <node>.<fault>=<step> with a fault of {list(FAULT_NAMES)}"
            )
        try:
            step = int(value)
        except ValueError:
            raise ValueError(f"{FAULTS_ENV}: entry {entry!r}: the step must be an integer") from None
        if node == node_name:
            found[fault] = step
    return InjectedFaults(**found)


def injected_faults(node_name: str, environ: Mapping[str, str] = os.environ) -> InjectedFaults:
    """The faults the test harness asked ``node_name`` to inject (none without ``HELI_SIL_TEST_FAULTS``)."""
    return parse_faults(environ.get(FAULTS_ENV, ""), node_name)


def faults_variable(**by_node: Mapping[str, int]) -> dict[str, str]:
    """``{HELI_SIL_TEST_FAULTS: value}`` for a run's environment, e.g.
    ``faults_variable(estimator={"nan_at_step": 300})``."""
    for faults in by_node.values():
        InjectedFaults(**faults)  # a TypeError names an unknown fault
    value = ",".join(f"{node}.{fault}={step}" for node, faults in by_node.items() for fault, step in faults.items())
    return {FAULTS_ENV: value}


def kill_self_at(step: int, kill_at_step: int) -> None:
    """SIGKILL this process when ``step`` reaches ``kill_at_step`` (a real SIGKILL, so nothing is flushed or
    acknowledged — exactly like ``kill -9`` from outside, but at a chosen step)."""
    if 0 <= kill_at_step == step:
        os.kill(os.getpid(), signal.SIGKILL)
