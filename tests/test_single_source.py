"""Every equation has one definition, and every engine runs it: perturb one model constant, or one equation
function, and the scalar in-process loop (the code the plant, controller and estimator nodes run, so the graph)
and the batched engine move, and move identically (bitwise). A second copy of the equation anywhere (an engine
with its own right-hand side, its own inertia, its own constants) makes its engine keep its old numbers, and
the test fails.

How the function is perturbed, numba considered: a jitted function called from another jitted function is
compiled into its caller, so monkeypatching the module attribute changes nothing. The equation test therefore
runs in a subprocess with ``NUMBA_DISABLE_JIT=1``, where ``@njit`` returns the plain Python function and
every kernel calls it through the same function object; replacing that object's ``__code__`` (with a wrapper
that calls a copy of the original and adds a constant to θ̈) changes it for every caller at once. The constant
test changes the default of ``HeliParams.m_h_kg`` (the mass in m L², m g L and J_y + m (L cos θ)²) for every
``HeliParams()`` the engines build — plant, controller and estimators alike — with the compiled kernels.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from heli_common.params import HeliParams
from heli_sim.batched import run_batch
from heli_sim.scenario import load_scenario
from heli_sim.scenario_run import run_inprocess

ROOT = Path(__file__).resolve().parents[1]
# A short, hard run: case-2 steps from 0.4 s (edges inside the run), rotor lag and slew limit, noisy delayed
# encoders, the Kalman filter in the loop (it integrates eq. (6) too) and Levant in shadow.
OVERRIDES = {
    "plant.disturbance_case": 2,
    "plant.disturbance_first_after_s": 0.4,
    "plant.disturbance_gap_min_s": 0.3,
    "plant.disturbance_gap_max_s": 0.6,
    "plant.disturbance_step_duration_min_s": 0.2,
    "plant.disturbance_step_duration_max_s": 0.5,
    "sensors": {"preset": "noisy"},
    "actuators": {"preset": "realistic"},
    "estimator": {"name": "kalman"},
    "shadow_estimators": ["levant"],
}


def _scenarios(duration_s: float, extra: dict | None = None) -> list:
    return [
        load_scenario(
            str(ROOT / "bringup/scenarios/case2_feedforward_cnn.yaml"),
            {**OVERRIDES, "seed": seed, "duration_s": duration_s, **(extra or {})},
        )
        for seed in (5, 6)
    ]


def _columns(record) -> dict[str, np.ndarray]:
    out = {}
    for topic, table in record.tables().items():
        for name, values in table.items():
            arr = np.asarray(values)
            if arr.dtype.kind in "fiub":
                out[f"{topic}.{name}"] = arr.astype(float)
    return out


def _max_diff(a, b) -> float:
    ca, cb = _columns(a), _columns(b)
    assert set(ca) == set(cb)
    return max(float(np.max(np.abs(ca[k] - cb[k]))) if ca[k].size else 0.0 for k in ca)


def _engines(duration_s: float, extra: dict | None = None) -> tuple[list, list]:
    scenarios = _scenarios(duration_s, extra)
    scalar = [run_inprocess(s.config, s.mapping()) for s in scenarios]
    batched = [r.record for r in run_batch([s.config for s in scenarios], trajectories=True)]
    return scalar, batched


@pytest.fixture(autouse=True)
def _repo_cwd(monkeypatch):
    monkeypatch.chdir(ROOT)


def test_a_perturbed_model_constant_moves_every_engine_identically(monkeypatch):
    base_scalar, base_batched = _engines(1.5)
    names = [f.name for f in fields(HeliParams)]
    defaults = list(HeliParams.__init__.__defaults__)
    defaults[names.index("m_h_kg")] = 1.10  # Table 4: 1.03 kg
    monkeypatch.setattr(HeliParams.__init__, "__defaults__", tuple(defaults))
    assert HeliParams().m_h_kg == 1.10
    scalar, batched = _engines(1.5)
    for i in range(2):
        assert _max_diff(scalar[i], base_scalar[i]) > 1e-3  # the constant matters ...
        assert _max_diff(batched[i], base_batched[i]) > 1e-3
        assert _max_diff(scalar[i], batched[i]) == 0.0  # ... and both engines see the same one


@pytest.mark.parametrize("model", ["plant.model", "nominal_model"])
def test_a_model_constant_of_the_scenario_moves_every_engine_identically(model):
    """The mass in a scenario's plant model (what both engines' plants integrate) or in its nominal model (the
    m L², m g L and inertias of the controller's feedforward and the Kalman filter's model): both engines
    move, bitwise together (docs/decisions.md#plant-and-nominal-model)."""
    base_scalar, base_batched = _engines(1.5)
    scalar, batched = _engines(1.5, {f"{model}.m_h_kg": 1.10})
    for i in range(2):
        assert _max_diff(scalar[i], base_scalar[i]) > 1e-3
        assert _max_diff(batched[i], base_batched[i]) > 1e-3
        assert _max_diff(scalar[i], batched[i]) == 0.0


PERTURB = """
import os, sys, types
import numpy as np
import heli_common.model as model

sys.path.insert(0, {tests!r})
os.chdir({root!r})
import test_single_source as t

def run():
    scalar, batched = t._engines(1.5)
    return scalar, batched

base_scalar, base_batched = run()
model._accel_original = types.FunctionType(model.accel.__code__, model.accel.__globals__, "accel_original")

def perturbed(c, b_theta, b_psi, tau_theta, tau_psi, theta, theta_dot, psi_dot):
    a, b = _accel_original(c, b_theta, b_psi, tau_theta, tau_psi, theta, theta_dot, psi_dot)
    return a + 0.25, b

model.accel.__code__ = perturbed.__code__
scalar, batched = run()
for i in range(2):
    moved_scalar = t._max_diff(scalar[i], base_scalar[i])
    moved_batched = t._max_diff(batched[i], base_batched[i])
    same = t._max_diff(scalar[i], batched[i])
    print(f"run {{i}}: scalar moved {{moved_scalar:.3g}}, batched moved {{moved_batched:.3g}}, apart {{same:.3g}}")
    assert moved_scalar > 1e-3 and moved_batched > 1e-3, (moved_scalar, moved_batched)
    assert same == 0.0, same
print("OK")
"""


def test_a_perturbed_equation_function_moves_every_engine_identically():
    """θ̈ of eq. (6) plus 0.25 rad/s² in :func:`heli_common.model.accel` (without numba, see the module
    docstring): the plant of both engines and the Kalman filter's model move, bitwise together."""
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    script = PERTURB.format(tests=str(ROOT / "tests"), root=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600, check=False
    )
    assert proc.returncode == 0 and proc.stdout.strip().endswith("OK"), proc.stdout + proc.stderr


# The eq. (6) terms, as code writes them: each may appear only in heli_common/model.py.
EQ6_TERMS = (
    "j_eq_y_kgm2 +",
    "j_eq_p_kgm2 +",
    "m_h_kg * p.l_cm_m",
    "l_cm_m**2",
    "l_cm_m ** 2",
    "cos_th * cos_th",
    "c_th * c_th",
)


def test_the_eq6_terms_are_written_once():
    offenders = []
    for path in sorted((ROOT / "src").glob("*/*/**/*.py")) + sorted((ROOT / "bringup").glob("**/*.py")):
        if path.name == "model.py" and path.parent.name == "heli_common":
            continue
        text = path.read_text(encoding="utf-8")
        ast.parse(text)  # a file that does not parse would hide nothing here
        for term in EQ6_TERMS:
            if term in text:
                offenders.append(f"{path.relative_to(ROOT)}: {term!r}")
    assert not offenders, offenders
