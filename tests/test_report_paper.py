"""The paper-comparison sections of heli_report (Table 2, Fig. 7 convergence, replay bags, claims) on tiny
synthetic MCAP bags: every verdict and number must follow from the data."""

import json
import math

import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import StoragePlugin, Writer

from heli_analysis import metrics as mt
from heli_analysis import paper
from heli_analysis.report import ReportOptions, build_report, main
from heli_analysis.run_metrics import compute_replay_metrics, compute_run_metrics, estimate_results
from heli_analysis.runs import load_replay, load_run, run_group, split_replays
from heli_common import topics
from heli_common.bags import heli_typestore
from heli_common.paper_tables import PAPER_TABLE2
from heli_common.record import RunLoadError
from heli_common.schemes import SCHEME_FEEDFORWARD_ESTIMATES, SCHEME_INTEGRAL_RECONSTRUCTOR
from heli_common.timing import NS_PER_S

TS_S = 0.25
N_STEPS = 80  # 20 s
WINDOW_S = 10.0
OPTIONS = ReportOptions(window_start_s=WINDOW_S)


def _t():
    return np.arange(N_STEPS) * TS_S


def _truth():
    t = _t()
    return {
        "theta_dot": np.sin(t),
        "psi_dot": 0.5 * np.cos(0.5 * t),
        "fric_theta": 0.8 * np.sin(t),
        "fric_psi": 0.318 * 0.5 * np.cos(0.5 * t),
    }


def _estimate(err_scale: float, decay: float = 2.0, bias: float = 0.0):
    """An estimate = truth + err_scale·e^(−decay·t) + bias on both axes (β̂ = B·θ̇̂)."""
    t, tr = _t(), _truth()
    err = err_scale * np.exp(-decay * t) + bias
    return {
        "theta_dot": tr["theta_dot"] + err,
        "psi_dot": tr["psi_dot"] + 0.5 * err,
        "beta_theta": 0.8 * (tr["theta_dot"] + err),
        "beta_psi": 0.318 * (tr["psi_dot"] + 0.5 * err),
    }


def _header(store, t_s):
    sec = int(math.floor(t_s))
    return store.types["std_msgs/msg/Header"](
        stamp=store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((t_s - sec) * 1e9))), frame_id=""
    )


def _direct(est):
    """Velocity, friction and convergence results of an estimate computed from the arrays (what the bag holds)
    by the report's function, :func:`heli_analysis.run_metrics.estimate_results`."""
    tr = _truth()
    table = {f"{axis}_dot_rad_s": est[f"{axis}_dot"] for axis in ("theta", "psi")}
    table |= {f"beta_{axis}_nm": est[f"beta_{axis}"] for axis in ("theta", "psi")}
    truth = {f"{axis}_dot_rad_s": tr[f"{axis}_dot"] for axis in ("theta", "psi")}
    truth |= {f"friction_{axis}_nm": tr[f"fric_{axis}"] for axis in ("theta", "psi")}
    return estimate_results(_t(), table, truth, OPTIONS)


def _estimate_msg(store, h, k, est, name):
    return store.types["heli_msgs/msg/Estimate"](
        header=h,
        step=k,
        beta_theta_nm=est["beta_theta"][k],
        beta_psi_nm=est["beta_psi"][k],
        theta_dot_rad_s=est["theta_dot"][k],
        psi_dot_rad_s=est["psi_dot"][k],
        warmed_up=True,
        estimator=name,
    )


