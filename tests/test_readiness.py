"""How a run learns that its graph is connected, without polling (docs/decisions.md#start-up): a node's
readiness gate (:class:`heli_common.ros.ReadinessGate`) announces the node on ``/heli/ready`` once, when its
publishers have matched their readers, and not before; the supervisor's start-up wait also wakes when one of
its processes exits (:class:`heli_bringup.supervisor.ExitWatch`)."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable

import pytest

from heli_bringup.supervisor import ExitWatch

SPIN_BOUND_S = 30.0  # discovery in one process takes milliseconds; the bound only ends a broken test


def _spin_until(executor: object, done: Callable[[], bool]) -> bool:
    deadline = time.monotonic() + SPIN_BOUND_S
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)  # type: ignore[attr-defined]
    return done()


@pytest.mark.graph
def test_a_gate_announces_its_node_once_when_every_reader_has_matched():
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from heli_common import topics
    from heli_common.domains import DomainLease
    from heli_common.ros import READY_READER_QOS, STEP_DATA_QOS, ReadinessGate

    lease = DomainLease()
    context = Context()
    rclpy.init(context=context, domain_id=lease.domain_id)
    try:
        talker = rclpy.create_node("talker", context=context)
        listener = rclpy.create_node("listener", context=context)
        heard: list[str] = []
        listener.create_subscription(String, topics.READY, lambda msg: heard.append(msg.data), READY_READER_QOS)
        pub = talker.create_publisher(String, "/data", STEP_DATA_QOS)
        gate = ReadinessGate(talker, {"data": (pub, 2)})
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(talker)
        executor.add_node(listener)
        listener.create_subscription(String, "/data", lambda _msg: None, STEP_DATA_QOS)
        assert _spin_until(executor, lambda: pub.get_subscription_count() == 1)
        assert not gate.announced and gate.status() == (False, "data: 1/2 subscribers matched")
        listener.create_subscription(String, "/data", lambda _msg: None, STEP_DATA_QOS)
        assert _spin_until(executor, lambda: bool(heard)), gate.status()
        assert gate.announced and heard == ["/talker"]
        listener.create_subscription(String, "/data", lambda _msg: None, STEP_DATA_QOS)  # a third: no second word
        assert _spin_until(executor, lambda: pub.get_subscription_count() == 3)
        executor.spin_once(timeout_sec=0.1)
        assert heard == ["/talker"]
    finally:
        rclpy.try_shutdown(context=context)
        lease.release()


def test_the_start_up_wait_wakes_when_a_process_exits():
    child = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"], stdin=subprocess.PIPE)
    pidfd = os.pidfd_open(child.pid)
    woke = threading.Event()
    watch = ExitWatch([pidfd], woke.set)
    try:
        assert not woke.is_set()
        assert child.stdin is not None
        child.stdin.close()  # the child reads EOF and exits
        assert woke.wait(timeout=SPIN_BOUND_S)
    finally:
        watch.close()
        os.close(pidfd)
        child.wait()


def test_a_closed_watch_wakes_nobody():
    child = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"], stdin=subprocess.PIPE)
    pidfd = os.pidfd_open(child.pid)
    woke = threading.Event()
    try:
        ExitWatch([pidfd], woke.set).close()  # returns: its thread has ended
        assert not woke.is_set()
    finally:
        assert child.stdin is not None
        child.stdin.close()
        child.wait()
        os.close(pidfd)
