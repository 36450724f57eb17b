"""The in-process closed loop: plant → estimator → controller → plant, one control step at a time.

This is THE reference the ROS graph must reproduce (same records, same order, same numbers). For each
sample k = 0 .. n_steps − 1:

    m   = plant.measurement()                                  # Measurement(k)
    tr  = plant.truth()                                        # PlantTruth(k)
    est = estimator.update(m, tr if estimator.needs_truth else None)   # Estimate(k)
    cmd, trk = controller.step(m, est)                         # Command(k), Tracking(k)
    record m, tr, est, cmd, trk
    plant.advance(cmd.u_theta_pwm, cmd.u_psi_pwm)             # hold Command(k) over [t_k, t_{k+1})

Nothing is reset here: the caller passes freshly built (or reset) objects, so a run can also be continued.
``estimator`` may be None for the ``integral_reconstructor`` scheme (then ``est`` is None and no estimate
records are kept).
"""
from __future__ import annotations

from dataclasses import fields
from typing import Any

import numpy as np

from heli_common import topics
from heli_common.signals import Command, Estimate, Measurement, PlantTruth, Tracking

# Record name in the result → topic the ROS graph publishes it on (for comparing a bag to this loop).
RECORD_TOPICS = {
    "measurement": topics.MEASUREMENT,
    "truth": topics.PLANT_TRUTH,
    "estimate": topics.ESTIMATE,
    "command": topics.COMMAND,
    "tracking": topics.TRACKING,
}
RECORD_TYPES = {
    "measurement": Measurement,
    "truth": PlantTruth,
    "estimate": Estimate,
    "command": Command,
    "tracking": Tracking,
}


def run_closed_loop(plant, estimator, controller, n_steps: int) -> dict[str, dict[str, np.ndarray]]:
    """Run ``n_steps`` control steps; return ``{record: {field: array of length n_steps}}`` for the records
    ``measurement``, ``truth``, ``estimate`` (absent when ``estimator`` is None), ``command``, ``tracking``;
    field names are those of :mod:`heli_common.signals` (= the heli_msgs fields, without ``header``).

    ``plant`` is a :class:`heli_plant.core.PlantSimulator`, ``estimator`` follows
    :mod:`heli_estimator.core.base`, ``controller`` is a :class:`heli_controller.core.controller.Controller`.
    """
    if n_steps < 0:
        raise ValueError(f"n_steps must be >= 0, got {n_steps}")
    rows: dict[str, list[Any]] = {name: [] for name in RECORD_TYPES}
    if estimator is None:
        del rows["estimate"]
    for _ in range(n_steps):
        m = plant.measurement()
        tr = plant.truth()
        est = None
        if estimator is not None:
            est = estimator.update(m, tr if estimator.needs_truth else None)
            rows["estimate"].append(est)
        cmd, trk = controller.step(m, est)
        rows["measurement"].append(m)
        rows["truth"].append(tr)
        rows["command"].append(cmd)
        rows["tracking"].append(trk)
        plant.advance(cmd.u_theta_pwm, cmd.u_psi_pwm)
    return {name: _columns(RECORD_TYPES[name], records) for name, records in rows.items()}


def _columns(record_type: type, records: list[Any]) -> dict[str, np.ndarray]:
    names = [f.name for f in fields(record_type)]
    return {name: np.asarray([getattr(r, name) for r in records]) for name in names}
