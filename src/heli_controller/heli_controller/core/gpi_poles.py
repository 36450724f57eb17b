"""The GPI gains of eq. (26) by their poles: a parametrisation in which every value gives a Hurwitz (33), for
tuning (docs/decisions.md#gpi-pole-parametrisation), and the check of (33) itself.

(33) is s⁴ + K3 s³ + K2 s² + K1 s + K0. Written as the product of a fast and a slow second-order factor,

    (s² + 2 ζ_f ω s + ω²) (s² + 2 ζ_s ρω s + (ρω)²),      ω > 0, 0 < ρ ≤ 1, ζ_f, ζ_s > 0,

each factor has positive coefficients, so its roots have negative real parts (a real pair for ζ ≥ 1, a
complex pair for ζ < 1): every (ω, ρ, ζ_f, ζ_s) gives a Hurwitz (33). Per axis: ``bandwidth_rad_s`` ω (the
natural frequency of the fast pair), ``slow_ratio`` ρ (the slow pair's, as a fraction of ω), ``zeta_fast``,
``zeta_slow``. Expanded (:func:`gains_from_poles`):

    K3 = a_f + a_s,  K2 = b_f + b_s + a_f a_s,  K1 = a_f b_s + a_s b_f,  K0 = b_f b_s,
    a = 2 ζ ω_pair,  b = ω_pair².

Table 1's gains have such a factorisation (:func:`poles_of`): θ's roots −0.79, −0.56, −5.33 ± 2.05j are
ω = 5.71 rad/s, ρ = 0.117, ζ_f = 0.93, ζ_s = 1.01; ψ's −0.79, −0.50, −3.20 ± 0.19j are ω = 3.21, ρ = 0.196,
ζ_f = 1.00, ζ_s = 1.03. They are the parameters' defaults, so the parametrisation at its defaults is Table 1
(to rounding). The ranges (:data:`POLE_PARAMS`) keep every gain inside the gains' own range
(:data:`heli_controller.core.controller.GAIN_RANGE`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from heli_common.paramspec import ParamSpec
from heli_controller.core.contract import Parametrisation
from heli_controller.core.gpi import PSI_GAINS_TABLE1, THETA_GAINS_TABLE1, GpiGains

PARAMETRISATION_NAME = "poles"
AXES = ("theta", "psi")
FIELDS = ("bandwidth_rad_s", "slow_ratio", "zeta_fast", "zeta_slow")
BANDWIDTH_RANGE_RAD_S = (0.5, 50.0)
SLOW_RATIO_RANGE = (0.01, 1.0)
ZETA_RANGE = (0.3, 3.0)


def unstable_roots(gains: GpiGains) -> list[complex]:
    """The roots of (33) that are not in the open left half-plane (empty: Hurwitz). The check the controller
    node applies to a live change of the gains."""
    return [complex(r) for r in np.roots(gains.characteristic_polynomial()) if not r.real < 0.0]


def roots(gains: GpiGains) -> list[complex]:
    """Every root of (33)."""
    return [complex(r) for r in np.roots(gains.characteristic_polynomial())]


def gains_from_poles(bandwidth_rad_s: float, slow_ratio: float, zeta_fast: float, zeta_slow: float) -> GpiGains:
    """The gains whose (33) is (s² + 2ζ_f ω s + ω²)(s² + 2ζ_s ρω s + (ρω)²) (module docstring)."""
    for name, value in (
        ("bandwidth_rad_s", bandwidth_rad_s),
        ("slow_ratio", slow_ratio),
        ("zeta_fast", zeta_fast),
        ("zeta_slow", zeta_slow),
    ):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"GPI poles: {name} must be finite and > 0, got {value!r}")
    if slow_ratio > 1.0:
        raise ValueError(f"GPI poles: slow_ratio must be <= 1 (the slow pair is the slower), got {slow_ratio!r}")
    w_fast, w_slow = bandwidth_rad_s, slow_ratio * bandwidth_rad_s
    a_f, b_f = 2.0 * zeta_fast * w_fast, w_fast * w_fast
    a_s, b_s = 2.0 * zeta_slow * w_slow, w_slow * w_slow
    return GpiGains(k3=a_f + a_s, k2=b_f + b_s + a_f * a_s, k1=a_f * b_s + a_s * b_f, k0=b_f * b_s)


def _pair(r1: complex, r2: complex) -> tuple[float, float]:
    """(ω, ζ) of the factor s² − (r1 + r2) s + r1 r2 of two roots (a conjugate pair or two reals)."""
    b = (r1 * r2).real
    a = -(r1 + r2).real
    w = math.sqrt(b)
    return w, a / (2.0 * w)


def poles_of(gains: GpiGains) -> dict[str, float]:
    """A factorisation of a Hurwitz (33) as :func:`gains_from_poles` takes it: its roots split into the fast and
    the slow pair (conjugates kept together, real roots paired by magnitude), as (ω, ρ, ζ_f, ζ_s). The gains of
    the result are the given ones; the parameters may differ from those the gains were made of when real roots
    can be paired in more than one way (two overdamped pairs): the same polynomial."""
    rs = roots(gains)
    if any(not r.real < 0.0 for r in rs):
        raise ValueError(f"GPI poles: (33) of {gains} is not Hurwitz (roots {rs})")
    complex_roots = sorted((r for r in rs if r.imag > 1e-12 * max(1.0, abs(r))), key=abs)
    real_roots = sorted((r.real for r in rs if abs(r.imag) <= 1e-12 * max(1.0, abs(r))), key=abs)
    pairs = [(r, r.conjugate()) for r in complex_roots]
    pairs += [(complex(real_roots[i]), complex(real_roots[i + 1])) for i in range(0, len(real_roots), 2)]
    (w1, z1), (w2, z2) = sorted(_pair(*p) for p in pairs)
    return {"bandwidth_rad_s": w2, "slow_ratio": w1 / w2, "zeta_fast": z2, "zeta_slow": z1}


TABLE1_POLES = {"theta": poles_of(THETA_GAINS_TABLE1), "psi": poles_of(PSI_GAINS_TABLE1)}
_RANGES = {
    "bandwidth_rad_s": BANDWIDTH_RANGE_RAD_S,
    "slow_ratio": SLOW_RATIO_RANGE,
    "zeta_fast": ZETA_RANGE,
    "zeta_slow": ZETA_RANGE,
}
_DESCRIPTIONS = {
    "bandwidth_rad_s": "natural frequency ω of the fast pole pair of (33) [rad/s]",
    "slow_ratio": "natural frequency of the slow pole pair of (33) / ω [-]",
    "zeta_fast": "damping ratio of the fast pole pair of (33) [-]",
    "zeta_slow": "damping ratio of the slow pole pair of (33) [-]",
}
POLE_PARAMS = tuple(
    ParamSpec(f"{axis}.{name}", TABLE1_POLES[axis][name], f"{axis}: {_DESCRIPTIONS[name]}", *_RANGES[name])
    for axis in AXES
    for name in FIELDS
)


def pole_options(values: Mapping[str, Any]) -> dict[str, float]:
    """The gain options (``theta_gains.k3`` … ``psi_gains.k0``) of pole parameters (``theta.bandwidth_rad_s``,
    …; a missing one takes its default, Table 1's)."""
    defaults = {spec.name: float(spec.default) for spec in POLE_PARAMS}  # type: ignore[arg-type]
    unknown = sorted(set(values) - set(defaults))
    if unknown:
        raise ValueError(f"GPI poles: unknown parameter(s) {unknown}; known: {sorted(defaults)}")
    merged = defaults | {k: float(v) for k, v in values.items()}
    out: dict[str, float] = {}
    for axis in AXES:
        gains = gains_from_poles(*(merged[f"{axis}.{name}"] for name in FIELDS))
        out |= {f"{axis}_gains.{k}": getattr(gains, k) for k in ("k3", "k2", "k1", "k0")}
    return out


GPI_POLES = Parametrisation(
    PARAMETRISATION_NAME,
    "the GPI gains of both axes by the poles of (33): a fast and a slow pair per axis, always Hurwitz",
    POLE_PARAMS,
    pole_options,
)
