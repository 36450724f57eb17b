"""The shipped Foxglove layout (``bringup/foxglove/heli_sil_layout.json``), built here so that its topic paths
are written once and checked against the message definitions (``tests/test_viewer.py``).

    python -m heli_bringup.foxglove_layout > bringup/foxglove/heli_sil_layout.json

The file is Foxglove's exported-layout JSON (``configById``, ``layout`` split tree, ``globalVariables``,
``playbackConfig``, ``userNodes``): "Layouts → Import from file…" in Foxglove, live (``heli-sil run ... --view``)
or on a bag (``heli-sil view BAG``, or the bag's ``.mcap`` opened directly). Every series is plotted against
its header stamp (simulated time), so a live run and its bag look the same. The PWM panels' y-axis is the
default PWM range (±100 %PWM), the controller's and plant's default limits: a curve at the edge is saturated.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from typing import Any

from heli_common import topics

PWM_LIMIT = 100.0  # default |U| limit [%PWM] of the plant (u_*_min/max_pwm) and the controller (pwm_limits.*)
FOLLOW_WIDTH_S = 30.0  # live: the plots follow the last 30 s of simulated time


@dataclass(frozen=True)
class Series:
    path: str  # "<topic>.<field>"
    label: str


@dataclass(frozen=True)
class PlotSpec:
    key: str
    title: str
    series: tuple[Series, ...]
    y_range: tuple[float, float] | None = None


M, T, E, TR, C, TI = (
    topics.MEASUREMENT,
    topics.PLANT_TRUTH,
    topics.ESTIMATE,
    topics.TRACKING,
    topics.COMMAND,
    topics.TIMING,
)
PLOTS = (
    PlotSpec("theta", "pitch θ and θ* [rad]", (Series(f"{M}.theta_rad", "θ"), Series(f"{TR}.theta_ref_rad", "θ*"))),
    PlotSpec("psi", "yaw ψ and ψ* [rad]", (Series(f"{M}.psi_rad", "ψ"), Series(f"{TR}.psi_ref_rad", "ψ*"))),
    PlotSpec(
        "errors",
        "tracking errors [rad]",
        (Series(f"{TR}.e_theta_rad", "e_θ = θ − θ*"), Series(f"{TR}.e_psi_rad", "e_ψ = ψ − ψ*")),
    ),
    PlotSpec(
        "beta_theta",
        "pitch friction: β̂_θ vs B_θ·θ̇ (truth) [N·m]",
        (Series(f"{E}.beta_theta_nm", "β̂_θ"), Series(f"{T}.friction_theta_nm", "B_θ·θ̇ (truth)")),
    ),
    PlotSpec(
        "beta_psi",
        "yaw friction: β̂_ψ vs B_ψ·ψ̇ (truth) [N·m]",
        (Series(f"{E}.beta_psi_nm", "β̂_ψ"), Series(f"{T}.friction_psi_nm", "B_ψ·ψ̇ (truth)")),
    ),
    PlotSpec(
        "theta_dot",
        "pitch rate: estimate vs truth [rad/s]",
        (Series(f"{E}.theta_dot_rad_s", "θ̇ estimate"), Series(f"{T}.theta_dot_rad_s", "θ̇ truth")),
    ),
    PlotSpec(
        "psi_dot",
        "yaw rate: estimate vs truth [rad/s]",
        (Series(f"{E}.psi_dot_rad_s", "ψ̇ estimate"), Series(f"{T}.psi_dot_rad_s", "ψ̇ truth")),
    ),
    PlotSpec(
        "pwm_theta",
        "main rotor U_θ [%PWM], axis = limits ±100",
        (Series(f"{M}.u_theta_pwm", "applied"), Series(f"{C}.u_theta_unsat_pwm", "controller, unsaturated")),
        (-PWM_LIMIT, PWM_LIMIT),
    ),
    PlotSpec(
        "pwm_psi",
        "tail rotor U_ψ [%PWM], axis = limits ±100",
        (Series(f"{M}.u_psi_pwm", "applied"), Series(f"{C}.u_psi_unsat_pwm", "controller, unsaturated")),
        (-PWM_LIMIT, PWM_LIMIT),
    ),
    PlotSpec("lateness", "step lateness [s] (realtime runs)", (Series(f"{TI}.lateness_s", "lateness"),)),
)
PARAMETERS_PANEL = "Parameters!heli"


def plot_config(plot: PlotSpec) -> dict[str, Any]:
    config: dict[str, Any] = {
        "foxglovePanelTitle": plot.title,
        "paths": [
            {"value": s.path, "label": s.label, "enabled": True, "timestampMethod": "headerStamp"} for s in plot.series
        ],
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "showLegend": True,
        "legendDisplay": "floating",
        "showPlotValuesInLegend": False,
        "isSynced": True,
        "xAxisVal": "timestamp",
        "followingViewWidth": FOLLOW_WIDTH_S,
    }
    if plot.y_range is not None:
        config["minYValue"], config["maxYValue"] = plot.y_range
    return config


def _split(ids: list[str], direction: str) -> Any:
    """A balanced split tree over ``ids`` (each split gives its share in proportion to the panel counts)."""
    if len(ids) == 1:
        return ids[0]
    half = len(ids) // 2
    return {
        "first": _split(ids[:half], direction),
        "second": _split(ids[half:], direction),
        "direction": direction,
        "splitPercentage": round(100.0 * half / len(ids), 2),
    }


def build_layout() -> dict[str, Any]:
    """The layout: three columns of plots (tracking | estimation | actuation and timing) and the parameters."""
    config_by_id: dict[str, Any] = {f"Plot!{p.key}": plot_config(p) for p in PLOTS}
    config_by_id[PARAMETERS_PANEL] = {"foxglovePanelTitle": "parameters (live tuning)"}
    columns = [
        ["Plot!theta", "Plot!psi", "Plot!errors", PARAMETERS_PANEL],
        ["Plot!beta_theta", "Plot!beta_psi", "Plot!theta_dot", "Plot!psi_dot"],
        ["Plot!pwm_theta", "Plot!pwm_psi", "Plot!lateness"],
    ]
    return {
        "configById": config_by_id,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": _split([_split(col, "column") for col in columns], "row"),
    }


def layout_paths(layout: dict[str, Any]) -> list[str]:
    """Every message path a layout plots (``/topic.field``)."""
    return [p["value"] for cfg in layout["configById"].values() for p in cfg.get("paths", [])]


def layout_json() -> str:
    return json.dumps(build_layout(), indent=2, ensure_ascii=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    sys.stdout.write(layout_json())
    return 0


if __name__ == "__main__":
    sys.exit(main())
