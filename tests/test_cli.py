"""The `heli-sil` command line without a graph: `--set KEY=VALUE` on `run`, `replay` and `sweep run` (validated
like a file's fields; a bad key or value is one line, exit 3), `run --print-scenario`, usage lines that name
the command as typed, and shell completion (argcomplete) of verbs and options."""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from heli_bringup import replay as replay_cli
from heli_sim.scenario import ScenarioError, load_scenario, parse_set
from heli_sweep.spec import expand, load_sweep, with_base_overrides

ROOT = Path(__file__).resolve().parents[1]
CASE2 = ROOT / "bringup" / "scenarios" / "case2_feedforward_cnn.yaml"
SWEEP = ROOT / "sweeps" / "paper_robustness.yaml"
CLI = [sys.executable, "-m", "heli_sil"]


def heli_sil(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """`heli-sil ARGS`: in this process (``heli_sil.cli.main(argv)``: the same dispatch, without the process
    start, ~1.5 CPU s each), or as a process when ``env`` is given. The process path (exit code, streams,
    prompt exit) is tested by test_a_run_from_the_command_line_exits_when_its_main_returns and the others
    below that start ``python -m heli_sil``."""
    if env is not None:
        return subprocess.run(CLI + list(args), capture_output=True, text=True, timeout=120, env=env)
    from heli_sil.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as stop:  # argparse's usage errors
            code = stop.code if isinstance(stop.code, int) else 1
    return subprocess.CompletedProcess(CLI + list(args), code, out.getvalue(), err.getvalue())


def one_error_line(proc: subprocess.CompletedProcess) -> str:
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 3 and len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    return lines[0]


def test_set_values_are_yaml_and_keys_dotted():
    assert parse_set(["plant.disturbance_case=3", "ts_s=1e-3", "estimator=", "x.y=true", "s=[mlp, kalman]"]) == {
        "plant.disturbance_case": 3,
        "ts_s": 0.001,
        "estimator": None,
        "x.y": True,
        "s": ["mlp", "kalman"],
    }
    assert parse_set(["a=1", "a=2"]) == {"a": 2}
    for bad in ("plant", "=3", "plant..x=1", "1x=2", "a=[1"):
        with pytest.raises(ScenarioError, match="--set"):
            parse_set([bad])


def test_run_set_reaches_the_scenario_and_print_scenario_shows_it():
    proc = heli_sil(
        "run", str(CASE2), "--duration", "5", "--set", "plant.disturbance_case=3", "--set", "sensors.preset=realistic",
        "--print-scenario",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    printed = yaml.safe_load(proc.stdout)
    assert printed["plant"]["disturbance_case"] == 3 and printed["sensors"]["preset"] == "realistic"
    assert printed["duration_s"] == 5.0 and printed["name"] == "case2_feedforward_cnn"
    # what was printed is a scenario: it loads to the same typed run
    again = load_scenario(CASE2, parse_set(["plant.disturbance_case=3", "sensors.preset=realistic", "duration_s=5"]))
    assert again.plant_node["disturbance_case"] == 3 and again.n_steps == 500
    assert again.config.plant.config.sensors.preset == "realistic"


def test_set_into_an_estimator_written_by_name_keeps_the_name():
    """case2_feedforward_cnn says `estimator: cnn`; a dotted option under it keeps the estimator."""
    s = load_scenario(CASE2, parse_set(["estimator.options.backend=torch"]))
    assert s.estimator is not None and s.estimator.name == "cnn" and s.estimator.options["backend"] == "torch"


@pytest.mark.parametrize(
    "pair, needle",
    [
        ("plant.disturbance_cas=3", "unknown field 'plant.disturbance_cas'"),
        ("plant.disturbance_case=4", "field 'plant.disturbance_case' = 4 is above its maximum 3"),
        ("plant.theta0_rad=abc", "field 'plant.theta0_rad'"),
        ("plant", "--set 'plant': expected KEY=VALUE"),
    ],
)
def test_run_bad_set_is_one_line_exit_3(tmp_path, pair, needle):
    line = one_error_line(heli_sil("run", str(CASE2), "--set", pair, "--out", str(tmp_path / "o")))
    assert needle in line, line
    if "expected" not in needle:
        assert f"scenario {CASE2} with the command-line options:" in line
    assert not (tmp_path / "o").exists()


def test_a_mistake_of_the_file_is_still_the_file_s(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(CASE2.read_text(encoding="utf-8") + "plant_x: 1\n", encoding="utf-8")
    line = one_error_line(heli_sil("run", str(bad), "--set", "plant.disturbance_case=3"))
    assert line.startswith(f"error: scenario {bad}: unknown field(s) ['plant_x']"), line


def test_replay_set_reaches_the_plan(tmp_path, monkeypatch, capsys):
    seen = {}

    def fake_plan(source_bag, estimators, bag_path, ts_s, **kwargs):
        seen.update(estimators=estimators, **kwargs)
        raise ScenarioError("stop here")

    monkeypatch.setattr(replay_cli, "replay_plan", fake_plan)
    monkeypatch.setattr(replay_cli, "source_ts_s", lambda bag: 0.01)
    argv = ["bag", "--estimator", "cnn", "--shadow", "kalman", "--out", str(tmp_path / "o")]
    sets = ["--set", "estimator.options.backend=torch", "--set", "layout=composed", "--set", "timeouts.startup_s=9"]
    assert replay_cli.main(argv + sets) == 3
    assert "stop here" in capsys.readouterr().err
    assert [e.name for e in seen["estimators"]] == ["cnn", "kalman"]
    assert seen["estimators"][0].options["backend"] == "torch"
    assert seen["layout"] == "composed" and seen["timeouts"]["startup_s"] == 9.0


@pytest.mark.parametrize(
    "pair, needle",
    [
        ("plant.disturbance_case=3", "unknown field(s) ['plant']; a replay has"),
        ("layout=sideways", "field 'layout' = 'sideways' is not one of"),
        ("estimator.options.backend=nope", "'backend' = 'nope'"),
        ("timeouts.startup_s=-1", "timeouts.startup_s"),
    ],
)
def test_replay_bad_set_is_one_line_exit_3(tmp_path, pair, needle):
    proc = heli_sil("replay", str(tmp_path / "bag"), "--estimator", "cnn", "--out", str(tmp_path / "o"), "--set", pair)
    line = one_error_line(proc)
    assert needle in line, line


def test_sweep_set_changes_the_base_under_the_axes():
    spec = with_base_overrides(load_sweep(SWEEP), parse_set(["plant.theta0_rad=0.9", "plant.disturbance_case=1"]))
    points = expand(spec)
    assert {p.scenario["plant"]["theta0_rad"] for p in points} == {0.9}
    # the sweep's own axis keeps its values: --set is on the base
    assert {p.scenario["plant"]["disturbance_case"] for p in points} == {2, 3}
    assert all(p.parsed is not None and p.parsed.plant_node["theta0_rad"] == 0.9 for p in points[:3])
    proc = heli_sil("sweep", "run", str(SWEEP), "--dry-run", "--set", "plant.theta0_rad=0.9")
    assert proc.returncode == 0 and "2800 runs" in proc.stdout, proc.stderr


@pytest.mark.parametrize(
    "pair, needle",
    [
        ("plant.nope=1", "unknown field 'plant.nope'"),
        ("plant.theta0_rad=abc", "field 'plant.theta0_rad' must be of type float"),
        ("x", "--set 'x': expected KEY=VALUE"),
    ],
)
def test_sweep_bad_set_is_one_line_exit_3(pair, needle):
    line = one_error_line(heli_sil("sweep", "run", str(SWEEP), "--dry-run", "--set", pair))
    assert needle in line, line
    if "expected" not in needle:
        assert line.startswith(f"error: sweep {SWEEP} with --set: base scenario:"), line


@pytest.mark.parametrize(
    "argv, prog",
    [
        (["run"], "heli-sil run"),
        (["replay"], "heli-sil replay"),
        (["sweep", "run"], "heli-sil sweep run"),
        (["bag", "info"], "heli-sil bag info"),
        (["report"], "heli-sil report"),
    ],
)
def test_usage_and_errors_name_the_command_as_typed(argv, prog):
    proc = heli_sil(*argv, "--no-such-option")
    assert proc.returncode == 2
    assert proc.stderr.startswith(f"usage: {prog} "), proc.stderr
    assert f"\n{prog}: error: " in proc.stderr, proc.stderr


def test_a_module_names_itself_when_run_as_one():
    proc = subprocess.run([sys.executable, "-m", "heli_bringup.run"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.startswith("usage: python -m heli_bringup.run "), proc.stderr


def completions(line: str, tmp_path: Path) -> list[str]:
    """What the shell's completion would offer for ``line`` (argcomplete's protocol, output to a file)."""
    out = tmp_path / "completions"
    env = dict(
        os.environ,
        COMP_LINE=line,
        COMP_POINT=str(len(line)),
        _ARGCOMPLETE="1",
        _ARGCOMPLETE_IFS="\n",
        _ARGCOMPLETE_STDOUT_FILENAME=str(out),
    )
    entry = "import sys; sys.argv[0] = 'heli-sil'; from heli_sil.cli import main; sys.exit(main())"
    proc = subprocess.run([sys.executable, "-c", entry], capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    return sorted(out.read_text().split()) if out.exists() else []


def test_completion_of_verbs_and_options(tmp_path):
    assert {"run", "replay", "report", "sweep", "bag", "topic"} <= set(completions("heli-sil ", tmp_path))
    assert completions("heli-sil re", tmp_path) == ["replay", "report"]
    assert completions("heli-sil bag ", tmp_path) == ["--help", "-h", "info", "recover"]
    assert completions("heli-sil run --la", tmp_path) == ["--layout"]
    assert completions("heli-sil run x.yaml --layout ", tmp_path) == ["composed", "separate"]
    assert "--print-scenario" in completions("heli-sil run x.yaml --", tmp_path)
    assert completions("heli-sil sweep run --ba", tmp_path) == ["--backend", "--batch-size"]


@pytest.mark.slow  # each loads its verb's module (train: torch)
@pytest.mark.parametrize(
    "verb", ["replay", "report", "train", "data", "bench", "topic", "sweep report", "bag info", "bag recover"]
)
def test_every_verb_completes_its_options_and_runs_nothing(tmp_path, verb):
    assert "--help" in completions(f"heli-sil {verb} --", tmp_path)


def test_a_sweep_or_base_that_is_not_utf8_is_one_line(tmp_path):
    sweep = tmp_path / "s.yaml"
    sweep.write_bytes("name: café\n".encode("latin-1"))
    assert "not UTF-8" in one_error_line(heli_sil("sweep", "run", str(sweep), "--dry-run"))
    base = tmp_path / "base.yaml"
    base.write_bytes("name: café\n".encode("latin-1"))
    sweep.write_text(f"name: s\nbase: {base}\n", encoding="utf-8")
    line = one_error_line(heli_sil("sweep", "run", str(sweep), "--dry-run"))
    assert "field 'base'" in line and "not UTF-8" in line, line


# `heli-sil run` / `replay` from the command line end the process when their main returns (no interpreter
# finalisation: 0.5-1.2 s after a run's summary, docs/decisions.md#start-up); every other verb, and main()
# called as a function, return normally. An atexit handler tells which happened.
_EXIT_PROBE = """
import atexit, sys
atexit.register(lambda: print("FINALISED", flush=True))
from heli_sil.cli import main
sys.argv = ["heli-sil", *sys.argv[1:]]
sys.exit(main(None if sys.argv[1] != "as-function" else sys.argv[2:]))
"""


@pytest.mark.parametrize(
    ("argv", "finalised"),
    [
        (["run", str(CASE2), "--print-scenario"], False),
        (["run", str(CASE2), "--set", "no_such_key=1"], False),  # exit 3, the error line flushed first
        (["as-function", "run", str(CASE2), "--print-scenario"], True),
        (["sweep", "run", "--help"], True),
    ],
    ids=["run", "run-error", "main-as-a-function", "other-verb"],
)
def test_a_run_from_the_command_line_exits_when_its_main_returns(argv, finalised):
    proc = subprocess.run(
        [sys.executable, "-c", _EXIT_PROBE, *argv], capture_output=True, text=True, timeout=120, cwd=ROOT
    )
    assert proc.stdout.strip().endswith("FINALISED") == finalised, proc.stdout[-300:] + proc.stderr
    if argv[-1] == "--print-scenario":
        assert proc.returncode == 0 and "duration_s:" in proc.stdout, proc.stderr
    if "no_such_key=1" in argv:
        assert proc.returncode == 3 and "no_such_key" in proc.stderr, proc.stderr


def test_exit_command_flushes_what_was_written():
    code = (
        "import sys; from heli_common.command_line import exit_command; "
        "print('out', end=''); sys.stderr.write('err'); exit_command(5)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert (proc.returncode, proc.stdout, proc.stderr) == (5, "out", "err")
