"""heli_analysis.compare (and the comparison sweep: sweeps/compare.yaml, bringup/compare.py) on synthetic run
records with known answers: the cells, the statements, the actuator-lag verdicts, failed cells, the report
files. No ROS graph."""

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import StoragePlugin, Writer

from heli_analysis import compare as cmp
from heli_common import topics
from heli_common.bags import heli_typestore
from heli_common.record import RunRecord, Table
from heli_common.timing import NS_PER_S

TS_S = 0.1
N_STEPS = 600  # 60 s: the 45 s window holds 150 samples
WINDOW_S = 45.0
WARMUP_S = 1.0
ROOT = Path(__file__).resolve().parents[1]


def _t(n=N_STEPS):
    return np.arange(n) * TS_S


def _truth(n=N_STEPS):
    t = _t(n)
    return {
        "theta_dot_rad_s": np.sin(t),
        "psi_dot_rad_s": 0.5 * np.cos(t),
        "friction_theta_nm": 0.8 * np.sin(t),
        "friction_psi_nm": 0.1 * np.cos(t),
    }


def _estimate(name, err_theta, err_psi, err_beta=0.0, n=N_STEPS, early_rad_s=5.0):
    """Truth plus constant errors, and a big one on θ̇ before the warm-up (which must hide it)."""
    t, tr = _t(n), _truth(n)
    early = np.where(t < WARMUP_S, early_rad_s, 0.0)
    return Table(
        {
            "step": np.arange(n),
            "t_s": t,
            "theta_dot_rad_s": tr["theta_dot_rad_s"] + err_theta + early,
            "psi_dot_rad_s": tr["psi_dot_rad_s"] + err_psi,
            "beta_theta_nm": tr["friction_theta_nm"] + err_beta,
            "beta_psi_nm": tr["friction_psi_nm"] - err_beta,
            "estimator": np.array([name] * n, dtype=object),
            "warmed_up": np.ones(n, dtype=bool),
        }
    )


def _scenario(name, case, condition, scheme, estimator=None, shadows=(), n=N_STEPS):
    s = {
        "name": name,
        "duration_s": n * TS_S,
        "ts_s": TS_S,
        "plant": {"disturbance_case": case},
        "loop": "controller",
        "controller": {"name": scheme},
    }
    s |= cmp.CONDITIONS[condition].overrides() if condition != "noise_free" else {}
    if estimator is not None:
        s["estimator"] = {"name": estimator, "options": {}}
    s["shadow_estimators"] = [{"name": n_, "options": {}} for n_ in shadows]
    return s


def record(
    name,
    case,
    condition,
    scheme="feedforward_estimates",
    estimator="truth",
    e=(0.1, 0.2),
    e_early=1.0,
    shadows=None,
    n=N_STEPS,
    steps=None,
):
    """A closed-loop record: tracking error e_early before the window, then the constants e (θ, ψ); plant truth;
    the loop estimate (exact for the oracle) and shadows {name: Table}."""
    steps_ = np.arange(n) if steps is None else np.asarray(steps)
    t = steps_ * TS_S
    before = t < WINDOW_S
    e_th = np.where(before, e_early, e[0])
    e_ps = np.where(before, -e_early, -e[1])
    zeros = np.zeros(steps_.size)
    base = {"step": steps_, "t_s": t}
    truth_cols = {k: v[: steps_.size] for k, v in _truth(n).items()}
    meas = Table(
        base
        | {
            "theta_rad": e_th,
            "psi_rad": e_ps,
            "u_theta_pwm": zeros,
            "u_psi_pwm": zeros,
            "tau_theta_nominal_nm": zeros,
            "tau_psi_nominal_nm": zeros,
        }
    )
    truth = Table(
        base
        | {
            "theta_rad": e_th,
            "psi_rad": e_ps,
            **truth_cols,
            "phi_rad": zeros,
            "tau_theta_nm": zeros,
            "tau_psi_nm": zeros,
        }
    )
    command = Table(
        base
        | {
            "u_theta_pwm": zeros,
            "u_psi_pwm": zeros,
            "v_theta_rad_s2": zeros,
            "v_psi_rad_s2": zeros,
            "u_theta_unsat_pwm": zeros,
            "u_psi_unsat_pwm": zeros,
            "source": np.array([scheme] * steps_.size, dtype=object),
        }
    )
    tracking = Table(
        base
        | {
            "theta_ref_rad": zeros,
            "theta_ref_dot_rad_s": zeros,
            "theta_ref_ddot_rad_s2": zeros,
            "psi_ref_rad": zeros,
            "psi_ref_dot_rad_s": zeros,
            "psi_ref_ddot_rad_s2": zeros,
            "e_theta_rad": e_th,
            "e_psi_rad": e_ps,
        }
    )
    estimate = None
    if scheme == "feedforward_estimates":
        err = 0.0 if estimator == "truth" else 0.3
        full = _estimate(estimator, err, err, n=n, early_rad_s=0.0 if estimator == "truth" else 5.0)
        estimate = Table({k: v[: steps_.size] for k, v in full.items()})
    shadows = dict(shadows or {})
    scen = _scenario(
        name, case, condition, scheme, estimator if scheme == "feedforward_estimates" else None, list(shadows), n
    )
    return RunRecord(meas, truth, estimate, command, tracking, shadows, scen)


