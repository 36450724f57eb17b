"""A bringup script on the public API (``heli_sil``), no YAML: case 2 of the paper built in code, the paper's
scheme with two estimators (CNN, Kalman filter) and the integral-reconstructor scheme through the ROS graph,
compared from their bags, and a figure of the tracking errors.

    python examples/bringup_script.py --out runs/script            # 120 s each, as in the paper
    python examples/bringup_script.py --out runs/script --duration 10 --layout composed --set sensors.preset=realistic
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import heli_sil

AXES = ("theta", "psi")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="directory for the three runs and the figure")
    ap.add_argument("--duration", type=float, default=120.0, help="simulated seconds per run")
    ap.add_argument("--layout", choices=("separate", "composed"), default="separate")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a field of every run")
    args = ap.parse_args(argv)

    try:
        base = heli_sil.build_scenario(
            name="script_case2",
            description="case 2 built in code",
            duration_s=args.duration,
            seed=2007,
            plant={"disturbance_case": 2},  # random tail-rotor steps (Section IV-B)
            controller={"name": "feedforward_estimates"},  # feedforward (25) + GPI (26) with estimates
            estimator="cnn",
            overrides=heli_sil.parse_set(args.set),  # "KEY=VALUE" texts -> dotted overrides, as heli-sil run --set
        )
    except heli_sil.ScenarioError as exc:  # one line naming the field, like heli-sil run
        print(f"error: {exc}", file=sys.stderr)
        return 3
    variants = {
        "cnn": {},
        "kalman": {"estimator": "kalman"},
        "integral_reconstructor": {"controller.name": "integral_reconstructor", "estimator": None},
    }
    runs = {}
    for label, overrides in variants.items():
        scenario = heli_sil.with_overrides(base, {"name": f"script_{label}", **overrides})
        runs[label] = heli_sil.run(scenario, args.out / label, layout=args.layout)
        if not runs[label].ok:
            print(runs[label].summary(), file=sys.stderr)
            return runs[label].exit_code

    print(f"{'run':<24s} {'IAE theta':>10s} {'IAE psi':>10s}   [rad·s, whole run, from the bags]")
    fig, axes = plt.subplots(len(AXES), 1, sharex=True, figsize=(8, 5))
    for label, result in runs.items():
        record, metrics = result.record(), result.metrics()  # the RunRecord read from the bag; its metrics
        print(f"{label:<24s} {metrics.whole['theta'].iae_rad_s:>10.4f} {metrics.whole['psi'].iae_rad_s:>10.4f}")
        for ax, axis in zip(axes, AXES, strict=True):
            ax.plot(record.t_s, record.tracking[f"e_{axis}_rad"], label=label, linewidth=0.8)
            ax.set_ylabel(f"e_{axis} [rad]")
    axes[0].legend()
    axes[-1].set_xlabel("t [s]")
    figure = args.out / "tracking_errors.png"
    fig.savefig(figure, dpi=100)
    print(f"figure: {figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
