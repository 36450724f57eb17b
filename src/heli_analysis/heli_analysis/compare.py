"""``heli_compare``: every estimator and both schemes under sensor and actuator conditions, from the bags of
their runs.

    python -m heli_analysis.compare RUNS_DIR [--out RUNS_DIR/report] [--warmup 1] [--window-start 45]

``RUNS_DIR`` holds one directory per run (``<run>/bag``, optionally ``<run>/status.json`` with the run's status
and message) and optionally ``plan.json`` (the cases, conditions and estimators asked for). The numbers come
from the bags alone; a status adds only the message of a run that failed (or an estimator that was left out
of a run because it could not start), so that the cell says why it is empty. ``make compare`` is a sweep
(``sweeps/compare.yaml``): its directory is read by :mod:`heli_sweep.compare_study` (``heli-sil sweep report
DIR``), which builds the same entries from the sweep's plan, results table and kept bags.

Per (case, condition) the comparison expects:

* one *shadow run*: the paper's scheme with the truth oracle in the loop and every other estimator in shadow,
  all on the same measurements. Velocity and friction-torque errors of each estimator against plant truth,
  after the warm-up, come from it (the oracle's from its own /heli/estimate: zero by construction);
* one *loop run* per estimator (feedforward-GPI fed by it; the oracle's loop run is the shadow run, whose
  controller never reads a shadow): IAE, MSE and max |e| of e = γ − γ* for t ≥ the window start;
* one run of the *integral-reconstructor scheme* (the paper's comparison scheme): the same closed-loop numbers.

From those it writes ``compare.md`` (one table per condition, statements computed from the numbers, the
effect of the actuator lag on the closed loop per estimator, failed cells with their messages, the runs),
``compare.json`` (every number) and heat maps (:mod:`heli_analysis.compare_figures`).

The work is split by concern: :mod:`heli_analysis.compare_runs` (conditions, run directories and their loading),
:mod:`heli_analysis.compare_cells` (the numbers of every cell), :mod:`heli_analysis.compare_verdicts` (the
statements: rankings, CNN vs reconstructor, actuator-lag verdicts), :mod:`heli_analysis.compare_format` (number
and message formats), :mod:`heli_analysis.compare_markdown` (``compare.md``) and
:mod:`heli_analysis.compare_report` (``compare.json`` and the writing of the report). This module is the command
line and re-exports their public names.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from heli_analysis.compare_cells import (
    NOT_RUN,
    CompareOptions,
    CompareResults,
    Failure,
    FailureKey,
    Key,
    LoopCell,
    VelocityCell,
    compute_compare,
    entry_cells,
    loop_cell,
)
from heli_analysis.compare_format import (
    BRIEF_CHARS,
    FAILED,
    MESSAGE_MAX_LINES,
    MISSING,
    NOT_APPLICABLE,
    brief,
    row_label,
)
from heli_analysis.compare_markdown import (
    condition_statements,
    condition_table,
    failures_section,
    lag_section,
    render_markdown,
    runs_table,
    summary_table,
)
from heli_analysis.compare_report import (
    NUMBERS_FILE,
    REPORT_FILE,
    CompareReport,
    build_compare_report,
    results_numbers,
    write_report,
)
from heli_analysis.compare_runs import (
    BAG_DIR,
    CNN,
    CONDITIONS,
    ESTIMATOR_ORDER,
    IR_LABEL,
    IR_SCHEME,
    ORACLE,
    PLAN_FILE,
    STATUS_FILE,
    STATUS_INTERRUPTED,
    Condition,
    RunEntry,
    _read_json,
    condition_of,
    condition_title,
    entry_from_record,
    expected_steps,
    lag_pairs,
    load_compare_dir,
    load_run_dir,
)
from heli_analysis.compare_verdicts import (
    LAG_BREAKS,
    LAG_BREAKS_MIN_RATIO,
    LAG_DEGRADES,
    LAG_SURVIVES,
    LAG_SURVIVES_MAX_RATIO,
    NOT_MEASURED,
    VERDICT_BEATS,
    VERDICT_NOT_BEATS,
    LagRow,
    Statement,
    best_loop,
    best_velocity,
    cnn_vs_reconstructor,
    lag_rows,
)
from heli_common.execution import STATUS_FAILED, STATUS_OK

__all__ = [
    # compare_runs
    "BAG_DIR",
    "CNN",
    "CONDITIONS",
    "ESTIMATOR_ORDER",
    "IR_LABEL",
    "IR_SCHEME",
    "ORACLE",
    "PLAN_FILE",
    "STATUS_FAILED",
    "STATUS_FILE",
    "STATUS_INTERRUPTED",
    "STATUS_OK",
    "Condition",
    "RunEntry",
    "condition_of",
    "condition_title",
    "entry_from_record",
    "expected_steps",
    "lag_pairs",
    "load_compare_dir",
    "load_run_dir",
    # compare_cells
    "NOT_RUN",
    "CompareOptions",
    "CompareResults",
    "Failure",
    "FailureKey",
    "Key",
    "LoopCell",
    "VelocityCell",
    "compute_compare",
    "entry_cells",
    "loop_cell",
    # compare_verdicts
    "LAG_BREAKS",
    "LAG_BREAKS_MIN_RATIO",
    "LAG_DEGRADES",
    "LAG_SURVIVES",
    "LAG_SURVIVES_MAX_RATIO",
    "NOT_MEASURED",
    "VERDICT_BEATS",
    "VERDICT_NOT_BEATS",
    "LagRow",
    "Statement",
    "best_loop",
    "best_velocity",
    "cnn_vs_reconstructor",
    "lag_rows",
    # compare_format
    "BRIEF_CHARS",
    "FAILED",
    "MESSAGE_MAX_LINES",
    "MISSING",
    "NOT_APPLICABLE",
    "brief",
    "row_label",
    # compare_markdown
    "condition_statements",
    "condition_table",
    "failures_section",
    "lag_section",
    "render_markdown",
    "runs_table",
    "summary_table",
    # compare_report
    "NUMBERS_FILE",
    "REPORT_FILE",
    "CompareReport",
    "build_compare_report",
    "results_numbers",
    "write_report",
    # this module
    "main",
]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="heli_compare", description=(__doc__ or "").splitlines()[0])
    ap.add_argument("runs_dir", type=Path, help="a directory of run directories (one per run, each with its bag)")
    ap.add_argument("--out", type=Path, default=None, help="report directory (default RUNS_DIR/report)")
    ap.add_argument("--warmup", type=float, default=None, help="velocity-error warm-up [s] (default: the plan's, 1)")
    ap.add_argument(
        "--window-start", type=float, default=None, help="closed-loop window start [s] (default: the plan's, 45)"
    )
    args = ap.parse_args(argv)
    options = None
    if args.warmup is not None or args.window_start is not None:
        plan = _read_json(args.runs_dir / PLAN_FILE)
        d = CompareOptions()
        options = CompareOptions(
            warmup_s=args.warmup if args.warmup is not None else float(plan.get("warmup_s", d.warmup_s)),
            window_start_s=args.window_start
            if args.window_start is not None
            else float(plan.get("window_start_s", d.window_start_s)),
        )
    report = build_compare_report(args.runs_dir, args.out, options)
    print(f"wrote {report.markdown_path}, {report.numbers_path.name} and {len(report.figure_paths)} figure(s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
