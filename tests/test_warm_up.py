"""Warm-up at construction: the controller core and every classical estimator compile/load their numba kernels
when they are built (before their node answers ~/ready), not in the run's first steps; and the throwaway steps
leave no trace (docs/decisions.md#one-model-many-engines)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from heli_common.params import HeliParams
from heli_common.signals import Measurement
from heli_estimator.core.base import warm_up
from heli_estimator.core.registry import make_estimator

TS_S = 0.01
CLASSICAL = ("backward_difference", "kalman", "levant")

# A fresh interpreter: no kernel of this process has been called yet, so "signatures present" can only come
# (the dispatchers the cores call directly: a callee loaded from the cache inside its caller gets none)
# from the constructors' warm-up. The check before construction makes the test able to fail.
_PROBE = textwrap.dedent(
    """
    from heli_common.params import HeliParams
    from heli_common.schemes import SCHEMES
    from heli_controller.core import kernels as ck
    from heli_controller.core.controller import Controller, ControllerConfig
    from heli_estimator.core import kernels as ek
    from heli_estimator.core.base import warm_up
    from heli_estimator.core.registry import make_estimator

    pairs = [
        ("controller", ck.feedforward_gpi_step, lambda: [Controller(ControllerConfig(scheme=s, ts_s=0.01),
                                                                   HeliParams()) for s in SCHEMES]),
        ("backward_difference", ek.backward_difference, None),
        ("kalman", ek.kalman_run, None),
        ("levant", ek.levant_step, None),
    ]
    for name, dispatcher, build in pairs:
        assert not dispatcher.signatures, f"{name}: kernel already called before construction"
        if build is not None:
            build()
        else:
            warm_up(make_estimator(name, ts_s=0.01, params=HeliParams()))
        assert dispatcher.signatures, f"{name}: kernel not compiled/loaded by construction"
        print(name, "warm")
    """
)


def test_construction_compiles_the_kernels_before_the_first_step() -> None:
    out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["controller", "warm", *[w for n in CLASSICAL for w in (n, "warm")]]


def _measurements(n: int) -> list[Measurement]:
    return [Measurement(k, k * TS_S, 0.9 - 0.01 * k * k, 0.002 * k, 10.0, -5.0, 0.1, -0.05) for k in range(n)]


@pytest.mark.parametrize("name", CLASSICAL)
def test_warm_up_leaves_no_trace(name: str) -> None:
    fresh = make_estimator(name, ts_s=TS_S, params=HeliParams())
    warmed = make_estimator(name, ts_s=TS_S, params=HeliParams())
    warm_up(warmed)
    for m in _measurements(8):
        assert warmed.update(m) == fresh.update(m)
