"""The feedforward + GPI controller of Section III, in two schemes (pure Python, no rclpy).

``feedforward_estimates`` — the paper's scheme: eq. (25) with φ = 0, the friction estimates β̂_θ, β̂_ψ and
the estimated velocities θ̇̂, ψ̇̂ (from the estimator: CNN, truth oracle, ...) in the friction and
Coriolis/centripetal terms, and the estimated velocities in ê̇ of eq. (26). With the truth oracle this is an
exact linearisation (up to the zero-order hold), θ̈ = V_θ, ψ̈ = V_ψ, and the error obeys (31)/(32).

``integral_reconstructor`` — the comparison scheme of Section V (the paper's [15]): the same GPI (26), but
ê̇ uses velocities from the integral reconstructor :class:`heli_common.reconstructor.IntegralReconstructor`
(generalised-momentum form, friction dropped; see that module), used *only* inside the GPI; the
feedforward keeps inertia·V + gravity and the coupling through K(0), with no friction and no
velocity-dependent terms (:func:`~heli_controller.core.feedforward.model_torques_nm` only). The estimate
argument of :meth:`Controller.step` is ignored in this scheme.

Saturation and anti-windup: the command is clipped to ``pwm_limits`` (default ±100 %PWM, the plant's
default saturation), and both the saturated and the unsaturated value are reported in the Command. When
``anti_windup`` is on, the integrators (I1, I2) of axis γ are not advanced at step k if U_γ(k) is
saturated *and* their update would push U_γ further into the limit — conditional integration (clamping;
Åström & Hägglund, *Advanced PID Control*, 2006, §3.5). "Further" is judged with ∂U_γ/∂V_γ of the
feedforward (:func:`~heli_controller.core.kernels.input_sensitivity`), ignoring the cross-coupling of K(0)
(|k_py k_yp| / |k_pp k_yy| ≈ 1.2 %). With Table 1 gains and the default limits the command stays far from
saturation (|U| < ~25 %PWM in every case we ran), so anti-windup is a safeguard, tested with tight limits.

Sequencing: the first measurement after :meth:`Controller.reset` may have any step; after that steps must be
consecutive (the integrators and the reconstructor assume Ts between calls), else :class:`StepSequenceError`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from heli_common.model import nominal_determinant
from heli_common.params import HeliParams, PwmLimits
from heli_common.paramspec import ParamSpec
from heli_common.reconstructor import IntegralReconstructor, ReconstructorConfig, StepSequenceError
from heli_common.schemes import SCHEME_FEEDFORWARD_ESTIMATES, SCHEME_INTEGRAL_RECONSTRUCTOR, SCHEMES
from heli_common.signals import Command, Estimate, Measurement, NonFiniteSignal, Tracking
from heli_common.timing import DEFAULT_TS_S
from heli_controller.core.contract import tracking_of
from heli_controller.core.gpi import PSI_GAINS_TABLE1, THETA_GAINS_TABLE1, GpiAxis, GpiGains
from heli_controller.core.kernels import feedforward_gpi_step
from heli_controller.core.reference import ReferenceConfig, ReferencePoint, evaluate_reference

__all__ = [
    "Controller",
    "ControllerConfig",
    "EstimateFault",
    "PwmLimits",
    "StepSequenceError",
    "SCHEME_FEEDFORWARD_ESTIMATES",
    "SCHEME_INTEGRAL_RECONSTRUCTOR",
    "SCHEMES",
]


class EstimateFault(ValueError):
    """The estimate the ``feedforward_estimates`` scheme needs is missing, for another step, or not finite."""


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the controller needs besides the plant parameters. Defaults: Tables 1 and 3."""

    scheme: str = SCHEME_FEEDFORWARD_ESTIMATES
    ts_s: float = DEFAULT_TS_S
    theta_gains: GpiGains = THETA_GAINS_TABLE1
    psi_gains: GpiGains = PSI_GAINS_TABLE1
    reference: ReferenceConfig = ReferenceConfig()
    pwm_limits: PwmLimits = PwmLimits()
    anti_windup: bool = True
    # Constants of integration of the integral reconstructor (scheme integral_reconstructor only).
    theta_dot0_rad_s: float = 0.0
    psi_dot0_rad_s: float = 0.0

    def __post_init__(self) -> None:
        if self.scheme not in SCHEMES:
            raise ValueError(f"ControllerConfig.scheme must be one of {list(SCHEMES)}, got {self.scheme!r}")
        if not (self.ts_s > 0.0 and math.isfinite(self.ts_s)):
            raise ValueError(f"ControllerConfig.ts_s must be finite and > 0, got {self.ts_s!r}")

    @property
    def needs_estimate(self) -> bool:
        """True when Command(k) needs Estimate(k) (scheme feedforward_estimates)."""
        return self.scheme == SCHEME_FEEDFORWARD_ESTIMATES

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any] | None, where: str = "controller") -> ControllerConfig:
        """Build from a scenario-file / ROS-parameter mapping. Nested dataclass fields take a nested mapping
        or dotted keys (``"theta_gains.k3"``, ``"reference.theta.t_start_s"``); only the keys given change
        (the rest keep their defaults). Unknown keys and wrongly typed values are a ``ValueError`` naming the
        field, prefixed by ``where``."""
        return _replace_from_mapping(cls(), _unflatten(dict(values or {}), where), where)

    def to_parameters(self) -> dict[str, Any]:
        """Flat ``{dotted name: value}`` of every setting (``theta_gains.k3``, ``reference.theta.t_start_s``,
        ``scheme``, ...): the controller node's ROS parameters. ``from_mapping`` of it is this config."""
        return _flatten(self)


