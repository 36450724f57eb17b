"""Grey-box identification of eq. (6) and the rotor lag from recorded angles and applied PWM: a weighted
simulation-error (output-error) fit over several experiments at once (docs/decisions.md#identification).

    minimise  Σ_e Σ_k Σ_axis  w_axis² (y_axis,k − ŷ_axis,k(p, x0))²      subject to  lo ≤ p ≤ hi

ŷ is the plant's own RK4 simulation (:mod:`heli_sim.grey_box_sim`) driven by the applied PWM, segment by
segment (multiple shooting: each segment of ``segment_s`` has its own initial state x0 = (θ, ψ, θ̇, ψ̇),
estimated; the rotor-lag state runs through).

Variable projection: scipy's ``least_squares`` (trust-region reflective, bounds on every free parameter)
sees only the physical parameters p; inside each cost evaluation the initial states of all segments are
solved for by Gauss–Newton (4 unknowns per segment, every segment at once), and the Jacobian handed to it
is ∂r/∂p projected off the initial states' columns (Golub–Pereyra, Kaufman's form) — which makes
(JᵀJ)⁻¹ the parameters' block of the joint covariance of parameters and initial states. The Jacobian is a
finite difference computed as ONE batch of perturbed simulations: one run per free parameter plus four for
the initial states (every segment's θ, say, moved in the same run: the segments are independent).

Two passes: the first on the first :data:`PASS1_S` of every experiment from the start values (cheap), the
second on all the data from there. Weights: 1/σ per axis — σ first from the data's own roughness
(:func:`noise_sigma_guess`), then the first pass' residual RMS — so θ and ψ count by their noise.

Uncertainty: the 95 % intervals p ± 1.96 σ_p, σ_p² from (Jᵀ Σ⁻¹ J)⁻¹ with Σ each axis' residual variance
(floored at :data:`NOISE_FLOOR_RAD`, the simulation's numerical resolution, so exact angles get honest
rather than zero widths); the correlation matrix from the same. Identifiability: eq. (6) is unchanged when
every torque constant, friction, inertia and m_h (with m_h L_cm² and m_h g L_cm) is scaled by one factor, so
with m_h and L_cm both free the data cannot fix the scale: those parameters come out with a relative
half-width above 50 % and are named "not identified by this data" (a numerically singular J gives them
infinite intervals).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import savgol_filter

from heli_common.model import model_constants
from heli_common.model_file import ACTUATOR_FIELDS, MODEL_FIELDS, RigModel
from heli_common.params import HeliParams
from heli_common.sensing import ActuatorConfig
from heli_sim.grey_box_sim import segment_starts, simulate_batch

# What the fit may estimate: eq. (6)'s constants and friction, the rotor lags, and the two quantities that
# fix the torque scale (weighed and measured on a rig: fixed by default).
IDENTIFIABLE = (
    "j_eq_p_kgm2",
    "j_eq_y_kgm2",
    "k_pp",
    "k_yp",
    "k_yy",
    "k_py",
    "b_theta_nms_rad",
    "b_psi_nms_rad",
    "tau_theta_s",
    "tau_psi_s",
)
SCALE_PARAMETERS = ("m_h_kg", "l_cm_m")
FREEABLE = IDENTIFIABLE + SCALE_PARAMETERS
DEFAULT_FREE = IDENTIFIABLE
LAG_PARAMETERS = ("tau_theta_s", "tau_psi_s")
LAG_GUESS_S = 0.02  # start of a lag the start model has none of (the realistic actuator preset)
LAG_UPPER_S = 0.5
BOUND_FACTOR = 10.0  # default bounds: start/10 .. start·10, sign kept
Z95 = 1.959963984540054
NOT_IDENTIFIED_RELATIVE = 0.5  # relative half-width of the 95 % interval above which a parameter is not identified
DEFAULT_SEGMENT_S = 2.0
DEFAULT_DT_S = 1e-3
MIN_WEIGHT_SIGMA_RAD = 1e-9  # floor of the per-axis σ of the weights (exact angles: residuals ~0)
NOISE_FLOOR_RAD = 1e-9  # the residual σ never counts below this: the simulation's numerical resolution
FD_RELATIVE_STEP = 1e-6
OUTER_TOLERANCE = 1e-8  # least_squares' ftol, xtol, gtol
OUTER_TOLERANCE_PASS1 = 1e-6  # ... of the first pass (on the head of the data: only a start for the second)
PASS1_S = 30.0  # the first pass fits the first this many seconds of every experiment
SINGULAR_TOLERANCE = 1e-9  # singular values of the scaled J below this fraction of the largest: not determined
REWEIGHT_RATIO = 1.2  # re-weight (and polish) when an axis' residual RMS differs from its first guess by more
FD_STATE_STEP = 1e-6  # rad, rad/s
VELOCITY_WINDOW = 9  # Savitzky–Golay window for the initial-velocity guesses [samples]
INNER_ITERATIONS = 8  # Gauss–Newton iterations of the initial states per cost evaluation (warm-started)
INNER_TOLERANCE = 1e-9  # ... until their predicted decrease is below this fraction of the cost


class IdentificationError(ValueError):
    """The data or the settings do not allow a fit, or the fit failed: one line saying why."""


@dataclass(frozen=True)
class Experiment:
    """One recorded experiment: angles at t_k = k·Ts and the PWM applied over [t_k, t_{k+1}) (``u[k]``, the
    bag's ``Measurement(k + 1)``; the last row is unused), the rotor-lag state at t_0 (``lag0``: the PWM
    applied before t_0, i.e. the rotors at steady state) and where it came from."""

    name: str
    theta: np.ndarray
    psi: np.ndarray
    u: np.ndarray
    ts_s: float
    lag0: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        n = len(self.theta)
        if n < 2 or len(self.psi) != n or np.shape(self.u) != (n, 2):
            raise IdentificationError(f"experiment {self.name}: θ, ψ and u must have one row per sample (n >= 2)")
        if not (np.all(np.isfinite(self.theta)) and np.all(np.isfinite(self.psi)) and np.all(np.isfinite(self.u))):
            raise IdentificationError(f"experiment {self.name}: angles and PWM must be finite")

    @property
    def n(self) -> int:
        return len(self.theta)

    @property
    def y(self) -> np.ndarray:
        return np.column_stack([self.theta, self.psi])

    @property
    def duration_s(self) -> float:
        return (self.n - 1) * self.ts_s


@dataclass(frozen=True)
class FitSettings:
    """What is estimated and how: the start model (values of everything not free, starting values of what
    is), the free parameters, their bounds, the segment length and the RK4 step."""

    start: RigModel = field(default_factory=lambda: RigModel(actuators=ActuatorConfig(LAG_GUESS_S, LAG_GUESS_S)))
    free: tuple[str, ...] = DEFAULT_FREE
    bounds: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    segment_s: float = DEFAULT_SEGMENT_S
    dt_s: float = DEFAULT_DT_S
    max_nfev: int = 200
    min_fit_percent: float = 50.0  # below this on any axis of a fitting experiment the fit counts as diverged

    def __post_init__(self) -> None:
        unknown = [n for n in self.free if n not in FREEABLE]
        if unknown:
            raise IdentificationError(f"cannot free {unknown}: the free parameters are among {list(FREEABLE)}")
        if len(set(self.free)) != len(self.free):
            raise IdentificationError(f"free parameters named twice: {list(self.free)}")
        bad = [n for n in self.bounds if n not in FREEABLE]
        if bad:
            raise IdentificationError(f"bounds for {bad}: only the parameters {list(FREEABLE)} have bounds")
        for name in self.free:
            lo, hi = self.bound(name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise IdentificationError(
                    f"bounds of {name} must be finite with low < high, got [{lo:g}, {hi:g}] (a start value of 0 "
                    "needs --bound)"
                )
            value = self.start_value(name)
            if not lo <= value <= hi:
                raise IdentificationError(f"start value {name} = {value:g} is outside its bounds [{lo:g}, {hi:g}]")
        if not (self.segment_s > 0.0 and self.dt_s > 0.0):
            raise IdentificationError("segment length and RK4 step must be > 0")

    def start_value(self, name: str) -> float:
        value = self.start.values()[name]
        if name in LAG_PARAMETERS and name in self.free and value == 0.0:
            return LAG_GUESS_S
        return value

    def bound(self, name: str) -> tuple[float, float]:
        """The bounds of a parameter: given, else start/10 .. start·10 with the sign kept (a lag: 0 .. 0.5 s
        or 10× its start)."""
        if name in self.bounds:
            lo, hi = self.bounds[name]
            return float(lo), float(hi)
        value = self.start.values()[name]
        if name in LAG_PARAMETERS:
            return 0.0, max(LAG_UPPER_S, BOUND_FACTOR * value)
        a, b = value / BOUND_FACTOR, value * BOUND_FACTOR
        return (min(a, b), max(a, b)) if value != 0.0 else (-math.inf, math.inf)

    def check_fixed(self, values: Mapping[str, float]) -> None:
        """A parameter fixed outside its bounds is a mistake (one line naming it)."""
        for name, value in values.items():
            if name in FREEABLE:
                lo, hi = self.bound(name)
                if not lo <= value <= hi:
                    raise IdentificationError(f"--fix {name}={value:g} is outside its bounds [{lo:g}, {hi:g}]")


def model_from(start: RigModel, values: Mapping[str, float]) -> RigModel:
    """``start`` with some of eq. (6)'s / the actuators' parameters replaced (values by file name)."""
    model_values: dict[str, Any] = {k: float(v) for k, v in values.items() if k in MODEL_FIELDS}
    actuator_values: dict[str, Any] = {k: float(v) for k, v in values.items() if k in ACTUATOR_FIELDS}
    params = dataclasses.replace(start.params, **model_values)
    actuators = dataclasses.replace(start.actuators, **actuator_values)
    return dataclasses.replace(start, params=params, actuators=actuators)


def _vectors(params: HeliParams, actuators: ActuatorConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (
        model_constants(params),
        np.array([params.b_theta_nms_rad, params.b_psi_nms_rad]),
        np.array([actuators.tau_theta_s, actuators.tau_psi_s]),
    )


def initial_state_guess(exp: Experiment, starts: np.ndarray) -> np.ndarray:
    """(S, 4) initial states of the segments from the data: the measured angles and Savitzky–Golay
    derivatives of them (the fit refines them)."""
    window = min(VELOCITY_WINDOW, exp.n - (1 - exp.n % 2))
    if window >= 5:
        vel = np.column_stack(
            [
                savgol_filter(exp.theta, window, 2, deriv=1, delta=exp.ts_s),
                savgol_filter(exp.psi, window, 2, deriv=1, delta=exp.ts_s),
            ]
        )
    else:
        vel = np.vstack([np.diff(exp.y, axis=0) / exp.ts_s, np.zeros((1, 2))])
    return np.column_stack([exp.theta[starts], exp.psi[starts], vel[starts, 0], vel[starts, 1]])


def noise_sigma_guess(exp: Experiment) -> np.ndarray:
    """Per-axis σ of the measurement noise from the data alone: 1.4826 × the median absolute deviation of
    the angles from a smooth local fit (quadratic Savitzky–Golay over 11 samples; the median ignores the
    few samples where a PWM step bends the trajectory); a floor keeps exact angles finite."""
    window = min(11, exp.n - (1 - exp.n % 2))
    if window < 5:
        return np.ones(2)
    rough = exp.y - savgol_filter(exp.y, window, 2, axis=0)
    return np.maximum(1.4826 * np.median(np.abs(rough), axis=0), MIN_WEIGHT_SIGMA_RAD)


def fit_percent(y: np.ndarray, y_hat: np.ndarray) -> np.ndarray:
    """100·(1 − ‖y − ŷ‖/‖y − ȳ‖) per column (axis)."""
    y, y_hat = np.atleast_2d(y), np.atleast_2d(y_hat)
    err = np.linalg.norm(y - y_hat, axis=0)
    spread = np.linalg.norm(y - y.mean(axis=0), axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(spread > 0.0, 100.0 * (1.0 - err / spread), np.where(err == 0.0, 100.0, -np.inf))


def _scale(value: float, bounds: tuple[float, float]) -> float:
    """The unit of a parameter in the optimiser's vector: its start value, or a tenth of its bounds' reach."""
    return abs(value) if value != 0.0 else max(abs(bounds[0]), abs(bounds[1])) / 10.0


class _Problem:
    """The cost of one fit by variable projection: the outer vector z = p_free / scale (what
    ``least_squares`` sees), the segments' initial states solved for inside each evaluation, and the
    residuals' Jacobian with respect to z projected on the orthogonal complement of the initial states'
    columns (Golub–Pereyra, in Kaufman's form). The experiments are laid end to end: residual rows 2k, 2k + 1
    are θ, ψ of sample k of that concatenation, weighted."""

    def __init__(
        self,
        experiments: Sequence[Experiment],
        settings: FitSettings,
        free: tuple[str, ...],
        start_values: Mapping[str, float],
        weights: np.ndarray,
    ) -> None:
        self.experiments = list(experiments)
        self.settings = settings
        self.free = free
        self.start_values = dict(start_values)
        self.weights = np.asarray(weights, dtype=float)
        ts = self.experiments[0].ts_s
        n_sub = ts / settings.dt_s
        if abs(n_sub - round(n_sub)) > 1e-9 * max(1.0, n_sub):
            raise IdentificationError(f"Ts = {ts:g} s is not a whole multiple of the RK4 step {settings.dt_s:g} s")
        self.n_sub = int(round(n_sub))
        self.ts = ts
        seg = max(2, int(round(settings.segment_s / ts)))
        self.bounds = np.cumsum([0] + [e.n for e in self.experiments]).astype(np.int64)
        self.local_starts = [segment_starts(e.n, seg) for e in self.experiments]
        self.starts = np.concatenate([s + self.bounds[i] for i, s in enumerate(self.local_starts)]).astype(np.int64)
        self.segment_counts = [len(s) for s in self.local_starts]
        self.n_segments = int(self.starts.size)
        self.u = np.ascontiguousarray(np.vstack([e.u for e in self.experiments]), dtype=float)
        self.y = np.vstack([e.y for e in self.experiments])
        self.lag0 = np.array([e.lag0 for e in self.experiments], dtype=float).reshape(-1, 2)
        self.n_p = len(free)
        self.scale = np.array([_scale(start_values[n], settings.bound(n)) for n in free])
        self.m = 2 * int(self.bounds[-1])
        self.segment_first_row = 2 * self.starts
        self.segment_of_row = np.repeat(np.arange(self.n_segments), np.diff(np.append(self.segment_first_row, self.m)))
        self._x0 = np.vstack(
            [initial_state_guess(e, s) for e, s in zip(self.experiments, self.local_starts, strict=True)]
        )
        self._cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
        self._jx: np.ndarray | None = None  # the state columns (m, 4) of the last Jacobian
        self._normal_jx = np.zeros((0, 4, 4))
        self.n_sim = 0

    @property
    def n_estimated(self) -> int:
        return self.n_p + 4 * self.n_segments

    # ------------------------------------------------------------------------ vector <-> model
    def values(self, z: np.ndarray) -> dict[str, float]:
        return {n: float(z[i] * self.scale[i]) for i, n in enumerate(self.free)}

    def model(self, z: np.ndarray) -> RigModel:
        return model_from(self.settings.start, self.start_values | self.values(z))

    def z0(self) -> np.ndarray:
        return np.array([self.start_values[n] for n in self.free]) / self.scale

    def z_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.empty(self.n_p)
        hi = np.empty(self.n_p)
        for i, n in enumerate(self.free):
            a, b = self.settings.bound(n)
            lo[i], hi[i] = a / self.scale[i], b / self.scale[i]
        return lo, hi

    def per_experiment(self, rows: np.ndarray) -> list[np.ndarray]:
        """A per-sample array (n_total, ...) cut back into the experiments."""
        return [rows[a:b] for a, b in zip(self.bounds[:-1], self.bounds[1:], strict=True)]

    def states_per_experiment(self, states: np.ndarray) -> list[np.ndarray]:
        return np.split(states, np.cumsum(self.segment_counts)[:-1])

    # ------------------------------------------------------------------------ simulation
    def simulate(self, zs: Sequence[np.ndarray], states: np.ndarray, state_z: np.ndarray | None = None) -> np.ndarray:
        """Simulated angles (R, n_total, 2): one run per parameter vector of ``zs`` from the segments'
        initial states ``states`` (S, 4), and with ``state_z`` four more runs on those parameters, each with
        one component of every segment's initial state moved by :data:`FD_STATE_STEP` (the segments are
        independent, so one run gives that column for all of them)."""
        models = [self.model(z) for z in zs] + ([self.model(state_z)] * 4 if state_z is not None else [])
        rows = [_vectors(m.params, m.actuators) for m in models]
        consts, fric, tau = (np.array([r[i] for r in rows]) for i in range(3))
        n_runs = consts.shape[0]
        x0 = np.repeat(states[None], n_runs, axis=0)
        if state_z is not None:
            for c in range(4):
                x0[len(zs) + c, :, c] += FD_STATE_STEP
        out = np.empty((n_runs, self.u.shape[0], 2))
        simulate_batch(
            self.u,
            self.bounds,
            self.starts,
            x0,
            self.lag0,
            consts,
            fric,
            tau,
            self.settings.dt_s,
            self.n_sub,
            self.ts,
            out,
        )
        self.n_sim += n_runs
        return out

    def residual_of(self, sim: np.ndarray) -> np.ndarray:
        return ((sim - self.y) * self.weights).ravel()

    def _segment_sums(self, values: np.ndarray) -> np.ndarray:
        return np.add.reduceat(values, self.segment_first_row, axis=0)

    def _normal(self, jx: np.ndarray) -> np.ndarray:
        n = self._segment_sums(jx[:, :, None] * jx[:, None, :])
        return n + 1e-12 * np.trace(n, axis1=1, axis2=2)[:, None, None] * np.eye(4)

    def _state_columns(self, sims: np.ndarray, base: int, f: np.ndarray) -> np.ndarray:
        """(m, 4): each residual's derivative with respect to its segment's four initial-state components,
        from runs ``base`` .. ``base + 3`` of ``sims`` (each with one component moved by the step)."""
        return np.column_stack([(self.residual_of(sims[base + c]) - f) / FD_STATE_STEP for c in range(4)])

    def inner(self, z: np.ndarray, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The segments' initial states minimising the cost at parameters z: Gauss–Newton per segment from
        ``states`` with the state columns of the last Jacobian (chord iterations: the residuals of a short
        segment are nearly linear in its initial state, and the columns change little with p); a step that
        raises a segment's cost is undone and that segment's next step shortened. Returns (states,
        residuals)."""
        if self._jx is None:
            sims = self.simulate([z], states, z)
            f = self.residual_of(sims[0])
            if not np.all(np.isfinite(f)):
                return states, f
            self._jx = self._state_columns(sims, 1, f)
            self._normal_jx = self._normal(self._jx)
        else:
            f = self.residual_of(self.simulate([z], states)[0])
            if not np.all(np.isfinite(f)):
                return states, f
        jx, normal = self._jx, self._normal_jx
        damping = np.ones(self.n_segments)
        for _ in range(INNER_ITERATIONS):
            seg_cost = self._segment_sums(f * f)
            g = self._segment_sums(jx * f[:, None])
            step = -np.linalg.solve(normal, g[:, :, None])[:, :, 0] * damping[:, None]
            gain = -0.5 * float(np.sum(g * step))  # the Gauss–Newton model's decrease
            if gain <= INNER_TOLERANCE * max(float(np.sum(seg_cost)), 1.0):
                break
            trial = states + step
            f_t = self.residual_of(self.simulate([z], trial)[0])
            cost_t = self._segment_sums(np.where(np.isfinite(f_t), f_t * f_t, np.inf))
            better = cost_t <= seg_cost
            f = np.where(better[self.segment_of_row], f_t, f)
            states = np.where(better[:, None], trial, states)
            damping = np.where(better, np.minimum(damping * 2.0, 1.0), damping * 0.25)
        return states, f

    # ------------------------------------------------------------------------ what least_squares calls
    def _at(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = z.tobytes()
        if key not in self._cache:
            states, f = self.inner(z, self._x0)
            if np.all(np.isfinite(f)):
                self._x0 = states
            if len(self._cache) > 4:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = (states, f)
        return self._cache[key]

    def refresh(self, z: np.ndarray) -> None:
        """Forget z's evaluation and the state columns, so that the next evaluation starts at the optimum
        found for z and takes its columns there."""
        if z.tobytes() in self._cache:
            self._x0 = self._cache.pop(z.tobytes())[0]
        self._jx = None

    def residuals(self, z: np.ndarray) -> np.ndarray:
        return self._at(z)[1]

    def states(self, z: np.ndarray) -> np.ndarray:
        return self._at(z)[0]

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        """(m, n_p): the residuals' derivatives with respect to z at the optimal initial states (one batch
        of perturbed runs: one per free parameter, four for the initial states), projected off the initial
        states' columns segment by segment; the state columns are kept for the next evaluations."""
        states, f = self._at(z)
        lo, hi = self.z_bounds()
        zs, steps = [], []
        for i in range(self.n_p):
            h = FD_RELATIVE_STEP * max(abs(z[i]), 1.0)
            if z[i] + h > hi[i]:
                h = -h
            zp = z.copy()
            zp[i] += h
            zs.append(zp)
            steps.append(h)
        sims = self.simulate(zs, states, z)  # runs 0..n_p-1 the parameters, then the four state columns
        self._jx = self._state_columns(sims, self.n_p, f)
        self._normal_jx = self._normal(self._jx)
        if not self.n_p:
            return np.zeros((self.m, 0))
        jp = np.column_stack([(self.residual_of(sims[i]) - f) / h for i, h in enumerate(steps)])
        c = self._segment_sums(self._jx[:, :, None] * jp[:, None, :])  # (S, 4, n_p)
        b = np.linalg.solve(self._normal_jx, c)
        return jp - np.einsum("mc,mcp->mp", self._jx, b[self.segment_of_row])


@dataclass(frozen=True)
class FitResult:
    """What a fit found: the model, the free parameters with their standard deviations, 95 % intervals and
    correlation matrix, the simulated angles per experiment, fit % per axis, and the optimiser's account."""

    model: RigModel
    free: tuple[str, ...]
    values: Mapping[str, float]
    stddev: Mapping[str, float]
    intervals95: Mapping[str, tuple[float, float]]
    correlation: np.ndarray
    not_identified: tuple[str, ...]
    at_bound: tuple[str, ...]
    experiments: tuple[Experiment, ...]
    simulated: tuple[np.ndarray, ...]
    fit_percent: tuple[np.ndarray, ...]
    sigma: np.ndarray  # per-axis residual RMS [rad] (the weights' σ)
    s2: float
    n_residuals: int
    n_estimated: int
    nfev: int
    njev: int
    n_simulations: int
    status: int
    message: str
    segment_starts: tuple[np.ndarray, ...]
    initial_states: tuple[np.ndarray, ...]
    singular: bool = False

    def relative_halfwidth(self, name: str) -> float:
        v = self.values[name]
        return Z95 * self.stddev[name] / abs(v) if v != 0.0 else math.inf

    def residuals(self, e: int) -> np.ndarray:
        return self.experiments[e].y - self.simulated[e]


def _covariance(jac: np.ndarray, s2: float) -> tuple[np.ndarray, bool]:
    """s² (JᵀJ)⁻¹ of the projected Jacobian (= the parameters' block of the covariance of parameters and
    initial states together), through the SVD of the column-scaled J; a direction with a singular value
    below 1e-9 of the largest (cond(JᵀJ) > 1e18) is not determined by the data: every parameter it involves
    gets infinite variance. Returns (covariance, singular)."""
    n = jac.shape[1]
    d = np.linalg.norm(jac, axis=0)
    d = np.where(d > 0.0, d, 1.0)
    _, s, vt = np.linalg.svd(jac / d, full_matrices=False)
    good = s > SINGULAR_TOLERANCE * s[0] if s.size else np.zeros(0, dtype=bool)
    inv = (vt[good].T / s[good] ** 2) @ vt[good]
    cov = s2 * inv / np.outer(d, d)
    singular = not bool(np.all(good)) or len(s) < n
    if singular:
        touched = np.any(np.abs(vt[~good]) > 1e-6, axis=0) | (np.linalg.norm(jac, axis=0) == 0.0)
        cov[touched, :] = np.inf
        cov[:, touched] = np.inf
        cov[touched, touched] = np.inf
    return cov, singular


def _correlation(jac: np.ndarray) -> np.ndarray:
    """The parameters' correlation matrix from (JᵀJ)⁻¹ — regularised by 1e-12 of its scale, so that the
    directions the data cannot fix show up as correlations of ±1 rather than NaN."""
    d = np.linalg.norm(jac, axis=0)
    d = np.where(d > 0.0, d, 1.0)
    a = (jac / d).T @ (jac / d)
    inv = np.linalg.inv(a + 1e-12 * np.eye(a.shape[0]))
    sd = np.sqrt(np.diag(inv))
    corr = inv / np.outer(sd, sd)
    np.fill_diagonal(corr, 1.0)
    return corr


Progress = Callable[[int, float], None]


def _solve(
    problem: _Problem,
    settings: FitSettings,
    progress: Progress | None,
    z0: np.ndarray | None = None,
    tolerance: float = 1e-8,
    done_before: int = 0,
) -> Any:
    lo, hi = problem.z_bounds()
    z0 = np.clip(problem.z0() if z0 is None else z0, lo, hi)
    f0 = problem.residuals(z0)
    if not np.all(np.isfinite(f0)):
        raise IdentificationError("the fit diverged: the simulation at the start values is not finite")
    if not problem.n_p:
        return None

    def fun(z: np.ndarray) -> np.ndarray:
        f = problem.residuals(z)
        if progress is not None:
            progress(done_before + problem.n_sim, 0.5 * float(f @ f) if np.all(np.isfinite(f)) else math.inf)
        return f

    return least_squares(
        fun,
        z0,
        jac=problem.jacobian,
        bounds=(lo, hi),
        method="trf",
        x_scale="jac",
        ftol=tolerance,
        xtol=tolerance,
        gtol=tolerance,
        max_nfev=settings.max_nfev,
    )


def fit(
    experiments: Sequence[Experiment],
    settings: FitSettings | None = None,
    fixed: Mapping[str, float] | None = None,
    progress: Progress | None = None,
) -> FitResult:
    """Fit the free parameters of ``settings`` (``fixed`` values replace the start model's and are not
    free) to ``experiments`` (all of one Ts). Raises :class:`IdentificationError` (one line) when the data
    or settings do not allow a fit or the fit diverges."""
    settings = settings or FitSettings()
    fixed = dict(fixed or {})
    settings.check_fixed(fixed)
    _check_experiments(experiments)
    free = tuple(n for n in settings.free if n not in fixed)
    if not free:
        raise IdentificationError("nothing to fit: every parameter is fixed")
    start = settings.start.with_values(fixed, "the fixed values") if fixed else settings.start
    settings = dataclasses.replace(settings, start=start)
    start_values = {n: settings.start_value(n) for n in FREEABLE}
    # Pass 1 on the first PASS1_S of every experiment (cheap, from the start values, weights from the data's
    # own noise estimate), pass 2 on everything from there, weighted by pass 1's residual RMS per axis.
    first = [_head(e, PASS1_S) for e in experiments]
    sigma = np.max([noise_sigma_guess(e) for e in first], axis=0)
    z = None
    nfev = njev = n_sim = 0
    whole = all(a.n == b.n for a, b in zip(first, experiments, strict=True))
    passes = [(first, OUTER_TOLERANCE if whole else OUTER_TOLERANCE_PASS1), (list(experiments), OUTER_TOLERANCE)]
    for i, (data, tol) in enumerate(passes):
        problem = _Problem(data, settings, free, start_values, 1.0 / sigma)
        result = _solve(problem, settings, progress, z, tol, n_sim)
        nfev, njev, n_sim = nfev + result.nfev, njev + (result.njev or 0), n_sim + problem.n_sim
        z = result.x
        raw = _raw_residuals(problem, z)
        new_sigma = np.maximum(np.sqrt(np.mean(raw * raw, axis=0)), MIN_WEIGHT_SIGMA_RAD)
        if i == 0 and whole and np.max(np.abs(np.log(new_sigma / sigma))) <= math.log(REWEIGHT_RATIO):
            break  # the whole data in pass 1 already, weighted as its residuals say: no second pass
        sigma = new_sigma
    if result.status == 0:
        raise IdentificationError(
            f"the fit did not converge within {settings.max_nfev} evaluations (cost {result.cost:.4g}); "
            "a longer or richer experiment, or closer start values, may help"
        )
    problem.n_sim = n_sim
    assert z is not None
    return _summarise(problem, z, sigma, nfev, njev, int(result.status), str(result.message), settings)


def _head(exp: Experiment, duration_s: float) -> Experiment:
    """The first ``duration_s`` of an experiment (all of it when it is not 1.5 times longer)."""
    n = int(round(duration_s / exp.ts_s)) + 1
    if exp.n < 1.5 * n:
        return exp
    return dataclasses.replace(exp, theta=exp.theta[:n], psi=exp.psi[:n], u=exp.u[:n])


def _check_experiments(experiments: Sequence[Experiment]) -> None:
    if not experiments:
        raise IdentificationError("no experiment to fit")
    ts = experiments[0].ts_s
    for exp in experiments[1:]:
        if abs(exp.ts_s - ts) > 1e-9 * ts:
            raise IdentificationError(
                f"experiment {exp.name} has Ts = {exp.ts_s:g} s, {experiments[0].name} {ts:g} s: one rig, one Ts"
            )


def _raw_residuals(problem: _Problem, z: np.ndarray) -> np.ndarray:
    """(Σn, 2) unweighted residuals y − ŷ at z."""
    return (problem.residuals(z) / np.tile(problem.weights, problem.m // 2)).reshape(-1, 2)


def _summarise(
    problem: _Problem,
    z: np.ndarray,
    sigma: np.ndarray,
    nfev: int,
    njev: int,
    status: int,
    message: str,
    settings: FitSettings,
    check_fit: bool = True,
) -> FitResult:
    problem.refresh(z)
    x0 = problem.states(z)
    simulated = tuple(problem.per_experiment(problem.simulate([z], x0)[0]))
    experiments = problem.experiments
    fits = tuple(fit_percent(e.y, s) for e, s in zip(experiments, simulated, strict=True))
    worst = min(float(np.min(f)) for f in fits)
    if check_fit and (not math.isfinite(worst) or worst < settings.min_fit_percent):
        raise IdentificationError(
            f"the fit diverged: fit {worst:.1f} % on the worst axis (below {settings.min_fit_percent:g} %); "
            "check the bags (case 1, φ ≡ 0; the input is the applied PWM) or start closer (--initial)"
        )
    f = problem.residuals(z)
    dof = max(problem.m - problem.n_estimated, 1)
    s2 = float(f @ f) / dof
    # The noise of each axis: its residual variance (degrees of freedom shared evenly), floored at the
    # simulation's numerical resolution; the covariance is (Jᵀ Σ⁻¹ J)⁻¹ with it.
    raw = (f / np.tile(problem.weights, problem.m // 2)).reshape(-1, 2)
    noise = np.maximum(np.sqrt(np.sum(raw * raw, axis=0) / (0.5 * dof)), NOISE_FLOOR_RAD)
    values = problem.values(z)
    if problem.n_p:
        jac = problem.jacobian(z) * np.tile(1.0 / (noise * problem.weights), problem.m // 2)[:, None]
        cov, singular = _covariance(jac, 1.0)
        corr = _correlation(jac)
    else:
        cov, singular, corr = np.zeros((0, 0)), False, np.zeros((0, 0))
    sd = {n: float(math.sqrt(cov[i, i])) if math.isfinite(cov[i, i]) else math.inf for i, n in enumerate(problem.free)}
    intervals = {n: (values[n] - Z95 * sd[n], values[n] + Z95 * sd[n]) for n in problem.free if math.isfinite(sd[n])}
    not_identified = tuple(
        n for n in problem.free if not math.isfinite(sd[n]) or Z95 * sd[n] > NOT_IDENTIFIED_RELATIVE * abs(values[n])
    )
    lo, hi = problem.z_bounds()
    at_bound = tuple(
        n for i, n in enumerate(problem.free) if min(z[i] - lo[i], hi[i] - z[i]) <= 1e-6 * max(abs(z[i]), 1.0)
    )
    return FitResult(
        model=problem.model(z),
        free=problem.free,
        values=values,
        stddev=sd,
        intervals95=intervals,
        correlation=corr,
        not_identified=not_identified,
        at_bound=at_bound,
        experiments=tuple(experiments),
        simulated=simulated,
        fit_percent=fits,
        sigma=noise,
        s2=s2,
        n_residuals=problem.m,
        n_estimated=problem.n_estimated,
        nfev=nfev,
        njev=njev,
        n_simulations=problem.n_sim,
        status=status,
        message=message,
        segment_starts=tuple(problem.local_starts),
        initial_states=tuple(problem.states_per_experiment(x0)),
        singular=singular,
    )


def validate(model: RigModel, experiments: Sequence[Experiment], settings: FitSettings | None = None) -> FitResult:
    """Held-out experiments under a fitted model: its parameters fixed, only the segments' initial states
    estimated (as MATLAB's ``compare`` estimates initial conditions); the result's fit % is the model's."""
    _check_experiments(experiments)
    settings = dataclasses.replace(settings or FitSettings(), start=model, free=(), bounds={})
    start_values = {n: model.values()[n] for n in FREEABLE}
    sigma = np.max([noise_sigma_guess(e) for e in experiments], axis=0)
    problem = _Problem(experiments, settings, (), start_values, 1.0 / sigma)
    z = problem.z0()
    _solve(problem, settings, None, z)
    raw = _raw_residuals(problem, z)
    new_sigma = np.sqrt(np.mean(raw * raw, axis=0))
    return _summarise(problem, z, new_sigma, 1, 0, 1, "initial states only", settings, check_fit=False)
