"""heli-sil sweeps: many runs from one sweep file, run into a resumable sweep directory, with statistics and a
report. The modules, bottom up (none imports one above it):

* the sweep file: :mod:`heli_sweep.spec` (axes, seeds, keep; every point resolved, validated, with its ids), its
  report section :mod:`heli_sweep.report_settings`;
* the directory: :mod:`heli_sweep.table` (the crash-safe results table), :mod:`heli_sweep.directory` (file
  names, sweep file and plan, rows, trajectories);
* the work: :mod:`heli_sweep.tasks` (batched and in-process runs), :mod:`heli_sweep.graph_tasks` (ROS graph
  runs through the installed graph backend), :mod:`heli_sweep.planning` (tasks from pending runs),
  :mod:`heli_sweep.executors` (local pool, Dask), :mod:`heli_sweep.failures` (what stops a sweep),
  :mod:`heli_sweep.runner` (:func:`~heli_sweep.runner.run_sweep`);
* the report: :mod:`heli_sweep.stats`, :mod:`heli_sweep.report_numbers`, :mod:`heli_sweep.report_markdown`,
  :mod:`heli_sweep.report_figures`, :mod:`heli_sweep.report`; the estimator comparison's report
  :mod:`heli_sweep.compare_study`; a study's generated block of docs/studies.md :mod:`heli_sweep.readme`.

Command line: ``python -m heli_sweep`` (:mod:`heli_sweep.cli`)."""
