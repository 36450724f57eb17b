"""The in-process closed loop: plant → estimator → controller → plant, one control step at a time.

This is THE reference the ROS graph must reproduce (same records, same order, same numbers). For each
sample k = 0 .. n_steps − 1:

    m   = plant.measurement()                                  # Measurement(k)
    tr  = plant.truth()                                        # PlantTruth(k)
    est = estimator.update(m, tr if estimator.needs_truth else None)   # Estimate(k)
    cmd, trk = control_step(controller, reference, m, est)     # Command(k), Tracking(k)
    record m, tr, est, cmd, trk
    plant.advance(cmd.u_theta_pwm, cmd.u_psi_pwm)             # hold Command(k) over [t_k, t_{k+1})

Nothing is reset here: the caller passes freshly built (or reset) objects, so a run can also be continued.
``estimator`` may be None for the ``integral_reconstructor`` scheme (then the record has no estimate table).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from heli_common.record import RunRecord, Table
from heli_common.signals import Command, Estimate, Measurement, PlantTruth, Tracking
from heli_controller.core.contract import LoopController, control_step
from heli_controller.core.controller import Controller
from heli_controller.core.references import ReferenceSpec
from heli_estimator.core.base import Estimator
from heli_plant.core.simulator import PlantSimulator


def run_closed_loop(
    plant: PlantSimulator,
    estimator: Estimator | None,
    controller: LoopController | Controller,
    n_steps: int,
    reference: ReferenceSpec | None = None,
) -> RunRecord:
    """Run ``n_steps`` control steps; the record holds the tables ``measurement``, ``truth``, ``estimate``
    (None when ``estimator`` is None), ``command`` and ``tracking``, each of length ``n_steps``; field names
    are those of :mod:`heli_common.signals` (= the heli_msgs fields, without ``header``). ``controller`` is a
    controller of the contract stepped against ``reference`` (:func:`control_step`), or, with ``reference``
    None, a bare :class:`Controller` with its configured Table 3 reference."""
    if n_steps < 0:
        raise ValueError(f"n_steps must be >= 0, got {n_steps}")
    measurements: list[Measurement] = []
    truths: list[PlantTruth] = []
    estimates: list[Estimate] = []
    commands: list[Command] = []
    trackings: list[Tracking] = []
    for _ in range(n_steps):
        m = plant.measurement()
        tr = plant.truth()
        est = None
        if estimator is not None:
            est = estimator.update(m, tr if estimator.needs_truth else None)
            estimates.append(est)
        if reference is None:
            assert isinstance(controller, Controller)
            cmd, trk = controller.step(m, est)
        else:
            assert not isinstance(controller, Controller)
            cmd, trk = control_step(controller, reference, m, est)
        measurements.append(m)
        truths.append(tr)
        commands.append(cmd)
        trackings.append(trk)
        plant.advance(cmd.u_theta_pwm, cmd.u_psi_pwm)
    return RunRecord(
        measurement=Table.from_records(measurements, Measurement),
        truth=Table.from_records(truths, PlantTruth),
        estimate=Table.from_records(estimates, Estimate) if estimator is not None else None,
        command=Table.from_records(commands, Command),
        tracking=Table.from_records(trackings, Tracking),
    )


def run_open_loop(plant: PlantSimulator, command: Callable[[Measurement], Command], n_steps: int) -> RunRecord:
    """Run ``n_steps`` steps with a command computed from each measurement alone (scripted excitation, the
    identification experiment): the record holds ``measurement``, ``truth`` and ``command``."""
    measurements: list[Measurement] = []
    truths: list[PlantTruth] = []
    commands: list[Command] = []
    for _ in range(n_steps):
        m = plant.measurement()
        measurements.append(m)
        truths.append(plant.truth())
        cmd = command(m)
        commands.append(cmd)
        plant.advance(cmd.u_theta_pwm, cmd.u_psi_pwm)
    return RunRecord(
        measurement=Table.from_records(measurements, Measurement),
        truth=Table.from_records(truths, PlantTruth),
        command=Table.from_records(commands, Command),
    )


def replay_estimator(estimator: Estimator, record: RunRecord, ts_s: float) -> Table:
    """Run an estimator over a record's measurements (and truth, for the oracle); returns the estimate
    table. Time is k·Ts, exactly as the nodes compute it from the step index."""
    truths: Any = iter(())
    if estimator.needs_truth and record.truth is not None:
        truths = record.truth.records(PlantTruth, ts_s)
    estimates = []
    for m in record.measurement.records(Measurement, ts_s):
        estimates.append(estimator.update(m, next(truths, None) if estimator.needs_truth else None))
    return Table.from_records(estimates, Estimate)