def entries_for(case=2, conditions=("noise_free",), cnn_e=(0.1, 0.2), ir_e=(0.3, 0.4), kalman_e=(0.05, 0.5)):
    """One complete comparison: shadow run (truth in the loop; kalman, cnn, backward_difference in shadow), the IR
    scheme and a loop run per estimator, per condition."""
    out = []
    for cond in conditions:
        shadows = {
            "kalman": _estimate("kalman", 0.01, 0.02, 0.03),
            "cnn": _estimate("cnn", 0.02, 0.01, 0.0),
            "backward_difference": _estimate("backward_difference", 0.1, 0.1, 0.1),
        }
        out.append(
            cmp.entry_from_record(
                f"c{case}_{cond}_shadows",
                record(f"c{case}_{cond}_shadows", case, cond, shadows=shadows, e=(0.01, 0.01)),
            )
        )
        out.append(
            cmp.entry_from_record(
                f"c{case}_{cond}_ir", record(f"c{case}_{cond}_ir", case, cond, "integral_reconstructor", e=ir_e)
            )
        )
        for est, e in (("cnn", cnn_e), ("kalman", kalman_e), ("backward_difference", (0.2, 0.2))):
            out.append(
                cmp.entry_from_record(
                    f"c{case}_{cond}_loop_{est}", record(f"c{case}_{cond}_loop_{est}", case, cond, estimator=est, e=e)
                )
            )
    return out


PLAN = {"cases": [2], "conditions": ["noise_free"], "estimators": ["truth", "cnn", "backward_difference", "kalman"]}
OPTIONS = cmp.CompareOptions(warmup_s=WARMUP_S, window_start_s=WINDOW_S)


# ---------------------------------------------------------------- conditions


def test_conditions_from_presets():
    assert cmp.condition_of({}) == "noise_free"
    for name, c in cmp.CONDITIONS.items():
        assert cmp.condition_of(c.overrides()) == name
    assert cmp.condition_of({"sensors": {"preset": "noisy"}}) == "sensors=noisy,actuators=ideal"
    custom = {"sensors": {"preset": "realistic", "delay_steps": 2}}
    assert cmp.condition_of(custom) == "sensors=custom,actuators=ideal"
    assert cmp.lag_pairs(list(cmp.CONDITIONS)) == [("realistic_sensors", "realistic_sensors_actuators")]
    assert cmp.lag_pairs(["noise_free", "realistic_sensors_actuators"]) == []


# ---------------------------------------------------------------- cells with known answers


def test_velocity_and_loop_cells_known_answers():
    res = cmp.compute_compare(entries_for(), OPTIONS, PLAN)
    assert not res.failures
    k = res.velocity[(2, "noise_free", "kalman")]
    assert k.run == "c2_noise_free_shadows" and not k.own_loop  # from the shadow run, not kalman's own loop run
    assert k.rmse("theta") == pytest.approx(0.01) and k.rmse("psi") == pytest.approx(0.02)
    assert k.max_abs("theta") == pytest.approx(0.01)  # the 5 rad/s before the 1 s warm-up is not counted
    assert k.friction_rmse("theta") == pytest.approx(0.03) and k.friction_rmse("psi") == pytest.approx(0.03)
    truth = res.velocity[(2, "noise_free", "truth")]
    assert truth.rmse("theta") == 0.0 and truth.rmse("psi") == 0.0
    # closed loop: e constant from 45 s → IAE = |e|·15 s, MSE = e²; the 1.0 before the window does not count
    cnn = res.loop[(2, "noise_free", "cnn")]
    assert cnn.run == "c2_noise_free_loop_cnn"
    assert cnn.iae("theta") == pytest.approx(0.1 * 15.0) and cnn.iae("psi") == pytest.approx(0.2 * 15.0)
    assert cnn.mse("theta") == pytest.approx(0.01) and cnn.mse("psi") == pytest.approx(0.04)
    assert cnn.max_abs_error_rad["psi"] == pytest.approx(0.2)
    ir = res.loop[(2, "noise_free", cmp.IR_SCHEME)]
    assert ir.iae("psi") == pytest.approx(0.4 * 15.0)
    assert res.loop[(2, "noise_free", "truth")].run == "c2_noise_free_shadows"  # the oracle's loop = shadow run


