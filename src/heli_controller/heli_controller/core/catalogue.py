"""The catalogue of controllers a run can name: the built-ins, listed explicitly, and third-party controllers
discovered through the Python entry-point group ``heli_sil.controllers`` (as estimators are found through
``heli_sil.estimators``, :mod:`heli_estimator.core.registry`).

A third-party package declares, in its ``pyproject.toml``::

    [project.entry-points."heli_sil.controllers"]
    my_controller = "my_package.controller:ENTRY"

where ``ENTRY`` is a :class:`~heli_controller.core.contract.ControllerEntry` (or a callable returning one)
whose ``name`` is the entry point's name. After ``pip install``, ``--controller my_controller`` works in the
graph and in process (docs/controllers.md#adding-a-controller-without-editing-this-repository); the
batched sweep backend runs it in process.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from importlib import metadata
from typing import Any

from heli_common.plugins import discover_entries, lookup_entry
from heli_common.schemes import SCHEME_FEEDFORWARD_ESTIMATES, SCHEME_INTEGRAL_RECONSTRUCTOR
from heli_controller.core.contract import ControllerEntry, ControllerSetup, LoopController
from heli_controller.core.gpi_poles import GPI_POLES
from heli_controller.core.gpi_schemes import gpi_option_specs, make_feedforward_estimates, make_integral_reconstructor
from heli_controller.core.lqr import LQR_OPTIONS, make_lqr
from heli_controller.core.pid import PID_OPTIONS, make_pid

ENTRY_POINT_GROUP = "heli_sil.controllers"

BUILTIN_CONTROLLERS: dict[str, ControllerEntry] = {
    entry.name: entry
    for entry in (
        ControllerEntry(
            SCHEME_FEEDFORWARD_ESTIMATES,
            make_feedforward_estimates,
            "the paper's scheme: feedforward (25) + GPI (26) fed by an estimator's friction and velocities",
            reads_estimate=True,
            options=gpi_option_specs(SCHEME_FEEDFORWARD_ESTIMATES),
            batched=True,
            parametrisations=(GPI_POLES,),
        ),
        ControllerEntry(
            SCHEME_INTEGRAL_RECONSTRUCTOR,
            make_integral_reconstructor,
            "Section V's comparison scheme: GPI (26) with the integral reconstructor's velocities",
            reads_estimate=False,
            options=gpi_option_specs(SCHEME_INTEGRAL_RECONSTRUCTOR),
            batched=True,
            parametrisations=(GPI_POLES,),
        ),
        ControllerEntry(
            "pid",
            make_pid,
            "per-axis PID, gravity-compensation feedforward, conditional-integration anti-windup",
            reads_estimate=True,
            options=PID_OPTIONS,
            batched=True,
        ),
        ControllerEntry(
            "lqr",
            make_lqr,
            "discrete LQR with integral action, linearised about the reference, gain-scheduled on θ*",
            reads_estimate=True,
            options=LQR_OPTIONS,
            batched=True,
        ),
    )
}


class ControllerPluginError(RuntimeError):
    """A third-party controller entry point could not be loaded or is malformed; the message names it."""


def discover_plugins(entry_points: Iterable[metadata.EntryPoint] | None = None) -> dict[str, ControllerEntry]:
    """Third-party controllers of :data:`ENTRY_POINT_GROUP` (installed distributions unless given)."""
    return discover_entries(
        ENTRY_POINT_GROUP, BUILTIN_CONTROLLERS, ControllerEntry, "controller", ControllerPluginError, entry_points
    )


def known_controllers() -> dict[str, ControllerEntry]:
    """Built-in and third-party controllers by name."""
    return BUILTIN_CONTROLLERS | discover_plugins()


def controller_entry(name: str) -> ControllerEntry:
    """The entry of a named controller; an unknown name is a ValueError listing the known ones."""
    return lookup_entry(name, BUILTIN_CONTROLLERS, discover_plugins, "controller")


def make_controller(name: str, setup: ControllerSetup, options: Mapping[str, Any] | None = None) -> LoopController:
    """Build a controller by name with its options (validated against the entry's option specs)."""
    return controller_entry(name).build(setup, options)
