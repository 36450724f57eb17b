"""heli_report end to end on tiny synthetic MCAP bags written with rosbags."""

import math

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from heli_analysis import metrics as mt
from heli_analysis.report import ReportOptions, main
from heli_analysis.run_metrics import compute_run_metrics, estimate_result
from heli_analysis.runs import load_run, run_group
from heli_common import topics
from heli_common.bags import heli_typestore
from heli_common.paper_tables import PAPER_TABLES
from heli_common.schemes import SCHEME_FEEDFORWARD_ESTIMATES, SCHEME_INTEGRAL_RECONSTRUCTOR
from heli_common.timing import NS_PER_S

TS_S = 0.25
N_STEPS = 240  # 60 s, so the 45 s tracking window holds 60 samples


def _signals(case: int, scale: float) -> dict[str, np.ndarray]:
    t = np.arange(N_STEPS) * TS_S
    return {
        "t": t,
        "e_theta": scale * np.exp(-0.1 * t) * np.cos(t),
        "e_psi": 0.5 * scale * np.sin(0.3 * t),
        "theta_dot": np.sin(t),
        "est_err": 0.2 * np.exp(-2.0 * t),
        "phi": 0.3 * np.sin(np.pi * t) if case == 3 else np.zeros(N_STEPS),
        "u_theta": np.clip(150.0 * np.cos(t), -100.0, 100.0),
    }


def _header(store, t_s):
    time_cls = store.types["builtin_interfaces/msg/Time"]
    sec = int(math.floor(t_s))
    stamp = time_cls(sec=sec, nanosec=int(round((t_s - sec) * 1e9)))
    return store.types["std_msgs/msg/Header"](stamp=stamp, frame_id="")


def _messages(store, k, s, scheme, estimator):
    t = float(s["t"][k])
    h = _header(store, t)
    ty = store.types
    th_ref, ps_ref = -0.7, -0.3
    return {
        topics.MEASUREMENT: ty["heli_msgs/msg/Measurement"](
            header=h,
            step=k,
            theta_rad=th_ref + s["e_theta"][k],
            psi_rad=ps_ref + s["e_psi"][k],
            u_theta_pwm=0.0,
            u_psi_pwm=0.0,
            tau_theta_nominal_nm=0.0,
            tau_psi_nominal_nm=0.0,
        ),
        topics.PLANT_TRUTH: ty["heli_msgs/msg/PlantTruth"](
            header=h,
            step=k,
            theta_rad=th_ref + s["e_theta"][k],
            psi_rad=ps_ref + s["e_psi"][k],
            theta_dot_rad_s=s["theta_dot"][k],
            psi_dot_rad_s=0.0,
            friction_theta_nm=0.0,
            friction_psi_nm=0.0,
            phi_rad=s["phi"][k],
            tau_theta_nm=0.0,
            tau_psi_nm=0.0,
        ),
        topics.COMMAND: ty["heli_msgs/msg/Command"](
            header=h,
            step=k,
            u_theta_pwm=s["u_theta"][k],
            u_psi_pwm=1.0,
            v_theta_rad_s2=0.0,
            v_psi_rad_s2=0.0,
            u_theta_unsat_pwm=s["u_theta"][k],
            u_psi_unsat_pwm=1.0,
            source=scheme,
        ),  # what the controller publishes: its scheme
        topics.ESTIMATE: ty["heli_msgs/msg/Estimate"](
            header=h,
            step=k,
            beta_theta_nm=0.0,
            beta_psi_nm=0.0,
            theta_dot_rad_s=s["theta_dot"][k] + s["est_err"][k],
            psi_dot_rad_s=0.0,
            warmed_up=True,
            estimator=estimator,
        ),
        topics.TRACKING: ty["heli_msgs/msg/Tracking"](
            header=h,
            step=k,
            theta_ref_rad=th_ref,
            theta_ref_dot_rad_s=0.0,
            theta_ref_ddot_rad_s2=0.0,
            psi_ref_rad=ps_ref,
            psi_ref_dot_rad_s=0.0,
            psi_ref_ddot_rad_s2=0.0,
            e_theta_rad=s["e_theta"][k],
            e_psi_rad=s["e_psi"][k],
        ),
    }


def _write_bag(path, case, scheme, estimator, scale, with_scenario=True):
    store = heli_typestore()
    s = _signals(case, scale)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {
            t: writer.add_connection(t, topics.MSG_TYPES[t], typestore=store)
            for t in (topics.MEASUREMENT, topics.PLANT_TRUTH, topics.COMMAND, topics.ESTIMATE, topics.TRACKING)
        }
        for k in range(N_STEPS):
            stamp = int(round(s["t"][k] * NS_PER_S))
            for topic, msg in _messages(store, k, s, scheme, estimator).items():
                writer.write(conns[topic], stamp, store.serialize_cdr(msg, topics.MSG_TYPES[topic]))
    if with_scenario:
        (path / "scenario.yaml").write_text(
            f"name: {path.name}\ncase: {case}\nscheme: {scheme}\nestimator: {estimator}\n"
            f"ts_s: {TS_S}\nduration_s: {N_STEPS * TS_S}\nseed: 0\n",
            encoding="utf-8",
        )
    return s


