"""GPI (26) and its discretisation: Hurwitz polynomial (33) with Table 1 gains, decay rate of the discrete
loop on a pure double integrator, integrator arithmetic and the anti-windup's freeze — all through
:func:`heli_controller.core.kernels.feedforward_gpi_step`, the step every engine runs."""

import math

import numpy as np
import pytest

from heli_common.params import HeliParams
from heli_controller.core.gpi import PSI_GAINS_TABLE1, THETA_GAINS_TABLE1, GpiGains
from heli_controller.core.kernels import feedforward_gpi_step

TS_S = 0.01
GAINS = {"theta": THETA_GAINS_TABLE1, "psi": PSI_GAINS_TABLE1}
# Table 1 with the pitch signs corrected (docs/decisions.md#table-1-pole-signs): roots of (33).
EXPECTED_ROOTS = {
    "theta": [-0.78, -0.56, -5.32 + 2.05j, -5.32 - 2.05j],
    "psi": [-0.5, -0.78, -3.2 + 0.2j, -3.2 - 0.2j],
}
ROOT_TOLERANCE = 0.02


def _sorted(roots):
    return sorted(np.asarray(roots, dtype=complex), key=lambda z: (z.real, z.imag))


@pytest.mark.parametrize("axis", ["theta", "psi"])
def test_characteristic_polynomial_is_hurwitz_with_table1_roots(axis):
    roots = np.roots(GAINS[axis].characteristic_polynomial())
    assert np.all(roots.real < 0.0)
    assert np.allclose(_sorted(roots), _sorted(EXPECTED_ROOTS[axis]), atol=ROOT_TOLERANCE)


CONSTANTS = HeliParams().constants
UNLIMITED = (-math.inf, math.inf)


def _gpi_step(
    gains: GpiGains,
    ts: float,
    i1: float,
    i2: float,
    e: float,
    e_dot: float,
    acc: float = 0.0,
    limits: tuple[float, float] = UNLIMITED,
    anti_windup: bool = False,
) -> tuple[float, float, float, float]:
    """One sample of the pitch axis of :func:`feedforward_gpi_step` with ``gains``, reference θ* = 0 (so
    e = θ, ê̇ = the estimated velocity, γ̈* = ``acc``), the yaw axis at rest: (V, U unsat, I1 next, I2 next)."""
    g, p = gains, PSI_GAINS_TABLE1
    out = feedforward_gpi_step(
        CONSTANTS, ts, g.k3, g.k2, g.k1, g.k0, p.k3, p.k2, p.k1, p.k0, *limits, *UNLIMITED, anti_windup, True,
        i1, i2, 0.0, 0.0, e, 0.0, 0.0, 0.0, acc, 0.0, 0.0, 0.0, e_dot, 0.0, 0.0, 0.0,
    )  # fmt: skip
    return out[2], out[4], out[8], out[9]


def _double_integrator_step(
    gains: GpiGains, ts: float, y: float, y_dot: float, i1: float, i2: float
) -> tuple[float, float, float, float]:
    """One control step of ÿ = V with V held (exact ZOH), reference ≡ 0, exact velocity: (y, ẏ, I1, I2)."""
    v, _, i1, i2 = _gpi_step(gains, ts, i1, i2, y, y_dot)
    return y + ts * y_dot + 0.5 * ts**2 * v, y_dot + ts * v, i1, i2


def _equivalent_continuous_roots(gains: GpiGains, ts_s: float) -> np.ndarray:
    """ln(z)/Ts for the eigenvalues z of the loop's (linear) one-step map on the state (y, ẏ, I1, I2),
    the map being built column by column from the code under test."""
    cols = [_double_integrator_step(gains, ts_s, *basis) for basis in np.eye(4)]
    z = np.linalg.eigvals(np.array(cols).T)
    return np.log(z.astype(complex)) / ts_s


# The sampled loop (V held over Ts) acts roughly like a Ts/2 delay: the equivalent characteristic
# polynomial differs from (33) by O(Ts) — measured ≈ 6.5 % at 10 ms and ≈ 0.6 % at 1 ms. (Roots are not
# compared one by one: ψ's pair −3.20 ± 0.19j is nearly double, so an O(Ts) coefficient change splits it
# by O(√Ts); the coefficients are the well-conditioned quantity.)
COEFFICIENT_TOLERANCE = {0.01: 0.08, 0.001: 0.01}


@pytest.mark.parametrize("ts_s", sorted(COEFFICIENT_TOLERANCE))
@pytest.mark.parametrize("axis", ["theta", "psi"])
def test_discrete_loop_matches_polynomial_33_to_first_order_in_ts(axis, ts_s):
    s_equiv = _equivalent_continuous_roots(GAINS[axis], ts_s)
    assert np.all(s_equiv.real < 0.0)
    coeffs = np.poly(s_equiv).real
    designed = np.array(GAINS[axis].characteristic_polynomial())
    assert np.allclose(coeffs, designed, rtol=COEFFICIENT_TOLERANCE[ts_s], atol=0.0)


