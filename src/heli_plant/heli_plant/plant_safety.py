"""The plant node's command safety, ROS side: the ``/heli/estop`` subscription and the ``/heli/safety``
publisher around the pure :class:`heli_plant.core.safety.CommandSafety` (the watchdog, the e-stop request and
the zero-PWM latch; docs/decisions.md#command-watchdog, docs/decisions.md#e-stop). The plant node calls it at
each valid command, each measurement it publishes and each period it integrates; everything else about the
plant's stepping stays in :mod:`heli_plant.plant_node`."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from rclpy.node import Node
from std_msgs.msg import String

from heli_common import topics
from heli_common.ros import ESTOP_READER_QOS, LATCHED_QOS, set_stamp
from heli_plant.core.safety import CommandSafety, SafetyStop, watchdog_bound_s


class PlantSafety:
    """One per plant node. ``on_estop`` is called (in the executor) when an e-stop arrives, so that a plant
    waiting for a command (lockstep) can act at once instead of at its next period."""

    def __init__(self, node: Node, ts_s: float, watchdog_s: float, on_estop: Callable[[], None]) -> None:
        from heli_msgs.msg import SafetyEvent

        self._node = node
        self.ts_s = ts_s
        self.core = CommandSafety(watchdog_bound_s(watchdog_s, ts_s), ts_s)
        self._event = SafetyEvent
        self._on_estop_cb = on_estop
        self.pub_safety = node.create_publisher(SafetyEvent, topics.SAFETY, LATCHED_QOS)
        # Two readers of /heli/estop: a volatile one matches every reliable writer (`ros2 topic pub` too), a
        # transient-local one gets what a latched writer sent before this node existed (an e-stop before the run).
        self.sub_estop = [
            node.create_subscription(String, topics.ESTOP, self._on_estop, qos)
            for qos in (ESTOP_READER_QOS, LATCHED_QOS)
        ]

    @staticmethod
    def now_s() -> float:
        return time.monotonic()  # the steady clock the plant's schedule runs on

    @property
    def watchdog_s(self) -> float:
        return self.core.watchdog.timeout_s

    def command(self, step: int) -> None:
        self.core.command(step, self.now_s())

    def begin_tick(self) -> None:
        """A tick of the plant's clock (real time): the watchdog counts its periods in them."""
        self.core.begin_tick()

    def measurement(self, step: int) -> None:
        self.core.measurement(step)

    def apply(self, u: tuple[float, float], step: int) -> tuple[tuple[float, float], SafetyStop | None]:
        """The PWM for [t_step, t_step+1): ``u``, or zero once stopped; a new stop is published here."""
        applied, stop = self.core.apply(u, step, self.now_s())
        if stop is not None:
            self.publish(stop)
        return applied, stop

    def publish(self, stop: SafetyStop) -> None:
        msg = self._event()
        set_stamp(msg.header.stamp, stop.step * self.ts_s)
        msg.step = stop.step
        msg.kind = stop.kind
        msg.last_command_step = stop.last_command_step
        msg.command_age_s = stop.command_age_s
        msg.watchdog_s = stop.watchdog_s
        msg.reason = stop.reason
        msg.source = self._node.get_name()
        self.pub_safety.publish(msg)  # the node's finish logs the line

    def _on_estop(self, msg: Any) -> None:
        if self.core.stop is not None:
            return
        self._node.get_logger().warning(f"e-stop received on {topics.ESTOP}: {msg.data!r}")
        self.core.request_estop(msg.data)
        self._on_estop_cb()