# The gains can change during a run (the controller node swaps them in at the next step); their range is what
# the descriptor advertises and `ros2 param set` enforces: positive (a necessary condition of Hurwitz (33)),
# at most 1e7 (room for the tuner's poles up to 50 rad/s, heli_controller.core.gpi_poles; (33) itself is
# checked by the node on a live change).
LIVE_GAIN_PREFIXES = ("theta_gains.", "psi_gains.")
GAIN_RANGE = (1e-6, 1e7)


def controller_param_specs() -> list[ParamSpec]:
    """One ROS parameter per :class:`ControllerConfig` setting (dotted names), defaults of Tables 1 and 3."""
    specs = []
    for name, default in ControllerConfig().to_parameters().items():
        if name == "scheme":
            specs.append(ParamSpec(name, default, "control scheme (Sections III and V)", choices=SCHEMES))
        elif name == "ts_s":
            specs.append(ParamSpec(name, default, "control sample period Ts [s]", 1e-4, 1.0))
        elif name.startswith(LIVE_GAIN_PREFIXES):  # GPI gains: > 0 (Hurwitz necessary), changeable live
            specs.append(ParamSpec(name, default, f"ControllerConfig.{name} [{_unit(name)}]", *GAIN_RANGE, live=True))
        else:
            specs.append(ParamSpec(name, default, f"ControllerConfig.{name} [{_unit(name)}]"))
    return specs


def _unit(name: str) -> str:
    leaf = name.rsplit(".", 1)[-1]
    for suffix, unit in (("_rad_s", "rad/s"), ("_rad", "rad"), ("_s", "s"), ("_pwm", "%PWM")):
        if leaf.endswith(suffix):
            return unit
    return "-" if not leaf.startswith("k") else "GPI gain of eq. (26)"


