"""A plant started by hand, the way a ROS user would (``python -m heli_plant.plant_node --ros-args -p
mode:=realtime``), with nothing but one reader of /heli/measurement (what ``ros2 topic echo`` is): it starts
and publishes every step, without waiting for readers of /heli/plant_truth or /clock."""

from __future__ import annotations

import os
import subprocess
import sys
import threading

import pytest

from heli_common import topics
from heli_common.domains import DomainLease

pytestmark = pytest.mark.graph
N_STEPS = 100
WAIT_S = 120.0


def test_a_plant_started_by_hand_publishes_to_a_lone_measurement_reader():
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from heli_common.ros import STEP_DATA_QOS
    from heli_msgs.msg import Measurement

    lease = DomainLease()
    context = Context()
    rclpy.init(context=context, domain_id=lease.domain_id)
    node = rclpy.create_node("echo_measurement", context=context)
    seen: list[int] = []
    done = threading.Event()

    def on_measurement(msg: Measurement) -> None:
        seen.append(msg.step)
        if msg.step == N_STEPS - 1:
            done.set()

    node.create_subscription(Measurement, topics.MEASUREMENT, on_measurement, STEP_DATA_QOS)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    env = dict(os.environ, ROS_DOMAIN_ID=str(lease.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    plant = subprocess.Popen(
        [sys.executable, "-m", "heli_plant.plant_node", "--ros-args", "-p", "mode:=realtime"]
        + ["-p", f"n_steps:={N_STEPS}"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        deadline = os.times().elapsed + WAIT_S
        while not done.is_set() and plant.poll() is None and os.times().elapsed < deadline:
            executor.spin_once(timeout_sec=0.1)
        out, _ = plant.communicate(timeout=WAIT_S)
    finally:
        if plant.poll() is None:
            plant.kill()
            plant.wait()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        lease.release()
    assert plant.returncode == 0, out
    assert f"finished: {N_STEPS} steps simulated" in out, out
    assert seen == list(range(N_STEPS)), (seen[:5], seen[-5:], out)
