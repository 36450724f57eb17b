"""The `heli-sil` command: verbs with --help, and the topic tools (ros2cli stand-in) against a live graph."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys

import pytest

from graph_util import SCENARIO_DIR
from heli_sil.cli import GROUPS, VERBS

CLI = [sys.executable, "-m", "heli_sil"]


# Every verb of the command, and every verb of a group, from the dispatcher's own tables (a new verb is covered
# without editing this list); none needs a running graph to answer --help.
EVERY_VERB = [[verb] for verb in VERBS]
for group, (_, group_verbs) in GROUPS.items():
    EVERY_VERB += [[group]] + [[group, verb] for verb in group_verbs]


@pytest.mark.parametrize("verb", EVERY_VERB, ids=" ".join)
def test_every_verb_has_help(verb):
    proc = subprocess.run(CLI + verb + ["--help"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "usage:" in proc.stdout


def test_unknown_verb_is_one_clear_error():
    proc = subprocess.run(CLI + ["fly"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "unknown verb 'fly'" in proc.stderr


@pytest.mark.graph
def test_topic_list_echo_hz_on_a_running_graph(tmp_path):
    # The bringup leases a free ROS_DOMAIN_ID itself and prints it: the topic tools join that domain. (A lease
    # taken and released here first would leave the domain free for another run until the bringup took it.)
    run = subprocess.Popen(
        CLI
        + [
            "run",
            str(SCENARIO_DIR / "case1_feedforward_truth.yaml"),
            "--mode",
            "realtime",
            "--duration",
            "600",  # a bound only: the test stops the run with Ctrl-C once its tools are done
            "--set",
            "timeouts.watchdog_s=2.0",  # not this test's subject (tests/test_graph_rig.py)
            "--out",
            str(tmp_path / "run"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        domain = None
        for line in run.stdout:
            found = re.search(r"ROS_DOMAIN_ID=(\d+)", line)
            domain = int(found.group(1)) if found else domain
            if "graph connected" in line:
                break
        assert domain is not None, "the bringup did not say its ROS_DOMAIN_ID"
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        listed = subprocess.run(
            CLI + ["topic", "list", "-t", "--wait", "6"], capture_output=True, text=True, env=env, timeout=60
        )
        assert "/heli/measurement [heli_msgs/msg/Measurement]" in listed.stdout, listed.stdout + listed.stderr
        assert "/heli/estimate [heli_msgs/msg/Estimate]" in listed.stdout
        echo = subprocess.run(
            CLI + ["topic", "echo", "/heli/estimate", "--once", "--timeout", "20", "--wait", "10"],
            capture_output=True,
            text=True,
            env=env,
            timeout=60,
        )
        assert echo.returncode == 0, echo.stderr
        text = echo.stdout
        assert text.startswith("header:\n  stamp:\n    sec: ") and "\nestimator: 'truth'\n" in text, text
        assert "\nwarmed_up: true\n" in text and text.endswith("---\n")
        hz = subprocess.run(
            CLI
            + [
                "topic",
                "hz",
                "/heli/measurement",
                "-n",
                "120",
                "--report-every",
                "1000",
                "--timeout",
                "30",
                "--wait",
                "10",
            ],
            capture_output=True,
            text=True,
            env=env,
            timeout=60,
        )
        assert hz.returncode == 0, hz.stderr
        rate = float(hz.stdout.split("average rate: ")[-1].split()[0])
        assert 50.0 < rate < 200.0, hz.stdout  # real time at Ts = 10 ms: 100 Hz
        assert "window: 119" in hz.stdout
    finally:
        # Ctrl-C, the bringup's stop (it stops in about a second; SIGTERM would let the run go on to its end)
        run.send_signal(signal.SIGINT)
        try:
            run.wait(timeout=60)
        except subprocess.TimeoutExpired:
            run.kill()
            run.wait()
