"""``python -m heli_sweep report DIR`` (also ``sweep-report``): the study report of a sweep directory.

Writes ``DIR/report/report.md`` with PNG figures beside it and ``DIR/report/summary.json`` (every number):

* the runs: planned, finished, failed (with their errors), backends, compute time;
* per group (method × condition; ``report.group_by`` of the sweep file): median, P5–P95 and worst case of
  the IAE and MSE from the window start (45 s) of both axes and of the velocity-estimate RMSE;
* the paired comparison (``report.compare``, default CNN vs the integral-reconstructor scheme): the
  probability that A has the smaller metric than B on the same scenario and seed, with its Clopper–Pearson
  95 % interval, per condition and pooled;
* the pairwise comparison (``report.pairwise``: a list of methods, e.g. controllers): for every pair (A, B)
  of the list, P(A beats B on the same scenario and seed) on each metric and on all four at once, with its
  Clopper–Pearson 95 % interval, per condition and pooled (:func:`pairwise_comparisons`);
* box plots per group, and the robustness-degradation curve (median and P5–P95 of each metric against
  ``report.curve``, default the friction scale);
* with ``report.ratio``: per condition and method, each metric as a ratio to the reference method's (e.g. the
  truth oracle) on the same seed — median with a distribution-free 95 % interval, worst — and to a baseline
  method's, whether the targets hold, a headline table (:func:`ratio_headline`) and a figure of the median
  ratio against the ``against`` axes.

Only the runs of the directory's current plan (``plan.jsonl``) are reported.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from heli_common.command_line import parse_args, prog
from heli_sweep.compare_study import write_compare_report
from heli_sweep.directory import REPORT_DIR, REPORT_FILE, SUMMARY_FILE, load_rows
from heli_sweep.report_figures import Figures, make_figures
from heli_sweep.report_markdown import markdown
from heli_sweep.report_numbers import analyse
from heli_sweep.report_settings import VELOCITY_AGAINST, analysis_settings, velocity_against


def write_report(directory: str | Path, out: Path | None = None) -> Path:
    """Write the report of a sweep directory; returns the Markdown file. A sweep with ``report: {kind:
    compare}`` gets the estimator comparison's report (:mod:`heli_sweep.compare_study`)."""
    directory = Path(directory)
    rows, doc, planned = load_rows(directory)
    if (doc.get("report") or {}).get("kind") == "compare":
        return write_compare_report(directory, out).markdown_path
    out_dir = out or directory / REPORT_DIR
    out_dir.mkdir(parents=True, exist_ok=True)
    settings = analysis_settings(rows, doc)
    numbers = analyse(rows, settings)
    against = velocity_against(rows)
    if against:  # some bag had no plant truth (docs/decisions.md#bags-without-truth)
        numbers[VELOCITY_AGAINST] = against
    numbers["runs"] = {
        "planned": planned,
        "finished": len(rows),
        "failed": sum(1 for r in rows if r.get("status") != "ok"),
    }
    figures = (
        make_figures(numbers, rows, settings, out_dir) if any(r.get("status") == "ok" for r in rows) else Figures()
    )
    (out_dir / SUMMARY_FILE).write_text(json.dumps(numbers, indent=1, default=str) + "\n", encoding="utf-8")
    path = out_dir / REPORT_FILE
    text = markdown(numbers, rows, doc, planned, directory, figures.paths, figures.skipped)
    path.write_text(text, encoding="utf-8")
    return path


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=prog("python -m heli_sweep report"), description=__doc__.split("\n\n")[0])
    ap.add_argument("directory", type=Path, help="a sweep directory (python -m heli_sweep run ... --out DIR)")
    ap.add_argument("--out", type=Path, help="report directory (default DIR/report)")
    args = parse_args(ap, argv)
    try:
        path = write_report(args.directory, args.out)
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3
    print(path)
    return 0