@pytest.mark.parametrize("axis", ["theta", "psi"])
def test_discrete_loop_dominant_root_close_to_design(axis):
    s_equiv = _equivalent_continuous_roots(GAINS[axis], TS_S)
    s_dom = max(np.roots(GAINS[axis].characteristic_polynomial()).real)
    assert max(s_equiv.real) == pytest.approx(s_dom, rel=0.03)


@pytest.mark.parametrize("axis", ["theta", "psi"])
def test_error_decays_at_dominant_root_rate(axis):
    """Simulate the discrete GPI loop on ÿ = V from e(0) = 1. The error is a sum of modes exp(s_i t); the
    dominant (slowest) root is real, and by t = 30 s the next mode is down by exp(−Δσ·30) < 1e-2 relative
    to it (Δσ ≈ 0.22 s⁻¹ for θ, 0.29 s⁻¹ for ψ), so the log-slope of |e| over [30, 40] s must equal
    Re(s_dominant) — within 3 % (mode leakage plus the O(Ts) discretisation shift)."""
    gains = GAINS[axis]
    s_dom = max(np.roots(gains.characteristic_polynomial()).real)
    state = (1.0, 0.0, 0.0, 0.0)  # y, ẏ, I1, I2
    t1_step, t2_step = 3000, 4000
    samples = {}
    for k in range(t2_step + 1):
        if k in (t1_step, t2_step):
            samples[k] = state[0]
        state = _double_integrator_step(gains, TS_S, *state)
    slope = np.log(abs(samples[t2_step]) / abs(samples[t1_step])) / ((t2_step - t1_step) * TS_S)
    assert slope == pytest.approx(s_dom, rel=0.03)


def test_integrators_are_exact_zoh_of_the_sampled_error():
    e = 0.3
    n = 250
    i1 = i2 = 0.0
    for _ in range(n):
        _, _, i1, i2 = _gpi_step(THETA_GAINS_TABLE1, TS_S, i1, i2, e, 0.0)
    t = n * TS_S
    assert i1 == pytest.approx(e * t, rel=1e-12)
    assert i2 == pytest.approx(0.5 * e * t * t, rel=1e-12)


def test_output_uses_the_stored_integrals_and_the_update_comes_after():
    g = THETA_GAINS_TABLE1
    v, _, i1, i2 = _gpi_step(g, TS_S, 0.0, 0.0, 0.5, 0.1, acc=2.0)
    assert v == pytest.approx(2.0 - g.k3 * 0.1 - g.k2 * 0.5)  # I1 = I2 = 0 at k = 0: e_0 not in V_0
    assert (i1, i2) == pytest.approx((0.5 * TS_S, 0.5 * 0.5 * TS_S**2))
    expected = 2.0 - g.k3 * 0.1 - g.k2 * 0.5 - g.k1 * 0.5 * TS_S - g.k0 * 0.5 * 0.5 * TS_S**2
    assert _gpi_step(g, TS_S, i1, i2, 0.5, 0.1, acc=2.0)[0] == pytest.approx(expected)


def test_anti_windup_freezes_exactly_the_updates_that_push_a_saturated_command_further():
    """An update is frozen iff anti-windup is on, U is beyond a limit and the update moves U further beyond
    it — the update's effect on U measured as the next step's U with and without it."""
    g = PSI_GAINS_TABLE1
    _, _, i1, i2 = _gpi_step(g, TS_S, 0.0, 0.0, 1.0, 0.0)  # a state with I1, I2 ≠ 0
    outcomes = set()
    for e in (2.0, -2.0):
        _, u, *advanced = _gpi_step(g, TS_S, i1, i2, e, 0.0)
        effect = _gpi_step(g, TS_S, *advanced, 0.0, 0.0)[1] - _gpi_step(g, TS_S, i1, i2, 0.0, 0.0)[1]
        assert effect != 0.0
        for limits, beyond in (((u - 1.0, u + 1.0), 0.0), ((-math.inf, u - 1.0), 1.0), ((u + 1.0, math.inf), -1.0)):
            for anti_windup in (True, False):
                _, _, *nxt = _gpi_step(g, TS_S, i1, i2, e, 0.0, limits=limits, anti_windup=anti_windup)
                frozen = anti_windup and beyond * effect > 0.0
                assert nxt == ([i1, i2] if frozen else advanced), (e, limits, anti_windup)
                outcomes.add(frozen)
    assert outcomes == {True, False}


def test_nonpositive_gain_rejected():
    with pytest.raises(ValueError, match="k0"):
        GpiGains(1.0, 1.0, 1.0, 0.0)