def write_bag(
    path,
    scenario: dict,
    error_scale: float = 1.0,
    estimate: tuple[str, dict] | None = None,
    shadows: dict[str, dict] | None = None,
    closed_loop: bool = True,
):
    """One synthetic bag: measurement + plant truth (+ command + tracking when ``closed_loop``) + estimate and
    shadow estimates. Tracking errors: e_θ = s·e^(−0.1t)cos t, e_ψ = 0.5·s·sin 0.3t."""
    store = heli_typestore()
    t, tr = _t(), _truth()
    e_th, e_ps = error_scale * np.exp(-0.1 * t) * np.cos(t), 0.5 * error_scale * np.sin(0.3 * t)
    names = [topics.MEASUREMENT, topics.PLANT_TRUTH] + ([topics.COMMAND, topics.TRACKING] if closed_loop else [])
    if estimate is not None:
        names.append(topics.ESTIMATE)
    shadows = shadows or {}
    shadow_topics = {n: topics.shadow_estimate_topic(n) for n in shadows}
    ty = store.types
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {n: writer.add_connection(n, topics.MSG_TYPES[n], typestore=store) for n in names}
        conns.update(
            {
                st: writer.add_connection(st, topics.MSG_TYPES[topics.ESTIMATE], typestore=store)
                for st in shadow_topics.values()
            }
        )
        for k in range(N_STEPS):
            h = _header(store, float(t[k]))
            msgs = {
                topics.MEASUREMENT: ty["heli_msgs/msg/Measurement"](
                    header=h,
                    step=k,
                    theta_rad=e_th[k],
                    psi_rad=e_ps[k],
                    u_theta_pwm=0.0,
                    u_psi_pwm=0.0,
                    tau_theta_nominal_nm=0.0,
                    tau_psi_nominal_nm=0.0,
                ),
                topics.PLANT_TRUTH: ty["heli_msgs/msg/PlantTruth"](
                    header=h,
                    step=k,
                    theta_rad=e_th[k],
                    psi_rad=e_ps[k],
                    theta_dot_rad_s=tr["theta_dot"][k],
                    psi_dot_rad_s=tr["psi_dot"][k],
                    friction_theta_nm=tr["fric_theta"][k],
                    friction_psi_nm=tr["fric_psi"][k],
                    phi_rad=0.0,
                    tau_theta_nm=0.0,
                    tau_psi_nm=0.0,
                ),
            }
            if closed_loop:
                msgs[topics.COMMAND] = ty["heli_msgs/msg/Command"](
                    header=h,
                    step=k,
                    u_theta_pwm=10.0,
                    u_psi_pwm=1.0,
                    v_theta_rad_s2=0.0,
                    v_psi_rad_s2=0.0,
                    u_theta_unsat_pwm=10.0,
                    u_psi_unsat_pwm=1.0,
                    source=scenario["controller"]["scheme"],
                )  # what the controller publishes: its scheme
                msgs[topics.TRACKING] = ty["heli_msgs/msg/Tracking"](
                    header=h,
                    step=k,
                    theta_ref_rad=0.0,
                    theta_ref_dot_rad_s=0.0,
                    theta_ref_ddot_rad_s2=0.0,
                    psi_ref_rad=0.0,
                    psi_ref_dot_rad_s=0.0,
                    psi_ref_ddot_rad_s2=0.0,
                    e_theta_rad=e_th[k],
                    e_psi_rad=e_ps[k],
                )
            if estimate is not None:
                msgs[topics.ESTIMATE] = _estimate_msg(store, h, k, estimate[1], estimate[0])
            for n, est in shadows.items():
                msgs[shadow_topics[n]] = _estimate_msg(store, h, k, est, n)
            stamp = int(round(t[k] * NS_PER_S))
            for topic, msg in msgs.items():
                type_name = topics.MSG_TYPES.get(topic, topics.MSG_TYPES[topics.ESTIMATE])
                writer.write(conns[topic], stamp, store.serialize_cdr(msg, type_name))
    (path / "scenario.yaml").write_text(yaml.safe_dump(scenario, sort_keys=False), encoding="utf-8")
    return {"t": t, "e_theta": e_th, "e_psi": e_ps}


def _scenario(name, case, scheme, estimator=None, **extra):
    """Nested layout of the bringup (plant.disturbance_case, controller.scheme, estimator.name)."""
    s = {"name": name, "plant": {"disturbance_case": case}, "controller": {"scheme": scheme}, "ts_s": TS_S}
    if estimator is not None:
        s["estimator"] = {"name": estimator, "options": {}}
    return s | extra


def _claims(result, key, case=None):
    return [c for c in result.claims if c.key == key and (case is None or f"case {case}" in c.claim)]


# ---------------------------------------------------------------- metrics and loading


def test_lower_verdict():
    assert paper.lower_verdict(1.0, 2.0) == paper.AGREES
    assert paper.lower_verdict(2.0, 1.0) == paper.DISAGREES
    assert paper.lower_verdict(1.0, 1.0) == paper.DISAGREES  # "lower" is strict
    assert paper.lower_verdict(None, 1.0) == paper.NOT_MEASURED
    assert paper.lower_verdict(float("nan"), 1.0) == paper.NOT_MEASURED


