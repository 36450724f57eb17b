"""A recorder killed with SIGKILL in the middle of a real run through the bringup: the bag it leaves is
recovered (heli_bringup.bag_recover) into a complete, readable bag that holds consecutive steps 0..k on every
per-step topic, with k within 1 s of simulated time of the step the plant had published at the kill."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import yaml

from graph_util import assert_readable, scenario
from heli_bringup.bag_recover import STATUS_COMPLETE, recover_bag
from heli_bringup.graph import RECORDER
from heli_bringup.supervisor import Runner
from heli_common import topics
from heli_common.bags import read_bag

pytestmark = pytest.mark.graph
TS_S = 0.001
MAX_LOSS_S = 1.0


class StepProbe:
    """Subscribes to /heli/measurement in the run's domain (like `ros2 topic echo`), spinning in a thread,
    and keeps the latest step seen."""

    def __init__(self, domain_id: int):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        from heli_common.ros import STEP_DATA_QOS
        from heli_msgs.msg import Measurement

        self.latest = -1
        self._context = Context()
        rclpy.init(context=self._context, domain_id=domain_id)
        self._node = rclpy.create_node("crash_probe", context=self._context)
        self._node.create_subscription(Measurement, topics.MEASUREMENT, self._on_measurement, STEP_DATA_QOS)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _on_measurement(self, msg) -> None:
        self.latest = max(self.latest, msg.step)

    def _spin(self) -> None:
        while not self._stop.is_set():
            self._executor.spin_once(timeout_sec=0.05)

    def wait_for(self, step: int, timeout_s: float) -> int:
        deadline = time.monotonic() + timeout_s
        while self.latest < step and time.monotonic() < deadline:
            time.sleep(0.001)
        return self.latest

    def close(self) -> None:
        import rclpy

        self._stop.set()
        self._thread.join(timeout=5.0)
        self._node.destroy_node()
        rclpy.try_shutdown(context=self._context)


class KillRecorderRunner(Runner):
    """The bringup's runner, with the recorder SIGKILLed once the plant has published ``kill_at_step``."""

    def __init__(self, *args, kill_at_step: int, **kwargs):
        super().__init__(*args, **kwargs)
        self.kill_at_step = kill_at_step
        self.step_at_kill = -1
        self.bag_bytes_at_kill = 0

    def _supervise(self, run_deadline):
        recorder = next(n for n in self.nodes if n.name == RECORDER)
        probe = StepProbe(int(os.environ["ROS_DOMAIN_ID"]))  # the run's private domain (set by run())
        try:
            reached = probe.wait_for(self.kill_at_step, timeout_s=120.0)
            assert reached >= self.kill_at_step, f"the plant only reached step {reached}"
            os.kill(recorder.proc.pid, signal.SIGKILL)
            self.step_at_kill = probe.latest
            recorder.proc.wait(timeout=10)
            self.bag_bytes_at_kill = sum(p.stat().st_size for p in self.bag_path.iterdir())
        finally:
            probe.close()
        return super()._supervise(run_deadline)


def per_step_topics(s) -> list[str]:
    recorded = [topics.MEASUREMENT, topics.PLANT_TRUTH, topics.CLOCK, topics.COMMAND]
    if s.loop != "scripted":
        recorded += [topics.ESTIMATE, topics.TRACKING]
    return recorded


@pytest.mark.parametrize("name, seed", [("openloop_excitation", 1), ("case1_feedforward_truth", 2)])
def test_recorder_killed_mid_run_is_recovered(tmp_path, name, seed):
    kill_at_step = random.Random(seed).randrange(3000, 6000)
    s = scenario(name, ts_s=TS_S, duration_s=120.0)
    runner = KillRecorderRunner(s, tmp_path / "run", echo=False, kill_at_step=kill_at_step)
    result = runner.run()

    # The bringup noticed the dead recorder and failed the run, naming it.
    assert result.exit_code != 0
    assert "process 'recorder'" in result.failure, result.failure
    assert "SIGKILL" in result.failure or "code -9" in result.failure, result.failure
    bag = result.bag_path
    # The supervisor ran the recovery itself and said so, with the number of messages recovered.
    assert any("recorder died (killed by SIGKILL); bag recovered:" in note for note in result.notes), result.notes
    assert "bag recovered:" in result.summary()
    recovery = recover_bag(bag)  # ... so there is nothing left to do, and the original MCAP is kept
    assert recovery.status == STATUS_COMPLETE, recovery.describe()
    print(f"\nkilled at plant step {runner.step_at_kill}: {result.notes[0]}")
    assert recovery.messages > 0 and recovery.truncated_path is not None and recovery.truncated_path.exists()
    assert f"bag recovered: {recovery.messages} messages" in result.notes[0]

    counts = assert_readable(bag)  # rosbags alone, every message decoded (per-step topics counted)
    per_step = {k: v for k, v in recovery.messages_by_topic.items() if k not in topics.EVENT_TOPICS}
    assert counts == per_step
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["custom_data"] == {"heli_sil.scenario": s.source_text}
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]} == dict(
        recovery.messages_by_topic
    )

    data = read_bag(bag)
    for topic in per_step_topics(s):
        assert topic in data, topic
        if topic == topics.CLOCK:
            clock = data[topic]["clock_s"]
            steps = np.rint(clock / TS_S).astype(int)
            assert np.allclose(clock, steps * TS_S, atol=1e-9)
        else:
            steps = data[topic]["step"].astype(int)
        k = int(steps[-1])
        assert list(steps) == list(range(k + 1)), f"{topic}: steps are not 0..{k}"
        lost_s = (runner.step_at_kill - k) * TS_S
        assert lost_s <= MAX_LOSS_S, f"{topic}: recovered up to step {k}, plant was at {runner.step_at_kill}"
        assert k >= 0.5 * kill_at_step
    # Stamps and log times stay as recorded.
    m = data[topics.MEASUREMENT]
    assert np.allclose(m["header.stamp_s"], m["step"] * TS_S, atol=1e-9)
    assert np.all(np.diff(m["log_time_ns"]) >= 0)

    # The command line agrees that there is nothing left to do.
    proc = subprocess.run(
        [sys.executable, "-m", "heli_bringup.bag_recover", str(bag)], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0 and proc.stdout.startswith("bag is complete, nothing to do"), proc.stdout + proc.stderr
