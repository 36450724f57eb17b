"""``heli-sil identify`` / ``python -m heli_sim.identify_cli``: a grey-box fit of eq. (6) and the rotor lag
from recorded bags, written as a model file and a report (docs/decisions.md#identification).

    heli-sil identify runs/ident-1/bag runs/ident-2/bag --out rig_model.yaml --validate runs/ident-3/bag
    heli-sil identify BAG --out m.yaml --fix m_h_kg=1.05 --fix l_cm_m=0.17      # weighed and measured
    heli-sil identify BAG --out m.yaml --free j_eq_p_kgm2,k_pp,b_theta_nms_rad    # the pitch axis only

Reads ``/heli/measurement`` and ``/heli/command`` of each bag (a rig has no plant truth), fits the free
parameters (default: every identifiable one with m_h and L_cm fixed — eq. (6) is invariant to scaling all
torques and inertias together, and gravity m_h·g·L_cm pins the scale) by simulation error over the plant's
own kernels, several bags at once, each cut into segments with their own initial states. Writes the model
file (``--out``: values, 95 % intervals, what was fixed, the data it came from) and the report directory
(``--report``, default ``<out>.report/``: measured vs simulated θ and ψ per bag, fit % on the fitting and
the ``--validate`` bags, the correlation matrix, residual auto- and cross-correlation with the 99 % band).
Both are written whole or not at all, and only when the fit succeeded.

Exit codes: 0 written (a line names any parameter the data did not identify); 3 a bad bag or argument
(a missing topic, a bag of another Ts, a parameter fixed outside its bounds) or a fit that diverged or did
not converge — one line on stderr, nothing written.
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from heli_common.command_line import parse_args, prog
from heli_common.model_file import PARAMETER_NAMES, ModelFileError, RigModel, read_model, write_model
from heli_common.sensing import ActuatorConfig
from heli_sim.grey_box import (
    DEFAULT_DT_S,
    DEFAULT_FREE,
    DEFAULT_SEGMENT_S,
    FREEABLE,
    LAG_GUESS_S,
    FitResult,
    FitSettings,
    IdentificationError,
    fit,
    validate,
)
from heli_sim.identify_data import DEFAULT_MIN_DURATION_S, BagExperiments, read_experiments
from heli_sim.identify_report import not_identified_line, write_report

EXIT_OK = 0
EXIT_FAILED = 3
TOOL = "heli-sil identify"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=prog("python -m heli_sim.identify_cli"),
        description=(__doc__ or "").split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("bags", nargs="+", metavar="BAG", help="bag directories to fit (their experiments together)")
    ap.add_argument("--out", required=True, type=Path, help="the model file to write (YAML)")
    ap.add_argument("--report", type=Path, help="report directory (default: <out without .yaml>.report)")
    ap.add_argument("--validate", action="append", default=[], metavar="BAG", help="a held-out bag (repeatable)")
    ap.add_argument(
        "--free",
        help=f"comma-separated parameters to estimate (default {','.join(DEFAULT_FREE)}; may add m_h_kg, l_cm_m)",
    )
    ap.add_argument(
        "--fix", action="append", default=[], metavar="NAME=VALUE", help="fix a parameter at a value (repeatable)"
    )
    ap.add_argument(
        "--bound",
        action="append",
        default=[],
        metavar="NAME=LO:HI",
        help="bounds of a free parameter (default start/10 .. start·10, sign kept; a lag 0 .. 0.5 s)",
    )
    ap.add_argument(
        "--initial",
        type=Path,
        help="model file with the start values (and the input unit, limits, slew); default Table 4 with "
        f"a {1000 * LAG_GUESS_S:g} ms rotor lag",
    )
    ap.add_argument("--name", help="the model's name (default: the out file's stem)")
    ap.add_argument("--segment", type=float, default=DEFAULT_SEGMENT_S, help="segment length [s] (default %(default)s)")
    ap.add_argument("--dt", type=float, default=DEFAULT_DT_S, help="RK4 step [s] (default %(default)s, the plant's)")
    ap.add_argument("--ts", type=float, help="the sample time the bags must have [s] (default: the first bag's)")
    ap.add_argument("--max-evaluations", type=int, default=FitSettings.max_nfev, help="cost evaluations per pass")
    ap.add_argument(
        "--min-fit",
        type=float,
        default=FitSettings.min_fit_percent,
        help="fit %% below which (any axis of a fitting bag) the fit counts as diverged (default %(default)s)",
    )
    ap.add_argument(
        "--min-duration", type=float, default=DEFAULT_MIN_DURATION_S, help="shortest usable run of steps [s]"
    )
    ap.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    return ap


def _pairs(items: Sequence[str], option: str) -> list[tuple[str, str]]:
    out = []
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name or not value:
            raise IdentificationError(f"{option} {item!r}: expected NAME=VALUE")
        out.append((name.strip(), value.strip()))
    return out


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise IdentificationError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise IdentificationError(f"{what}: {text!r} is not finite")
    return value


def settings_from_args(args: argparse.Namespace) -> tuple[FitSettings, dict[str, float], str]:
    """The fit's settings, the fixed values and the start model's label from the command line
    (:class:`IdentificationError` naming the option)."""
    if args.initial is not None:
        try:
            start = read_model(args.initial)
        except ModelFileError as exc:
            raise IdentificationError(str(exc)) from exc
        label = str(args.initial)
    else:
        start = RigModel(actuators=ActuatorConfig(LAG_GUESS_S, LAG_GUESS_S), name="table4")
        label = f"Table 4, rotor lag {LAG_GUESS_S:g} s"
    fixed: dict[str, float] = {}
    for name, value in _pairs(args.fix, "--fix"):
        if name not in PARAMETER_NAMES:
            raise IdentificationError(f"--fix {name}: not a parameter; known: {', '.join(PARAMETER_NAMES)}")
        fixed[name] = _number(value, f"--fix {name}")
    bounds: dict[str, tuple[float, float]] = {}
    for name, value in _pairs(args.bound, "--bound"):
        if name not in FREEABLE:
            raise IdentificationError(f"--bound {name}: only free parameters have bounds ({', '.join(FREEABLE)})")
        lo, sep, hi = value.partition(":")
        if not sep:
            raise IdentificationError(f"--bound {name}={value}: expected LO:HI")
        bounds[name] = (_number(lo, f"--bound {name} low"), _number(hi, f"--bound {name} high"))
    free = DEFAULT_FREE
    if args.free is not None:
        free = tuple(n.strip() for n in args.free.split(",") if n.strip())
        if not free:
            raise IdentificationError("--free: no parameter named")
        unknown = [n for n in free if n not in FREEABLE]
        if unknown:
            raise IdentificationError(
                f"--free {','.join(unknown)}: cannot be estimated; free among {', '.join(FREEABLE)}"
            )
    both = sorted(set(free) & set(fixed))
    if args.free is not None and both:
        raise IdentificationError(f"{', '.join(both)}: both --free and --fix")
    for name, value in (("--segment", args.segment), ("--dt", args.dt)):
        if not (math.isfinite(value) and value > 0.0):
            raise IdentificationError(f"{name} must be > 0, got {value}")
    if args.max_evaluations < 1:
        raise IdentificationError("--max-evaluations must be >= 1")
    settings = FitSettings(
        start=start,
        free=free,
        bounds=bounds,
        segment_s=args.segment,
        dt_s=args.dt,
        max_nfev=args.max_evaluations,
        min_fit_percent=args.min_fit,
    )
    settings.check_fixed(fixed)
    try:
        start.with_values(fixed, "--fix")
    except ModelFileError as exc:
        raise IdentificationError(str(exc)) from exc
    return settings, fixed, label


def _model_name(args: argparse.Namespace) -> str:
    name = args.name or args.out.stem or "identified"
    return "".join(c if c.isalnum() or c in "_-." else "_" for c in name)


def identified_model(
    result: FitResult,
    settings: FitSettings,
    fixed: dict[str, float],
    name: str,
    bags: Sequence[BagExperiments],
    validation: FitResult | None,
    vbags: Sequence[BagExperiments],
    start_label: str,
) -> RigModel:
    """The model file's content: the fitted values, the 95 % intervals of the identified parameters, what was
    not estimated, and where it came from."""
    import dataclasses

    def fits(res: FitResult | None) -> dict[str, dict[str, float]]:
        if res is None:
            return {}
        return {
            e.name: {"theta": round(float(f[0]), 3), "psi": round(float(f[1]), 3)}
            for e, f in zip(res.experiments, res.fit_percent, strict=True)
        }

    intervals = {n: iv for n, iv in result.intervals95.items() if n not in result.not_identified}
    source: dict[str, Any] = {
        "tool": TOOL,
        "bags": [str(b.path) for b in bags],
        "validation_bags": [str(b.path) for b in vbags],
        "samples": sum(b.n_samples for b in bags),
        "ts_s": bags[0].ts_s,
        "dt_s": settings.dt_s,
        "segment_s": settings.segment_s,
        "start": start_label,
        "fixed_values": dict(fixed),
        "disturbance": "case 1 assumed (phi = 0)",
        "fit_percent": fits(result),
        "validation_fit_percent": fits(validation),
        "residual_sigma_rad": {"theta": float(result.sigma[0]), "psi": float(result.sigma[1])},
    }
    if result.not_identified:
        source["not_identified"] = list(result.not_identified)
    return dataclasses.replace(
        result.model,
        name=name,
        description=f"identified by {TOOL} from {len(bags)} bag(s)",
        intervals95=intervals,
        fixed=tuple(n for n in FREEABLE if n not in result.free),
        source=source,
    )


class _Progress:
    """A tqdm bar over the simulations of the data the fit has run, with the current cost."""

    def __init__(self, enabled: bool) -> None:
        self.bar: Any = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(desc="identify", unit=" sim", file=sys.stderr, disable=None, leave=False)
        self.seen = 0

    def __call__(self, n_sim: int, cost: float) -> None:
        if self.bar is None:
            return
        self.bar.update(max(n_sim - self.seen, 0))
        self.seen = n_sim
        self.bar.set_postfix_str(f"cost {cost:.6g}", refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    settings, fixed, start_label = settings_from_args(args)
    report_dir = args.report if args.report is not None else args.out.with_suffix(".report")
    if args.out.exists() and args.out.is_dir():
        raise IdentificationError(f"--out {args.out} is a directory")
    if report_dir.exists() and not report_dir.is_dir():
        raise IdentificationError(f"--report {report_dir} exists and is not a directory")
    bags = read_experiments(list(args.bags), args.ts, args.min_duration)
    ts = bags[0].ts_s
    vbags = read_experiments(list(args.validate), ts, args.min_duration) if args.validate else []
    experiments = [e for b in bags for e in b.experiments]
    progress = _Progress(not args.quiet)
    try:
        result = fit(experiments, settings, fixed, progress)
    finally:
        progress.close()
    start = settings.start.with_values(fixed, "--fix") if fixed else settings.start
    vexperiments = [e for b in vbags for e in b.experiments]
    validation = validate(result.model, vexperiments, settings) if vexperiments else None
    model = identified_model(result, settings, fixed, _model_name(args), bags, validation, vbags, start_label)
    meta = {
        "bags": [str(b.path) for b in bags],
        "validation_bags": [str(b.path) for b in vbags],
        "ts_s": ts,
        "dt_s": settings.dt_s,
        "segment_s": settings.segment_s,
        "fixed": list(model.fixed),
        "limited_fraction": {str(b.path): b.limited_fraction for b in [*bags, *vbags]},
        "wall_time_s": time.perf_counter() - t0,
    }
    existed = report_dir.exists()
    try:
        write_report(report_dir, _renamed(result, model), validation, start, meta)
    except OSError as exc:
        raise IdentificationError(f"cannot write the report {report_dir}: {exc}") from exc
    try:
        write_model(model, args.out)
    except OSError as exc:
        if not existed:
            shutil.rmtree(report_dir, ignore_errors=True)
        raise IdentificationError(f"cannot write {args.out}: {exc}") from exc
    line = not_identified_line(result)
    if line:
        print(f"{prog('python -m heli_sim.identify_cli')}: {line}", file=sys.stderr)
    if not args.quiet:
        fit_text = ", ".join(
            f"{e.name} θ {f[0]:.2f} % ψ {f[1]:.2f} %"
            for e, f in zip(result.experiments, result.fit_percent, strict=True)
        )
        held = ""
        if validation is not None:
            held = "; held out: " + ", ".join(
                f"{e.name} θ {f[0]:.2f} % ψ {f[1]:.2f} %"
                for e, f in zip(validation.experiments, validation.fit_percent, strict=True)
            )
        print(
            f"{args.out}: {len(result.free)} parameters from {len(experiments)} experiment(s) in "
            f"{time.perf_counter() - t0:.1f} s; fit {fit_text}{held}; report {report_dir}"
        )
    return EXIT_OK


def _renamed(result: FitResult, model: RigModel) -> FitResult:
    import dataclasses

    return dataclasses.replace(result, model=model)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(build_parser(), argv)
    try:
        return run(args)
    except IdentificationError as exc:
        print(f"{prog('python -m heli_sim.identify_cli')}: error: {exc}", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