def test_velocity_falls_back_to_own_loop_run_marked():
    entries = [e for e in entries_for() if not e.name.endswith("_shadows")]
    res = cmp.compute_compare(entries, OPTIONS, PLAN)
    k = res.velocity[(2, "noise_free", "kalman")]
    assert k.own_loop and k.run == "c2_noise_free_loop_kalman" and k.rmse("psi") == pytest.approx(0.3)
    assert "0.3 †" in cmp.condition_table(res, "noise_free")
    assert res.failure("velocity", 2, "noise_free", "truth") == "not run"


def test_statements_flip_with_the_numbers():
    beats = cmp.cnn_vs_reconstructor(cmp.compute_compare(entries_for(), OPTIONS, PLAN), 2, "noise_free")
    assert beats.verdict == cmp.VERDICT_BEATS
    # CNN worse on yaw only (0.5 > 0.4): does not beat, 2 of 4 (IAE ψ and MSE ψ)
    res = cmp.compute_compare(entries_for(cnn_e=(0.1, 0.5)), OPTIONS, PLAN)
    s = cmp.cnn_vs_reconstructor(res, 2, "noise_free")
    assert s.verdict == cmp.VERDICT_NOT_BEATS and "2 of 4" in s.text
    # a tie is not "lower"
    tie = cmp.cnn_vs_reconstructor(cmp.compute_compare(entries_for(cnn_e=(0.3, 0.2)), OPTIONS, PLAN), 2, "noise_free")
    assert tie.verdict == cmp.VERDICT_NOT_BEATS
    no_cnn = [e for e in entries_for() if not e.name.endswith("loop_cnn")]
    s = cmp.cnn_vs_reconstructor(cmp.compute_compare(no_cnn, OPTIONS, PLAN), 2, "noise_free")
    assert s.verdict == cmp.NOT_MEASURED and "CNN scheme: not run" in s.text


def test_best_estimators_leave_out_the_oracle():
    res = cmp.compute_compare(entries_for(), OPTIONS, PLAN)
    assert cmp.best_velocity(res, 2, "noise_free", "theta") == ("kalman", pytest.approx(0.01))
    assert cmp.best_velocity(res, 2, "noise_free", "psi") == ("cnn", pytest.approx(0.01))
    # loop IAE θ: kalman 0.05·15 is lowest; the oracle (0.01) is not ranked; ψ: cnn 0.2 < backward_difference
    assert cmp.best_loop(res, 2, "noise_free", "theta") == ("kalman", pytest.approx(0.75))
    assert cmp.best_loop(res, 2, "noise_free", "psi") == ("cnn", pytest.approx(3.0))
    md = cmp.render_markdown(res)
    assert "θ̇ kalman (0.01 rad/s), ψ̇ cnn (0.01 rad/s)" in md


# ---------------------------------------------------------------- failures