def test_nested_scenario_labels_and_replay_loading(tmp_path):
    write_bag(
        tmp_path / "cl", _scenario("cl", 2, SCHEME_FEEDFORWARD_ESTIMATES, "cnn"), estimate=("cnn", _estimate(0.2))
    )
    run = load_run(tmp_path / "cl")
    assert (run.case, run_group(run), run.replay_of) == (2, "feedforward_estimates/cnn", None)
    write_bag(
        tmp_path / "rp",
        _scenario("cl", 2, SCHEME_FEEDFORWARD_ESTIMATES, "cnn", replay_of="runs/cl/bag"),
        estimate=("cnn", _estimate(0.2)),
        closed_loop=False,
    )
    with pytest.raises(RunLoadError):
        load_run(tmp_path / "rp")  # no command / tracking
    rp = load_replay(tmp_path / "rp")
    assert (rp.case, rp.replay_of, rp.command, rp.tracking) == (2, "runs/cl/bag", None, None)
    assert split_replays([tmp_path / "cl", tmp_path / "rp"]) == ([tmp_path / "cl"], [tmp_path / "rp"])


# ---------------------------------------------------------------- claims from the numbers


def _cells(cnn_iae, rec_iae, case=2):
    m = lambda iae: {a: mt.TrackingMetrics(0.1, iae, iae / 10.0) for a in paper.AXES}  # noqa: E731
    return {"whole": {(case, paper.GROUP_CNN): m(cnn_iae), (case, paper.GROUP_RECONSTRUCTOR): m(rec_iae)}}


def test_claim_a_flips_with_the_numbers():
    agree = [c for c in paper.claims_disturbed(_cells(0.5, 2.0)) if "case 2" in c.claim]
    assert len(agree) == 4 and {c.verdict for c in agree} == {paper.AGREES}
    assert "CNN 0.5 vs reconstructor 2" in agree[0].ours
    flipped = [c for c in paper.claims_disturbed(_cells(2.0, 0.5)) if "case 2" in c.claim]
    assert {c.verdict for c in flipped} == {paper.DISAGREES}
    case3 = [c for c in paper.claims_disturbed(_cells(0.5, 2.0)) if "case 3" in c.claim]
    assert {c.verdict for c in case3} == {paper.NOT_MEASURED}


def test_claim_b_direction_comes_from_the_paper_table():
    lines = {(c.claim.split(":")[0]): c for c in paper.claims_undisturbed(_cells(1.0, 2.0, case=1))}
    # pitch IAE: the paper has the reconstructor lower (0.0754 < 0.1032) — ours has the CNN lower
    assert lines["case 1, pitch IAE"].verdict == paper.DISAGREES
    # yaw IAE: the paper's Table 6 itself has the CNN lower (0.3263 < 1.806) — so does ours
    assert lines["case 1, yaw IAE"].verdict == paper.AGREES
    lines = {(c.claim.split(":")[0]): c for c in paper.claims_undisturbed(_cells(2.0, 1.0, case=1))}
    assert lines["case 1, pitch IAE"].verdict == paper.AGREES
    assert lines["case 1, yaw IAE"].verdict == paper.DISAGREES


def test_claim_c_threshold_and_missing():
    entries = [paper.ConvergenceEntry(1, "x", "theta", 0.75), paper.ConvergenceEntry(1, "x", "psi", float("nan"))]
    verdicts = [c.verdict for c in paper.claims_convergence(entries, 0.05, max_s=1.0)]
    assert verdicts == [paper.AGREES, paper.DISAGREES]
    assert paper.claims_convergence(entries[:1], 0.05, max_s=0.5)[0].verdict == paper.DISAGREES
    assert [c.verdict for c in paper.claims_convergence([], 0.05)] == [paper.NOT_MEASURED]


@pytest.mark.slow  # a 120 s closed loop or a full report: seconds, not milliseconds
def test_claims_end_to_end_flip(tmp_path):
    def report(cnn_scale, rec_scale, sub):
        d = tmp_path / sub
        d.mkdir()
        write_bag(
            d / "cnn2",
            _scenario("cnn2", 2, SCHEME_FEEDFORWARD_ESTIMATES, "cnn"),
            cnn_scale,
            estimate=("cnn", _estimate(0.2)),
        )
        write_bag(d / "rec2", _scenario("rec2", 2, SCHEME_INTEGRAL_RECONSTRUCTOR, "reconstructor"), rec_scale)
        return build_report([d / "cnn2", d / "rec2"], d / "out", OPTIONS), d

    result, d = report(0.5, 2.0, "a")
    lines = _claims(result, "a", case=2)
    assert len(lines) == 8 and {c.verdict for c in lines} == {paper.AGREES}  # 2 axes × 2 metrics × 2 windows
    by_run = {r.run.name: r for r in result.run_metrics}
    iae_cnn, iae_rec = by_run["cnn2"].whole["theta"].iae_rad_s, by_run["rec2"].whole["theta"].iae_rad_s
    pitch_iae = next(c for c in lines if "pitch IAE" in c.claim and c.ours.startswith("whole"))
    assert f"CNN {iae_cnn:.4g} vs reconstructor {iae_rec:.4g}" in pitch_iae.ours
    assert {c.verdict for c in _claims(result, "a", case=3)} == {paper.NOT_MEASURED}
    md = (d / "out" / "report.md").read_text(encoding="utf-8")
    assert "## Paper claims: agree / disagree" in md and pitch_iae.ours in md
    # CNN estimate: 0.2 e^(−2t) (θ̇) leaves 0.05 rad/s after ln 4 / 2 = 0.69 s → t_c = 0.75 s ≤ 1 s
    conv = _claims(result, "c")
    assert [c.verdict for c in conv] == [paper.AGREES, paper.AGREES] and "t_c = 0.75 s" in conv[0].ours
    assert {c.verdict for c in _claims(result, "d")} == {paper.NOT_MEASURED}  # no summary given

    result, _ = report(2.0, 0.5, "b")
    assert {c.verdict for c in _claims(result, "a", case=2)} == {paper.DISAGREES}


