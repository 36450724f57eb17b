"""The real-time settings (heli_common.realtime): the scenario field and ``--rt`` validated like other fields,
the one line a process writes about what it applied and what was refused and why (refusals forced in a child
process: an impossible priority, then no privilege and zero rlimits), and the garbage collector frozen and kept
to the safe points; the real-time bench's runs (the combinations of its options, alternated, and the command
each runs). Settings that change a process are applied in child processes only, never in pytest's."""

from __future__ import annotations

import gc
import json
import subprocess
import sys
import textwrap
import time

import pytest

from heli_bringup.run import overrides_from_args, parse_args
from heli_common.paramspec import ParameterValidationError
from heli_common.realtime import (
    LINE_PREFIX,
    RT_PROFILE,
    GcDelta,
    GcWatch,
    RealtimeConfig,
    realtime_config,
    realtime_from_argv,
)
from heli_sim.scenario import ScenarioError, load_scenario, parse_set
from heli_sim.shipped import shipped_scenario

SCENARIO = "case2_feedforward_cnn"


def _child(code: str) -> list[str]:
    """Run ``code`` in a fresh interpreter; its stdout lines."""
    done = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=60, check=False
    )
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout.splitlines()


def test_the_field_is_off_by_default_true_is_the_rt_profile_and_a_mapping_sets_fields():
    assert not load_scenario(shipped_scenario(SCENARIO)).realtime.enabled
    assert realtime_config(True) == RT_PROFILE and realtime_config(None) == realtime_config(False) == RealtimeConfig()
    assert RT_PROFILE.scheduler == "fifo" and RT_PROFILE.priority == 50 and RT_PROFILE.mlockall
    assert RT_PROFILE.gc_freeze and RT_PROFILE.gc_safe_points and RT_PROFILE.cpus == ()
    s = load_scenario(shipped_scenario(SCENARIO), {"realtime": {"scheduler": "rr", "priority": 10, "cpus": [1]}})
    assert s.realtime == RealtimeConfig("rr", 10, cpus=(1,))
    assert "SCHED_RR 10" in s.realtime.describe() and "CPUs [1]" in s.realtime.describe()


@pytest.mark.parametrize(
    "value, needle",
    [
        ({"priority": 0}, "'realtime.priority' = 0 is below its minimum 1"),
        ({"priority": 100}, "'realtime.priority' = 100 is above its maximum 99"),
        ({"scheduler": "deadline"}, "'realtime.scheduler' = 'deadline' is not one of"),
        ({"mlockall": "yes"}, "'realtime.mlockall' must be of type bool"),
        ({"cpus": [-1]}, "'realtime.cpus' must list CPU numbers"),
        ({"cpus": [0, 0]}, "'realtime.cpus' lists a CPU twice"),
        ({"cpus": 1}, "'realtime.cpus' must be of type list"),
        ({"threads": "some"}, "'realtime.threads' = 'some' is not one of"),
        ({"gc": True}, "unknown field(s) ['realtime.gc']"),
        ("fifo", "field 'realtime' must be true, false or a mapping"),
    ],
)
def test_a_bad_value_is_one_line_naming_the_field(value, needle):
    with pytest.raises(ParameterValidationError, match=None) as info:
        realtime_config(value)
    assert needle in str(info.value), info.value
    with pytest.raises(ScenarioError) as info2:  # the same through a scenario
        load_scenario(shipped_scenario(SCENARIO), {"realtime": value})
    assert needle in str(info2.value) and "\n" not in str(info2.value), info2.value


def test_rt_on_the_command_line_is_the_profile_and_set_adjusts_it():
    args = parse_args([SCENARIO, "--rt", "--set", "realtime.cpus=[1]", "--set", "realtime.priority=60"])
    s = load_scenario(shipped_scenario(SCENARIO), overrides_from_args(args) | parse_set(args.set))
    assert s.realtime == RealtimeConfig("fifo", 60, True, True, True, (1,))
    assert not load_scenario(shipped_scenario(SCENARIO), overrides_from_args(parse_args([SCENARIO]))).realtime.enabled