def test_failed_runs_excluded_estimators_and_incomplete_bags_are_failed_cells():
    entries = [e for e in entries_for() if not e.name.endswith(("loop_cnn", "_ir"))]
    msg = "estimator 'cnn' cannot start (sensors 'realistic', Ts 0.01 s): FileNotFoundError: cnn_theta.pt"
    entries.append(
        cmp.RunEntry(
            "c2_noise_free_loop_cnn",
            status={
                "case": 2,
                "condition": "noise_free",
                "status": "failed",
                "message": msg,
                "cells": {"velocity": [], "loop": "cnn"},
            },
            problem=msg,
        )
    )
    shadow = next(e for e in entries if e.name.endswith("_shadows"))
    shadow.status = {"excluded": {"dnn": "estimator 'dnn' cannot start: no checkpoint"}}
    # an incomplete bag: 300 of its 600 steps
    short = record("c2_noise_free_ir", 2, "noise_free", "integral_reconstructor", steps=np.arange(300))
    entries.append(cmp.entry_from_record("c2_noise_free_ir", short))
    plan = PLAN | {"estimators": [*PLAN["estimators"], "dnn"]}
    res = cmp.compute_compare(entries, OPTIONS, plan)
    assert res.failure("loop", 2, "noise_free", "cnn") == msg
    assert res.failures[("loop", 2, "noise_free", "cnn")].run == "c2_noise_free_loop_cnn"
    assert res.failure("velocity", 2, "noise_free", "dnn") == "estimator 'dnn' cannot start: no checkpoint"
    assert res.failure("loop", 2, "noise_free", "dnn") == "not run"
    assert "incomplete bag: 300 of 600 steps" in res.failure("loop", 2, "noise_free", cmp.IR_SCHEME)
    assert (2, "noise_free", cmp.IR_SCHEME) not in res.loop  # partial numbers are not reported
    assert res.failure("velocity", 2, "noise_free", "cnn") is None  # the shadow run measured it
    table = cmp.condition_table(res, "noise_free")
    cnn_row = next(line for line in table.splitlines() if "**cnn**" in line)
    assert cnn_row.count("failed") == 4 and "0.02" in cnn_row  # velocity from the shadow run, loop failed
    dnn_row = next(line for line in table.splitlines() if "| dnn |" in line)
    assert dnn_row.count("failed") == 6 and dnn_row.count(cmp.MISSING) == 4
    md = cmp.render_markdown(res)
    assert "FileNotFoundError: cnn_theta.pt" in md and "no checkpoint" in md
    assert cmp.cnn_vs_reconstructor(res, 2, "noise_free").verdict == cmp.NOT_MEASURED


# ---------------------------------------------------------------- the actuator lag


@pytest.mark.parametrize(
    ("lagged", "verdict"),
    [
        ((0.11, 0.21), cmp.LAG_SURVIVES),  # ×1.1, ×1.05
        ((0.1, 0.5), cmp.LAG_DEGRADES),  # ×2.5 on ψ
        ((1.5, 0.2), cmp.LAG_BREAKS),  # ×15 on θ
    ],
)
def test_lag_verdicts(lagged, verdict):
    entries = entries_for(conditions=("realistic_sensors",))
    entries.append(
        cmp.entry_from_record("lag_cnn", record("lag_cnn", 2, "realistic_sensors_actuators", estimator="cnn", e=lagged))
    )
    plan = PLAN | {"conditions": ["realistic_sensors", "realistic_sensors_actuators"]}
    res = cmp.compute_compare(entries, OPTIONS, plan)
    rows = {r.name: r for r in cmp.lag_rows(res, "realistic_sensors", "realistic_sensors_actuators")}
    assert rows["cnn"].verdict == verdict
    assert rows["cnn"].ratio["theta"] == pytest.approx(lagged[0] / 0.1)
    assert rows["kalman"].verdict == cmp.NOT_MEASURED  # no run with the lag
    md = cmp.render_markdown(res)
    assert f"The CNN scheme: case 2 **{verdict}**" in md


@pytest.mark.parametrize(("steps_recorded", "verdict"), [(1200, cmp.LAG_BREAKS), (0, cmp.NOT_MEASURED)])
def test_lag_failed_run_breaks_only_if_its_loop_ran(steps_recorded, verdict):
    """A run with the lag that failed during the run breaks; one that never started (e.g. no checkpoint) says
    nothing about the lag."""
    entries = entries_for(conditions=("realistic_sensors",))
    message = "process 'plant' exited with code 1"
    status = {
        "case": 2,
        "condition": "realistic_sensors_actuators",
        "status": "failed",
        "message": message,
        "cells": {"velocity": [], "loop": "cnn"},
        "steps_recorded": steps_recorded,
    }
    entries.append(cmp.RunEntry("lag_cnn", status=status, problem=message))
    res = cmp.compute_compare(
        entries, OPTIONS, PLAN | {"conditions": ["realistic_sensors", "realistic_sensors_actuators"]}
    )
    row = next(r for r in cmp.lag_rows(res, "realistic_sensors", "realistic_sensors_actuators") if r.name == "cnn")
    assert row.verdict == verdict and "plant" in row.note