def _flatten(instance: Any, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f in dataclasses.fields(instance):
        value = getattr(instance, f.name)
        if dataclasses.is_dataclass(value):
            out.update(_flatten(value, f"{prefix}{f.name}."))
        else:
            out[f"{prefix}{f.name}"] = value
    return out


def _unflatten(values: dict[str, Any], where: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in values.items():
        head, _, rest = str(key).partition(".")
        if not rest:
            if head in out:
                raise ValueError(f"{where}: key {head!r} given twice")
            out[head] = value
            continue
        sub = out.setdefault(head, {})
        if not isinstance(sub, dict):
            raise ValueError(f"{where}: key {key!r} conflicts with a value given for {head!r}")
        sub[rest] = value
    return {k: _unflatten(v, f"{where}.{k}") if isinstance(v, dict) else v for k, v in out.items()}


def _coerce(default: Any, value: Any, where: str) -> Any:
    if dataclasses.is_dataclass(default):
        if not isinstance(value, Mapping):
            raise ValueError(f"{where}: expected a mapping, got {value!r}")
        return _replace_from_mapping(default, dict(value), where)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"{where}: expected true/false, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"{where}: expected a finite number, got {value!r}")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ValueError(f"{where}: expected a string, got {value!r}")
        return value
    raise TypeError(f"{where}: unsupported field type {type(default).__name__}")


def _replace_from_mapping(instance: Any, values: dict[str, Any], where: str) -> Any:
    known = [f.name for f in dataclasses.fields(instance)]
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; known: {known}")
    changes = {k: _coerce(getattr(instance, k), v, f"{where}.{k}") for k, v in values.items()}
    try:
        return dataclasses.replace(instance, **changes)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from exc


def check_estimate(estimate: Estimate | None, measurement: Measurement) -> Estimate:
    """The estimate for Measurement(k), or :class:`EstimateFault`."""
    if estimate is None:
        raise EstimateFault(
            f"scheme {SCHEME_FEEDFORWARD_ESTIMATES!r} needs an estimate for step {measurement.step}, got None"
        )
    if estimate.step != measurement.step:
        raise EstimateFault(f"estimate is for step {estimate.step}, measurement for step {measurement.step}")
    try:
        estimate.check_finite()
    except NonFiniteSignal as exc:
        raise EstimateFault(f"step {measurement.step}: {exc}") from exc
    return estimate


class Controller:
    """Feedforward (25) + GPI (26). Call :meth:`step` once per sample k, in order."""

    def __init__(self, config: ControllerConfig, params: HeliParams):
        self.config = config
        self.params = params
        if nominal_determinant(params.constants) == 0.0:
            raise ZeroDivisionError("nominal input matrix K(0) is singular")
        self.theta_gpi = GpiAxis()
        self.psi_gpi = GpiAxis()
        self.reconstructor: IntegralReconstructor | None = None
        if config.scheme == SCHEME_INTEGRAL_RECONSTRUCTOR:
            self.reconstructor = IntegralReconstructor(
                params,
                ReconstructorConfig(
                    ts_s=config.ts_s, theta_dot0_rad_s=config.theta_dot0_rad_s, psi_dot0_rad_s=config.psi_dot0_rad_s
                ),
            )
        self._warm_up()
        self.reset()

    def _warm_up(self) -> None:
        """One throwaway step (step 0, the rig at rest at zero; undone by :meth:`reset`): the compiled kernels'
        JIT load (1-4 s under load) happens when the controller is built, before its node reports ready, not
        in the run's first step (where it also delays any stop by as much), like the plant node's."""
        self.reset()
        measurement = Measurement(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self.step(measurement, Estimate(0, 0.0, 0.0, 0.0, 0.0, 0.0, "warm-up"))

    def reset(self) -> None:
        self.theta_gpi.reset()
        self.psi_gpi.reset()
        if self.reconstructor is not None:
            self.reconstructor.reset()
        self._last_step: int | None = None
        self.velocity_used_rad_s = (0.0, 0.0)  # (θ̇, ψ̇) that entered ê̇ at the last step, for inspection

    def step(self, measurement: Measurement, estimate: Estimate | None) -> tuple[Command, Tracking]:
        """Command(k) and Tracking(k) from Measurement(k) (and Estimate(k) in scheme feedforward_estimates)."""
        ref_theta, ref_psi = evaluate_reference(self.config.reference, measurement.t_s)
        command = self.step_at(measurement, estimate, ref_theta, ref_psi)
        return command, tracking_of(measurement, (ref_theta, ref_psi))

    def step_at(
        self, measurement: Measurement, estimate: Estimate | None, ref_theta: ReferencePoint, ref_psi: ReferencePoint
    ) -> Command:
        """Command(k) for a reference point given by the caller (the controller contract,
        :mod:`heli_controller.core.contract`): :func:`~heli_controller.core.kernels.feedforward_gpi_step` with
        this config's gains and limits (read every step) and the state of the two :class:`GpiAxis`;
        :meth:`step` is this with the configured Table 3 reference."""
        measurement.check_finite()
        self._check_sequence(measurement)
        cfg = self.config
        if self.reconstructor is not None:
            theta_dot, psi_dot = self.reconstructor.update(measurement)
            beta_theta = beta_psi = 0.0
        else:
            est = check_estimate(estimate, measurement)
            beta_theta, beta_psi = est.beta_theta_nm, est.beta_psi_nm
            theta_dot, psi_dot = est.theta_dot_rad_s, est.psi_dot_rad_s
        self.velocity_used_rad_s = (theta_dot, psi_dot)
        g_th, g_ps, lim = cfg.theta_gains, cfg.psi_gains, cfg.pwm_limits
        th, ps = self.theta_gpi, self.psi_gpi
        (u_theta, u_psi, v_theta, v_psi, u_theta_unsat, u_psi_unsat, e_theta, e_psi, *integrators) = (
            feedforward_gpi_step(
                self.params.constants,
                cfg.ts_s,
                g_th.k3,
                g_th.k2,
                g_th.k1,
                g_th.k0,
                g_ps.k3,
                g_ps.k2,
                g_ps.k1,
                g_ps.k0,
                lim.u_theta_min_pwm,
                lim.u_theta_max_pwm,
                lim.u_psi_min_pwm,
                lim.u_psi_max_pwm,
                cfg.anti_windup,
                self.reconstructor is None,
                th.integral_rad_s,
                th.double_integral_rad_s2,
                ps.integral_rad_s,
                ps.double_integral_rad_s2,
                measurement.theta_rad,
                measurement.psi_rad,
                ref_theta.pos_rad,
                ref_theta.vel_rad_s,
                ref_theta.acc_rad_s2,
                ref_psi.pos_rad,
                ref_psi.vel_rad_s,
                ref_psi.acc_rad_s2,
                theta_dot,
                psi_dot,
                beta_theta,
                beta_psi,
            )
        )
        th.integral_rad_s, th.double_integral_rad_s2, ps.integral_rad_s, ps.double_integral_rad_s2 = integrators
        command = Command(measurement.step, measurement.t_s, u_theta, u_psi, v_theta, v_psi, u_theta_unsat, u_psi_unsat)
        command.check_finite()
        return command

    def _check_sequence(self, measurement: Measurement) -> None:
        if self._last_step is not None and measurement.step != self._last_step + 1:
            raise StepSequenceError(
                f"controller: got step {measurement.step} after step {self._last_step} (need consecutive steps)"
            )
        self._last_step = measurement.step