# ---------------------------------------------------------------- Fig. 7 and convergence table


@pytest.mark.slow  # a 120 s closed loop or a full report: seconds, not milliseconds
def test_fig7_and_convergence_table_with_shadows(tmp_path):
    write_bag(
        tmp_path / "cnn1",
        _scenario("cnn1", 1, SCHEME_FEEDFORWARD_ESTIMATES, "cnn"),
        1.0,
        estimate=("cnn", _estimate(0.2)),
        shadows={"mlp": _estimate(1.0, decay=0.5)},
    )
    result = build_report([tmp_path / "cnn1"], tmp_path / "out", OPTIONS)
    md = (tmp_path / "out" / "report.md").read_text(encoding="utf-8")
    for name in ("fig7_velocity.png", "fig7_velocity_start.png"):
        assert (tmp_path / "out" / name).read_bytes()[:4] == b"\x89PNG" and f"]({name})" in md
    vel = result.run_metrics[0].velocity
    expected = _direct(_estimate(1.0, decay=0.5))["theta"].convergence_s
    assert vel["shadow mlp"]["theta"].convergence_s == pytest.approx(expected)
    assert f"| 1 | cnn1 | feedforward_estimates/cnn | shadow mlp | {expected:.2f} |" in md
    assert "| 1 | cnn1 | feedforward_estimates/cnn | estimate (cnn) | 0.75 |" in md
    # only the CNN estimates count for claim (c); the shadow MLP is not a CNN
    assert all("mlp" not in c.ours for c in _claims(result, "c"))


# ---------------------------------------------------------------- Table 2


def _summary(cnn_theta, dnn_theta):
    def entry(mse):
        return {
            "test_mse_nm2": mse,
            "epochs": 7,
            "datasets": {
                "train": ["aaaaaaaa1111"],
                "test": ["bbbbbbbb2222"],
                "train_names": ["DTR_syn"],
                "test_names": ["DTE_syn"],
            },
        }

    return {
        "paper_table2": PAPER_TABLE2,
        "table2": {
            "cnn": {"theta": entry(cnn_theta), "psi": entry(1e-6)},
            "dnn": {"theta": entry(dnn_theta), "psi": entry(2e-6)},
            "mlp": {"theta": entry(5e-3), "psi": entry(5e-7)},
        },
    }


@pytest.mark.slow  # a 120 s closed loop or a full report: seconds, not milliseconds
def test_table2_section_and_claim_d(tmp_path):
    models = tmp_path / "models"
    models.mkdir()
    summary_path = models / "train_summary.json"
    summary_path.write_text(json.dumps(_summary(1e-4, 3e-4)), encoding="utf-8")
    (models / paper.FIG5_FILE).write_bytes(b"\x89PNG\r\n\x1a\nsynthetic")
    write_bag(
        tmp_path / "run", _scenario("run", 1, SCHEME_FEEDFORWARD_ESTIMATES, "cnn"), estimate=("cnn", _estimate(0.2))
    )
    out = tmp_path / "out"
    assert (
        main(
            [
                str(tmp_path / "run"),
                "--out",
                str(out),
                "--window-start",
                str(WINDOW_S),
                "--table2-summary",
                str(summary_path),
            ]
        )
        == 0
    )
    md = (out / "report.md").read_text(encoding="utf-8")
    assert "## Table 2" in md
    assert "| CNN | 1.000e-04 | 4.070e-04 | 1.000e-06 | 1.100e-03 | 7 | DTR_syn (aaaaaaaa) | DTE_syn (bbbbbbbb) |" in md
    assert "| MLP | 5.000e-03 | 2.750e-02 | 5.000e-07 | 1.400e-01 |" in md
    assert (out / paper.FIG5_FILE).read_bytes() == (models / paper.FIG5_FILE).read_bytes()
    assert f"]({paper.FIG5_FILE})" in md

    d = {c.claim.split(" (")[0]: c.verdict for c in paper.claims_table2(_summary(1e-4, 3e-4))}
    assert d == {
        "Table 2, β̂θ: CNN test MSE < DNN": paper.AGREES,
        "Table 2, β̂θ: CNN test MSE < MLP": paper.AGREES,
        "Table 2, β̂ψ: CNN test MSE < DNN": paper.AGREES,
        "Table 2, β̂ψ: CNN test MSE < MLP": paper.DISAGREES,
    }
    flipped = {c.claim.split(" (")[0]: c.verdict for c in paper.claims_table2(_summary(1e-4, 3e-5))}
    assert flipped["Table 2, β̂θ: CNN test MSE < DNN"] == paper.DISAGREES
    assert "CNN 1.000e-04 vs DNN 3.000e-04" in md