@pytest.fixture()
def bags(tmp_path):
    specs = {
        "ff_case1": (1, SCHEME_FEEDFORWARD_ESTIMATES, "cnn", 1.0, True),
        "ir_case3": (3, SCHEME_INTEGRAL_RECONSTRUCTOR, "truth", 2.0, True),
        "bare": (2, SCHEME_FEEDFORWARD_ESTIMATES, "truth", 0.5, False),
    }
    out = {}
    for name, (case, scheme, estimator, scale, scen) in specs.items():
        out[name] = (tmp_path / name, _write_bag(tmp_path / name, case, scheme, estimator, scale, scen))
    return out


def test_load_run_aligns_and_labels(bags):
    path, s = bags["ff_case1"]
    run = load_run(path)
    assert (run.case, run.scheme, run.estimator, run_group(run)) == (
        1,
        "feedforward_estimates",
        "cnn",
        "feedforward_estimates/cnn",
    )
    assert np.array_equal(run.steps, np.arange(N_STEPS))
    assert np.allclose(run.t_s, s["t"])
    assert np.allclose(run.tracking["e_theta_rad"], s["e_theta"])
    bare = load_run(bags["bare"][0])  # no scenario.yaml: labels from the messages, case unknown
    assert (bare.case, bare.scheme, bare.estimator) == (None, "feedforward_estimates", "truth")


@pytest.mark.slow  # a 120 s closed loop or a full report: seconds, not milliseconds
def test_report_numbers_and_files(bags, tmp_path):
    out_dir = tmp_path / "report"
    paths = [str(bags[n][0]) for n in ("ff_case1", "ir_case3", "bare")]
    assert main(paths + ["--out", str(out_dir)]) == 0
    md = (out_dir / "report.md").read_text(encoding="utf-8")
    for name in (
        "tracking_case1.png",
        "errors_case3.png",
        "ie_case1.png",
        "velocity_case1.png",
        "phi.png",
        "tracking_case_unknown.png",
    ):
        png = out_dir / name
        assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"]({name})" in md

    by_name = {r.run.name: r for r in (compute_run_metrics(load_run(p), ReportOptions()) for p in paths)}
    for name in ("ff_case1", "ir_case3"):
        s = bags[name][1]
        r = by_name[name]
        direct_whole = mt.tracking_metrics(s["t"], s["e_theta"])
        direct_window = mt.tracking_metrics(s["t"], s["e_psi"], start_s=45.0)
        assert r.whole["theta"] == direct_whole
        assert r.window["psi"] == direct_window
        # …and they are printed in the tables
        assert f"{direct_whole.iae_rad_s:.4f}" in md and f"{direct_window.mse_rad2:.3e}" in md
        # uniform sampling: IAE = Ts Σ|e|
        assert direct_whole.iae_rad_s == pytest.approx(TS_S * np.sum(np.abs(s["e_theta"])))
    ff = by_name["ff_case1"]
    vel = ff.velocity["estimate (cnn)"]["theta"]
    s = bags["ff_case1"][1]
    zeros = np.zeros(N_STEPS)
    direct = estimate_result(
        s["t"],
        {"theta_dot_rad_s": s["theta_dot"] + s["est_err"], "psi_dot_rad_s": zeros},
        {"theta_dot_rad_s": s["theta_dot"], "psi_dot_rad_s": zeros},
        "theta",
        ReportOptions(),
    )
    assert vel.stats == direct.stats  # the bag's numbers are those of the arrays written into it
    assert vel.convergence_s == pytest.approx(0.75)  # 0.2 e^(−2t) < 0.05 from t = ln 4 / 2 = 0.69 s → sample 0.75 s
    assert ff.pwm["theta"].fraction_saturated == pytest.approx(np.mean(np.abs(s["u_theta"]) >= 100.0))
    # the paper's values sit beside ours
    assert f"{PAPER_TABLES['IAE'][1]['cnn'][0]:.4f}" in md
    assert f"{PAPER_TABLES['MSE'][3]['reconstructor'][1]:.3e}" in md


def test_a_run_directory_stands_for_its_bag_and_anything_else_is_one_line(bags, tmp_path, capsys):
    """``heli-sil report runs/<run>`` (the directory ``heli-sil run`` wrote, its bag in ``bag/``) reports that
    bag; a directory without a bag is one line, exit 3, nothing written."""
    run_dir = tmp_path / "a_run"
    run_dir.mkdir()
    first = next(iter(bags.values()))[0]
    (run_dir / "bag").symlink_to(first)
    assert main([str(run_dir), "--out", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "report.md").is_file()
    capsys.readouterr()
    assert main([str(tmp_path / "empty"), "--out", str(tmp_path / "out2")]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not a bag" in err[0] and not (tmp_path / "out2").exists()