def test_the_process_argument_carries_every_setting():
    config = RealtimeConfig("fifo", 42, True, False, True, (0, 1), "all", safe_point_node="controller")
    back = realtime_from_argv(["--executor=events", config.to_argument(), "--ros-args"])
    assert back == config and back.safe_point_node == "controller" and back.threads == "all"
    assert realtime_from_argv(["--ros-args"]) == RealtimeConfig()


def test_each_refusal_is_said_in_one_line_with_its_reason():
    """An impossible priority (EINVAL, as root too), then a process without privileges and with zero rlimits:
    the scheduler, the memory lock and a CPU that is not there are refused, each with why; the gc freeze, which
    needs nothing, is applied. Nothing raises."""
    lines = _child(
        """
        import os, resource
        from heli_common.realtime import RealtimeConfig, apply_realtime
        print(apply_realtime(RealtimeConfig("fifo", 100), "impossible").line("impossible"))
        resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
        resource.setrlimit(resource.RLIMIT_MEMLOCK, (0, 0))
        if os.geteuid() == 0:  # root holds CAP_SYS_NICE and CAP_IPC_LOCK, which pass the rlimits by: drop them
            os.setgid(65534)
            os.setuid(65534)
        config = RealtimeConfig("fifo", 50, mlockall=True, gc_freeze=True, cpus=(1023,))
        print(apply_realtime(config, "plant").line("plant"))
        print(os.sched_getscheduler(0) == os.SCHED_OTHER)
        """
    )
    impossible, refused, still_other = lines
    assert impossible.startswith(f"{LINE_PREFIX} (impossible): applied nothing | refused SCHED_FIFO 100: EINVAL")
    assert "(priority 100 outside 1..99)" in impossible
    applied, _, why = refused.partition(" | refused ")
    assert applied.startswith(f"{LINE_PREFIX} (plant): applied ") and "gc frozen (" in applied, refused
    assert "SCHED_FIFO 50: EPERM (no CAP_SYS_NICE, RLIMIT_RTPRIO 0)" in why, refused
    assert "mlockall: E" in why and "no CAP_IPC_LOCK, RLIMIT_MEMLOCK 0 bytes" in why, refused
    assert "CPUs [1023]: " in why and "not on this machine" in why, refused
    assert still_other == "True"


def test_what_is_allowed_is_applied_and_said():
    """Affinity to a CPU this process may use and the gc settings (no privilege needed)."""
    (line, state) = _child(
        """
        import gc, json, os
        from heli_common.realtime import RealtimeConfig, apply_realtime
        cpu = min(os.sched_getaffinity(0))
        config = RealtimeConfig(gc_freeze=True, gc_safe_points=True, cpus=(cpu,))
        print(apply_realtime(config, "estimator").line("estimator"))
        print(json.dumps([gc.get_freeze_count(), gc.isenabled(), sorted(os.sched_getaffinity(0)) == [cpu]]))
        """
    )
    assert line.endswith("| refused nothing") and "CPUs [" in line and "automatic gc off" in line, line
    frozen, enabled, pinned = json.loads(state)
    assert frozen > 1000 and enabled is False and pinned is True


def test_safe_points_make_the_collection_the_automatic_collector_would_have_made():
    """gc off: garbage waits; a safe point collects the due generation; another node's safe point waits for the
    owner's unless far past due."""
    (state,) = _child(
        """
        import gc, json
        from heli_common.realtime import SAFE_POINTS, FORCE_FACTOR, gc_safe_point

        class Cycle:
            def __init__(self):
                self.me = self

        gc.set_threshold(100, 10, 10)
        SAFE_POINTS.start("controller")
        for _ in range(150):
            Cycle()
        before = gc.get_count()[0]
        gc_safe_point("plant")  # not the owner: nothing yet
        after_other = gc.get_count()[0]
        gc_safe_point("controller")
        after_owner = gc.get_count()[0]
        for _ in range(FORCE_FACTOR * 100 + 10):
            Cycle()
        gc_safe_point("plant")  # far past due: collected anyway
        state = [before, after_other, after_owner, gc.get_count()[0], SAFE_POINTS.collections, gc.isenabled()]
        print(json.dumps(state))
        """
    )
    before, after_other, after_owner, after_forced, collections, enabled = json.loads(state)
    assert before > 100 and after_other == before and after_owner < 10 and after_forced < 10
    assert collections == 2 and enabled is False


