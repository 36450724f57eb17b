"""The bounded wait for acknowledgements before a node exits (:func:`heli_common.ros.wait_for_acks`): the full
bound when nothing interrupts it, cut to the interrupt budget once a stop signal arrives during it (a node that
finished by itself used to wait its whole 2 s for a reader that had died while the run was being stopped).
Time is a fake clock the fake publishers move, so nothing here depends on the machine's speed."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from rclpy.qos import DurabilityPolicy

from heli_common import ros


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def monotonic(self) -> float:
        return self.now


class FakePublisher:
    """Never acknowledged (a dead reader) unless ``acked``; each wait moves the fake clock by its timeout;
    ``signal_at`` (fake seconds after the start) appends a SIGINT to ``interrupted`` on the first wait past it."""

    def __init__(
        self,
        clock: FakeClock,
        interrupted: list[int],
        acked: bool = False,
        signal_at: float | None = None,
        latched: bool = False,
    ):
        self.clock, self.interrupted, self.acked, self.signal_at = clock, interrupted, acked, signal_at
        durability = DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE
        self.qos_profile = SimpleNamespace(durability=durability)
        self.start = clock.now
        self.waited = 0.0
        self.waited_from: float | None = None  # the fake time of its first wait

    def wait_for_all_acked(self, duration) -> bool:
        if self.waited_from is None:
            self.waited_from = self.clock.now
        if self.acked:
            return True
        seconds = duration.nanoseconds / 1e9
        self.clock.now += seconds
        self.waited += seconds
        if self.signal_at is not None and not self.interrupted and self.clock.now - self.start >= self.signal_at:
            self.interrupted.append(2)
        return False


@pytest.fixture
def clock(monkeypatch):
    fake = FakeClock()
    monkeypatch.setattr(ros, "time", SimpleNamespace(monotonic=fake.monotonic))
    return fake


def test_without_a_signal_the_full_bound_is_waited(clock):
    interrupted: list[int] = []
    dead = FakePublisher(clock, interrupted)
    assert ros.wait_for_acks([dead], ros.ACK_TIMEOUT_S, interrupted) is False
    assert dead.waited == pytest.approx(ros.ACK_TIMEOUT_S, abs=1e-9)


def test_a_signal_during_the_wait_cuts_it_to_the_interrupt_budget(clock):
    interrupted: list[int] = []
    dead = FakePublisher(clock, interrupted, signal_at=0.3)
    other = FakePublisher(clock, interrupted)
    assert ros.wait_for_acks([dead, other], ros.ACK_TIMEOUT_S, interrupted) is False
    waited = dead.waited + other.waited
    # noticed within one slice of the signal, then at most the interrupt budget in all
    assert 0.3 + ros.INTERRUPT_ACK_BUDGET_S - 1e-9 <= waited <= 0.3 + ros.ACK_SLICE_S + ros.INTERRUPT_ACK_BUDGET_S
    assert waited < ros.ACK_TIMEOUT_S / 2


def test_acknowledged_publishers_return_at_once(clock):
    interrupted: list[int] = []
    live = [FakePublisher(clock, interrupted, acked=True) for _ in range(3)]
    assert ros.wait_for_acks(live, ros.ACK_TIMEOUT_S, interrupted) is True
    assert clock.now == 100.0


def test_a_node_already_told_to_stop_waits_the_budget_only(clock):
    interrupted = [15]
    dead = FakePublisher(clock, interrupted)
    assert ros.wait_for_acks([dead], ros.INTERRUPT_ACK_BUDGET_S, interrupted) is False
    assert dead.waited == pytest.approx(ros.INTERRUPT_ACK_BUDGET_S, abs=1e-9)


def test_the_latched_event_publishers_are_waited_for_first(clock):
    """A SIGKILLed controller never acknowledges the measurements: had their publisher gone first it would have
    spent the whole budget, and the node exited before the recorder had /heli/safety (seen in the suite)."""
    interrupted = [15]
    dead_step_topic = FakePublisher(clock, interrupted)
    safety = FakePublisher(clock, interrupted, acked=True, latched=True)
    assert ros.wait_for_acks([dead_step_topic, safety], ros.INTERRUPT_ACK_BUDGET_S, interrupted) is False
    assert safety.waited_from == 100.0 and dead_step_topic.waited_from == 100.0  # the event first, at once
    assert dead_step_topic.waited == pytest.approx(ros.INTERRUPT_ACK_BUDGET_S, abs=1e-9)