def test_empty_window_is_not_measured():
    short = cmp.CompareOptions(warmup_s=WARMUP_S, window_start_s=1e3)
    res = cmp.compute_compare(entries_for(), short, PLAN)
    cell = res.loop[(2, "noise_free", "cnn")]
    assert cell.n_window_samples == 0 and math.isnan(cell.iae("theta"))
    assert cmp.cnn_vs_reconstructor(res, 2, "noise_free").verdict == cmp.NOT_MEASURED


# ---------------------------------------------------------------- from bags on disk


def _write_bag(bag_dir: Path, rec: RunRecord) -> None:
    store = heli_typestore()
    tables = rec.tables()
    with Writer(bag_dir, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns, types = {}, {}
        for topic in tables:
            types[topic] = topics.MSG_TYPES.get(topic, topics.MSG_TYPES[topics.ESTIMATE])
            conns[topic] = writer.add_connection(topic, types[topic], typestore=store)
        for i, t in enumerate(rec.t_s):
            sec = int(math.floor(t))
            stamp = store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((t - sec) * 1e9)))
            header = store.types["std_msgs/msg/Header"](stamp=stamp, frame_id="")
            for topic, table in tables.items():
                cls = store.types[types[topic]]
                values = {}
                for name in cls.__dataclass_fields__:
                    if name == "header":
                        values[name] = header
                    elif name in table:
                        v = table[name][i]
                        values[name] = v.item() if isinstance(v, np.generic) else v
                values["step"] = int(values["step"])
                writer.write(conns[topic], int(round(t * NS_PER_S)), store.serialize_cdr(cls(**values), types[topic]))
    (bag_dir / "scenario.yaml").write_text(yaml.safe_dump(rec.scenario, sort_keys=False), encoding="utf-8")