def test_collections_are_timed_and_the_freeze_collection_is_not_a_step_s():
    watch = GcWatch()
    watch.install()
    try:
        delta = GcDelta(watch)
        gc.collect()
        pause, count = delta.take()
        assert count == 1 and pause > 0.0
        with watch.ignored():
            gc.collect()
        assert delta.take() == (0.0, 0)
        first = GcDelta(watch)  # a node's first step: only what came after it began
        gc.collect()
        began = time.monotonic()
        gc.collect()
        pause, count = first.take(first_since_s=began)
        assert count == 1 and 0.0 < pause
        gc.collect()
        assert first.take(first_since_s=time.monotonic())[1] == 1  # from the second step on: every collection
        none = GcDelta(watch)
        gc.collect()
        pause, count = none.take(first_since_s=time.monotonic())  # none ended after the step began
        assert (pause, count) == (0.0, 0) and type(pause) is float  # NodeTiming.gc_s takes a float only
    finally:
        gc.callbacks.remove(watch._on_gc)


# ---------------------------------------------------------------------------- the real-time bench's runs
def test_the_bench_alternates_every_combination_of_its_options():
    from heli_bringup.bench_realtime import SETTINGS, cases

    got = cases(2, ("separate", "composed"), (0.01, 0.002), load="both", rt="both")
    assert len(got) == 2 * 2 * 2 * 2 * 2 and len({c.slug for c in got}) == len(got)  # one directory each
    assert [c.settings for c in got[:4]] == ["no --rt", "--rt"] * 2  # the pair compared runs side by side
    assert [c.loaded for c in got[:4]] == [False, False, True, True]
    assert [c.repeat for c in got] == [0] * 16 + [1] * 16  # repeat outermost: no case runs twice in a row
    assert {c.settings for c in cases(1, rt="all")} == set(SETTINGS) >= {"no --rt", "--rt", "--rt, all threads"}
    assert all(SETTINGS[c.settings] for c in cases(1, rt="threads"))  # both with --rt
    assert [(c.layout, c.loaded, c.settings) for c in cases(1, ("composed",), load="on", rt="on")] == [
        ("composed", True, "--rt")
    ]


def test_the_bench_runs_heli_sil_run_with_the_case_s_options(tmp_path):
    from heli_bringup.bench_realtime import Case, command

    load = tmp_path / "cpu_load.py"
    idle = command(Case("composed", 0.01, "--rt", False), 60.0, tmp_path / "run", load)
    assert idle[1:4] == ["-m", "heli_bringup.run", SCENARIO] and "--rt" in idle and "truth" not in idle
    flags = dict(zip(idle[4::2], idle[5::2], strict=False))
    assert flags["--mode"] == "realtime" and flags["--layout"] == "composed" and flags["--duration"] == "60.0"
    loaded = command(Case("separate", 0.002, "no --rt", True), 60.0, tmp_path / "run", load)
    assert loaded[1:4] == [str(load), "--limit-s", "240.0"] and loaded[4] == "--"  # bounded beyond the run
    assert "--rt" not in loaded and loaded[loaded.index("--estimator") + 1] == "truth"  # no CNN at Ts = 2 ms
    assert loaded[loaded.index("--ts") + 1] == "0.002"


@pytest.mark.parametrize("argv", [["--runs", "0"], ["--ts", "0"], ["--layout", "both", "--load", "sometimes"]])
def test_the_bench_refuses_a_bad_option_in_one_line(argv, capsys):
    from heli_bringup.bench_realtime import main

    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) >= 1 and "error:" in err[-1], err