# ---------------------------------------------------------------- replay bags


@pytest.mark.slow  # a 120 s closed loop or a full report: seconds, not milliseconds
def test_replay_section_equals_direct_computation(tmp_path):
    ests = {"cnn": _estimate(0.2), "mlp": _estimate(0.0, bias=0.1), "dnn": _estimate(1.0, decay=0.3)}
    scen = _scenario(
        "src",
        3,
        SCHEME_FEEDFORWARD_ESTIMATES,
        "cnn",
        replay_of="runs/src/bag",
        shadow_estimators=[{"name": "mlp", "options": {}}, {"name": "dnn", "options": {}}],
    )
    rp_dir = tmp_path / "replay1" / "bag"
    rp_dir.parent.mkdir()
    write_bag(
        rp_dir, scen, estimate=("cnn", ests["cnn"]), shadows={"mlp": ests["mlp"], "dnn": ests["dnn"]}, closed_loop=False
    )
    write_bag(
        tmp_path / "cl", _scenario("cl", 3, SCHEME_FEEDFORWARD_ESTIMATES, "cnn"), estimate=("cnn", _estimate(0.2))
    )
    options = ReportOptions(window_start_s=WINDOW_S, replay_bag_dirs=(rp_dir,))
    result = build_report([tmp_path / "cl"], tmp_path / "out", options)
    assert len(result.replay_metrics) == 1
    rp = result.replay_metrics[0]
    assert rp.label == "replay1" and set(rp.estimators) == {"cnn", "mlp", "dnn"}
    md = (tmp_path / "out" / "report.md").read_text(encoding="utf-8")
    assert "## Estimators on the same recorded data" in md and "](replay_replay1.png)" in md
    for name, est in ests.items():
        direct = _direct(est)
        for axis in ("theta", "psi"):
            r = rp.estimators[name][axis]
            vel, fr, conv = direct[axis].stats, direct[axis].friction, direct[axis].convergence_s
            assert r.stats == vel and r.friction == fr
            assert (r.convergence_s == pytest.approx(conv)) if math.isfinite(conv) else math.isnan(r.convergence_s)
            sym = "θ̇" if axis == "theta" else "ψ̇"
            assert (
                f"| replay1 | `runs/src/bag (3)` | {name} | {sym} | {vel.rmse_rad_s:.4g} | "
                f"{vel.max_abs_rad_s:.4g} | {fr.rmse:.4g} |" in md
            )
    assert rp.estimators["mlp"]["theta"].stats.rmse_rad_s == pytest.approx(0.1)
    assert rp.estimators["mlp"]["theta"].friction.rmse == pytest.approx(0.08)  # B_θ · 0.1
    # the replay's CNN joins claim (c); a replay bag among the run bags is routed to the replay section
    assert any("replay replay1, cnn" in c.ours for c in _claims(result, "c"))
    again = build_report([tmp_path / "cl", rp_dir], tmp_path / "out2", ReportOptions(window_start_s=WINDOW_S))
    assert [r.run.name for r in again.run_metrics] == ["cl"] and len(again.replay_metrics) == 1
    assert (
        again.replay_metrics[0].estimators["dnn"]["psi"]
        == compute_replay_metrics(load_replay(rp_dir), OPTIONS).estimators["dnn"]["psi"]
    )
    assert compute_run_metrics(load_run(tmp_path / "cl"), OPTIONS).velocity_estimators == {"estimate (cnn)": "cnn"}
