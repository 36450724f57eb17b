"""The graph backend the bringup provides to the sweeps: how one point of a sweep runs through the ROS graph.

Declared as the entry point ``graph`` of the group ``heli_sil.sweep_backends`` (``bringup/setup.py``), where
``heli_sweep.graph_tasks`` finds it: the sweep runs :meth:`GraphRunCommand.command` — ``python -m
heli_bringup.run SCENARIO --out DIR --domain-id D``, this package's command line — in a process group of its
own and reads the bag at :meth:`GraphRunCommand.bag_dir`. So the sweep never imports the bringup, and the
bringup never imports the sweep (docs/decisions.md#the-sweeps-graph-backend-is-an-entry-point). Standard
library only: a sweep's runner process loads this without rclpy.
"""

from __future__ import annotations

import sys
from pathlib import Path

RUN_MODULE = "heli_bringup.run"
BAG_DIR = "bag"  # a run directory's bag (heli_bringup.supervisor: run_dir / "bag")


class GraphRunCommand:
    """One scenario file through the graph with ``heli_bringup.run`` (exit code 0 when the run completed and the
    bag holds every step; 4, ``heli_common.ros.EXIT_DISK_FULL``, for a full disk; its module docstring)."""

    def command(self, scenario_file: Path, run_dir: Path, domain_id: int) -> list[str]:
        """The command line of one run: ``scenario_file`` into the (new) ``run_dir`` on ``domain_id``."""
        return [
            sys.executable,
            "-m",
            RUN_MODULE,
            str(scenario_file),
            "--out",
            str(run_dir),
            "--domain-id",
            str(domain_id),
        ]

    def bag_dir(self, run_dir: Path) -> Path:
        """Where the bag of the run into ``run_dir`` is."""
        return Path(run_dir) / BAG_DIR


GRAPH = GraphRunCommand()