@pytest.mark.slow
def test_report_from_a_sweep_directory(tmp_path):
    """The comparison's report from a sweep directory (plan, results table, kept bags; what `make compare`
    writes) equals the in-memory numbers; a failed row's message fills its cells."""
    from heli_sweep.directory import PLAN_FILE, SWEEP_FILE
    from heli_sweep.report import write_report
    from heli_sweep.table import ResultsTable, now_utc

    n = 500  # 50 s
    out = tmp_path / "compare"
    recs = {
        "shadows": record(
            "case2_noise_free_shadows",
            2,
            "noise_free",
            n=n,
            e=(0.01, 0.01),
            shadows={"kalman": _estimate("kalman", 0.01, 0.02, 0.03, n=n)},
        ),
        "integral_reconstructor": record(
            "case2_noise_free_integral_reconstructor", 2, "noise_free", "integral_reconstructor", n=n, e=(0.3, 0.4)
        ),
        "loop_kalman": record("case2_noise_free_loop_kalman", 2, "noise_free", estimator="kalman", n=n, e=(0.05, 0.5)),
    }
    plan, rows = [], []
    for run, rec in recs.items():
        bag = out / "runs" / run / "run" / "bag"
        bag.parent.mkdir(parents=True)
        _write_bag(bag, rec)
        labels = {"plant.disturbance_case": 2, "condition": "noise_free", "run": run}
        plan.append({"run_id": run, "labels": labels, "scenario": rec.scenario})
        rows.append({"run_id": run, "status": "ok", "error": "", "artifact": str(bag), "finished_at": now_utc()})
    cnn = _scenario("case2_noise_free_loop_cnn", 2, "noise_free", "feedforward_estimates", "cnn", n=n)
    plan.append({"run_id": "loop_cnn", "labels": {"condition": "noise_free", "run": "loop_cnn"}, "scenario": cnn})
    rows.append(
        {
            "run_id": "loop_cnn",
            "status": "failed",
            "error": "estimator 'cnn' cannot start: boom",
            "artifact": "",
            "finished_at": now_utc(),
        }
    )
    (out / PLAN_FILE).write_text("".join(json.dumps(p) + "\n" for p in plan), encoding="utf-8")
    sweep = {
        "name": "compare",
        "set": {"duration_s": 50.0},
        "metrics": {"window_start_s": 45.0, "velocity_warmup_s": 1.0},
        "report": {"kind": "compare"},
    }
    (out / SWEEP_FILE).write_text(yaml.safe_dump(sweep), encoding="utf-8")
    ResultsTable(out).append(rows)
    md_path = write_report(out)
    report = out / "report"
    assert md_path == report / cmp.REPORT_FILE
    md = md_path.read_text(encoding="utf-8")
    for png in ("compare_iae.png", "compare_velocity_rmse.png"):
        assert (report / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f"]({png})" in md
    # the numbers read back from the bags equal the in-memory ones
    direct = cmp.compute_compare(
        [cmp.entry_from_record(k, r) for k, r in recs.items()],
        OPTIONS,
        {"cases": [2], "conditions": ["noise_free"], "estimators": ["truth", "kalman"]},
    )
    numbers = json.loads((report / cmp.NUMBERS_FILE).read_text(encoding="utf-8"))
    assert numbers["estimators"] == ["truth", "kalman", "cnn"] and numbers["cases"] == [2]
    cells = {(c["condition"], c["name"]): c for c in numbers["cells"]}
    assert cells[("noise_free", "kalman")]["velocity"]["theta"]["rmse_rad_s"] == pytest.approx(
        direct.velocity[(2, "noise_free", "kalman")].rmse("theta")
    )
    assert cells[("noise_free", "kalman")]["loop"]["psi"]["iae_rad_s"] == pytest.approx(0.5 * 5.0)
    assert cells[("noise_free", "cnn")]["loop_failure"] == "estimator 'cnn' cannot start: boom"
    failure = next(f for f in numbers["failures"] if f["name"] == "cnn" and f["kind"] == "loop")
    assert failure["run"] == "case2_noise_free_loop_cnn" and failure["ran"] is False
    assert "| 2 | kalman | 0.01 | 0.02 |" in md
    assert "**not measured** — CNN scheme: estimator 'cnn' cannot start: boom" in md


# ---------------------------------------------------------------- bringup/compare.py without a graph


@pytest.fixture(scope="module")
def compare_script():
    spec = importlib.util.spec_from_file_location("compare_script", ROOT / "bringup" / "compare.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    yield module
    sys.modules.pop(spec.name, None)


def test_the_comparison_sweep_narrowed_and_its_runs_preflighted(compare_script):
    """bringup/compare.py narrows sweeps/compare.yaml; every run is a validated scenario named by its labels;
    the graph task's preflight leaves a shadow estimator that cannot start out of its run and fails a loop run
    whose estimator cannot start, before any graph starts."""
    from heli_sweep.graph_tasks import preflight
    from heli_sweep.spec import expand, load_sweep, parse_sweep

    whole = expand(load_sweep(ROOT / "sweeps" / "compare.yaml"))
    assert len(whole) == 2 * 3 * 9 and {p.labels["condition"] for p in whole} == set(cmp.CONDITIONS)
    options = compare_script.parse_options(["cnn.model_dir=/nonexistent/models"])
    assert options == {"cnn": {"model_dir": "/nonexistent/models"}}
    with pytest.raises(ValueError, match="NAME.KEY=VALUE"):
        compare_script.parse_options(["cnn=1"])
    doc = compare_script.comparison_document(
        [2], ["noise_free", "realistic_sensors_actuators"], ["truth", "cnn", "kalman"], 3.0, 1.0, None, options
    )
    points = expand(parse_sweep(doc, "compare", ROOT / "sweeps"))
    names = [(p.labels["condition"], p.labels["run"]) for p in points]
    assert names == [
        (c, r)
        for c in ("noise_free", "realistic_sensors_actuators")
        for r in ("shadows", "integral_reconstructor", "loop_cnn", "loop_kalman")
    ]
    shadow = points[4]
    assert shadow.parsed.n_steps == 300 and shadow.parsed.config.estimator.name == "truth"
    assert cmp.condition_of(shadow.scenario) == "realistic_sensors_actuators"
    assert shadow.scenario["plant"]["disturbance_case"] == 2 and shadow.scenario["layout"] == "composed"
    scenario, cannot_start, excluded = preflight(shadow.scenario)
    assert not cannot_start and list(excluded) == ["cnn"] and "/nonexistent/models" in excluded["cnn"]
    assert [s["name"] if isinstance(s, dict) else s for s in scenario["shadow_estimators"]] == ["kalman"]
    _, cannot_start, _ = preflight(points[6].scenario)  # the cnn loop run
    assert cannot_start == excluded["cnn"]
    ir = points[5]
    assert ir.parsed.config.controller.scheme == "integral_reconstructor" and preflight(ir.scenario)[1:] == ("", {})
    # only the oracle: its shadow run is its loop run
    doc = compare_script.comparison_document([3], ["noise_free"], ["truth"], 3.0)
    assert [p.labels["run"] for p in expand(parse_sweep(doc, "compare", ROOT / "sweeps"))] == [
        "shadows",
        "integral_reconstructor",
    ]
