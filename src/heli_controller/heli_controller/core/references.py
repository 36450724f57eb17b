"""References as a component of a run: what γ*(t), γ̇*(t), γ̈*(t) every controller is given.

One :class:`ReferenceSpec` per run, chosen in the scenario (``reference: {kind, ...}``) and handed to every
controller the same way (the loop evaluates it and passes the point to ``step``, :mod:`.contract`); the
evaluated points are recorded on ``/heli/tracking`` as before. Kinds:

* ``bezier`` (default) — Table 3's smooth segments (:mod:`heli_controller.core.reference`, unchanged);
* ``steps`` — piecewise constant: γ* = ``theta_rad[i]`` / ``psi_rad[i]`` from ``t_s[i]`` on (the first value
  also before ``t_s[0]``); γ̇* = γ̈* = 0;
* ``sinusoid`` — per axis γ* = offset + amplitude·sin(2π f t), with its exact derivatives;
* ``csv`` — a time series ``t_s,theta_rad,psi_rad`` (header line, then rows with increasing t): linear
  interpolation, γ̇* the slope of the segment, γ̈* = 0, held constant outside the series.
"""

from __future__ import annotations

import csv
import math
from bisect import bisect_right
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from heli_common.paramspec import ParamSpec
from heli_controller.core.reference import (
    PSI_SEGMENT_TABLE3,
    THETA_SEGMENT_TABLE3,
    BezierSegment,
    ReferenceConfig,
    ReferencePoint,
    evaluate_reference,
)

KIND_BEZIER = "bezier"
KIND_STEPS = "steps"
KIND_SINUSOID = "sinusoid"
KIND_CSV = "csv"
REFERENCE_KINDS = (KIND_BEZIER, KIND_STEPS, KIND_SINUSOID, KIND_CSV)
CSV_COLUMNS = ("t_s", "theta_rad", "psi_rad")
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Sinusoid:
    """γ*(t) = offset + amplitude·sin(2π f t)."""

    offset_rad: float = 0.0
    amplitude_rad: float = 0.0
    frequency_hz: float = 0.1

    def point(self, t_s: float) -> ReferencePoint:
        w = TWO_PI * self.frequency_hz
        s, c = math.sin(w * t_s), math.cos(w * t_s)
        return ReferencePoint(
            self.offset_rad + self.amplitude_rad * s, self.amplitude_rad * w * c, -self.amplitude_rad * w * w * s
        )


@dataclass(frozen=True)
class TimeSeries:
    """Samples (t_i, θ*_i, ψ*_i), t strictly increasing: steps (``hold``) or linear interpolation."""

    t_s: tuple[float, ...]
    theta_rad: tuple[float, ...]
    psi_rad: tuple[float, ...]
    hold: bool  # True: piecewise constant (steps); False: linear (csv)

    def __post_init__(self) -> None:
        n = len(self.t_s)
        if n < 1 or len(self.theta_rad) != n or len(self.psi_rad) != n:
            raise ValueError(
                f"reference: t_s, theta_rad, psi_rad need the same length >= 1, got {n}, "
                f"{len(self.theta_rad)}, {len(self.psi_rad)}"
            )
        for value in (*self.t_s, *self.theta_rad, *self.psi_rad):
            if not math.isfinite(value):
                raise ValueError(f"reference: values must be finite, got {value!r}")
        if any(b <= a for a, b in zip(self.t_s, self.t_s[1:], strict=False)):
            raise ValueError("reference: t_s must be strictly increasing")

    def points(self, t_s: float) -> tuple[ReferencePoint, ReferencePoint]:
        i = bisect_right(self.t_s, t_s) - 1
        if self.hold or i < 0 or i >= len(self.t_s) - 1:
            j = min(max(i, 0), len(self.t_s) - 1)
            return ReferencePoint(self.theta_rad[j], 0.0, 0.0), ReferencePoint(self.psi_rad[j], 0.0, 0.0)
        span = self.t_s[i + 1] - self.t_s[i]
        frac = (t_s - self.t_s[i]) / span
        out = []
        for values in (self.theta_rad, self.psi_rad):
            slope = (values[i + 1] - values[i]) / span
            out.append(ReferencePoint(values[i] + frac * (values[i + 1] - values[i]), slope, 0.0))
        return out[0], out[1]


def read_csv_series(path: str | Path) -> TimeSeries:
    """A ``t_s,theta_rad,psi_rad`` CSV file as a linearly interpolated :class:`TimeSeries` (ValueError naming
    the file and the line)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"reference csv {path}: cannot read: {exc}") from exc
    rows = list(csv.reader(line for line in text.splitlines() if line.strip() and not line.startswith("#")))
    if not rows or tuple(c.strip() for c in rows[0]) != CSV_COLUMNS:
        raise ValueError(f"reference csv {path}: the first line must be the header {','.join(CSV_COLUMNS)}")
    columns: list[list[float]] = [[], [], []]
    for n, row in enumerate(rows[1:], start=2):
        if len(row) != 3:
            raise ValueError(f"reference csv {path}: line {n}: expected 3 values, got {len(row)}")
        try:
            for col, value in zip(columns, row, strict=True):
                col.append(float(value))
        except ValueError as exc:
            raise ValueError(f"reference csv {path}: line {n}: {exc}") from exc
    try:
        return TimeSeries(tuple(columns[0]), tuple(columns[1]), tuple(columns[2]), hold=False)
    except ValueError as exc:
        raise ValueError(f"reference csv {path}: {exc}") from exc


@dataclass(frozen=True)
class ReferenceSpec:
    """The run's reference: a kind and that kind's settings (the others keep their defaults)."""

    kind: str = KIND_BEZIER
    bezier: ReferenceConfig = ReferenceConfig()
    steps: TimeSeries = TimeSeries((0.0,), (THETA_SEGMENT_TABLE3.start_rad,), (PSI_SEGMENT_TABLE3.start_rad,), True)
    theta_sinusoid: Sinusoid = Sinusoid(-0.25, 0.2, 0.05)
    psi_sinusoid: Sinusoid = Sinusoid(0.0, 0.2, 0.05)
    csv_path: str = ""
    _csv: TimeSeries | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.kind not in REFERENCE_KINDS:
            raise ValueError(f"reference.kind must be one of {list(REFERENCE_KINDS)}, got {self.kind!r}")
        if self.kind == KIND_CSV:
            if not self.csv_path:
                raise ValueError("reference.path: kind 'csv' needs the path of a t_s,theta_rad,psi_rad file")
            if self._csv is None:
                object.__setattr__(self, "_csv", read_csv_series(self.csv_path))

    def evaluate(self, t_s: float) -> tuple[ReferencePoint, ReferencePoint]:
        """(θ*, ψ*) at time t_s."""
        if self.kind == KIND_BEZIER:
            return evaluate_reference(self.bezier, t_s)
        if self.kind == KIND_STEPS:
            return self.steps.points(t_s)
        if self.kind == KIND_SINUSOID:
            return self.theta_sinusoid.point(t_s), self.psi_sinusoid.point(t_s)
        assert self._csv is not None
        return self._csv.points(t_s)

    def to_parameters(self) -> dict[str, Any]:
        """The controller node's ``reference.*`` ROS parameters (``from_parameters`` of it is this spec)."""
        out: dict[str, Any] = {"reference.kind": self.kind}
        for axis, seg in (("theta", self.bezier.theta), ("psi", self.bezier.psi)):
            for name in ("start_rad", "end_rad", "t_start_s", "t_end_s"):
                out[f"reference.{axis}.{name}"] = getattr(seg, name)
        out["reference.steps.t_s"] = list(self.steps.t_s)
        out["reference.steps.theta_rad"] = list(self.steps.theta_rad)
        out["reference.steps.psi_rad"] = list(self.steps.psi_rad)
        for axis, sin in (("theta", self.theta_sinusoid), ("psi", self.psi_sinusoid)):
            for name in ("offset_rad", "amplitude_rad", "frequency_hz"):
                out[f"reference.sinusoid.{axis}.{name}"] = getattr(sin, name)
        out["reference.csv.path"] = self.csv_path
        return out

    @classmethod
    def from_parameters(cls, values: dict[str, Any]) -> ReferenceSpec:
        """The spec from the ``reference.*`` parameters of :meth:`to_parameters` (ValueError naming the field)."""

        def seg(axis: str) -> BezierSegment:
            return BezierSegment(
                *(float(values[f"reference.{axis}.{n}"]) for n in ("start_rad", "end_rad", "t_start_s", "t_end_s"))
            )

        def sin(axis: str) -> Sinusoid:
            return Sinusoid(
                *(
                    float(values[f"reference.sinusoid.{axis}.{n}"])
                    for n in ("offset_rad", "amplitude_rad", "frequency_hz")
                )
            )

        steps = TimeSeries(
            tuple(float(v) for v in values["reference.steps.t_s"]),
            tuple(float(v) for v in values["reference.steps.theta_rad"]),
            tuple(float(v) for v in values["reference.steps.psi_rad"]),
            hold=True,
        )
        return cls(
            str(values["reference.kind"]),
            ReferenceConfig(seg("theta"), seg("psi")),
            steps,
            sin("theta"),
            sin("psi"),
            str(values["reference.csv.path"]),
        )


def reference_param_specs() -> list[ParamSpec]:
    """One ROS parameter per reference setting (``reference.kind``, ``reference.theta.t_start_s``, ...)."""
    specs = []
    for name, default in ReferenceSpec().to_parameters().items():
        if name == "reference.kind":
            specs.append(ParamSpec(name, default, "reference kind", choices=REFERENCE_KINDS))
        elif name == "reference.csv.path":
            specs.append(ParamSpec(name, default, "kind csv: file with columns t_s,theta_rad,psi_rad"))
        else:
            unit = "s" if name.endswith("_s") else "Hz" if name.endswith("_hz") else "rad"
            specs.append(ParamSpec(name, default, f"reference setting {name[len('reference.') :]} [{unit}]"))
    return specs


def reference_from_mapping(values: dict[str, Any] | None, where: str, base_dir: Path | None = None) -> ReferenceSpec:
    """A scenario's ``reference:`` mapping (``{kind: steps, t_s: [...], theta_rad: [...], psi_rad: [...]}``,
    ``{kind: sinusoid, theta: {offset_rad, amplitude_rad, frequency_hz}, psi: {...}}``, ``{kind: csv, path}``,
    ``{kind: bezier, theta: {start_rad, end_rad, t_start_s, t_end_s}, psi: {...}}``); a relative csv path is
    taken from ``base_dir``. ValueError naming the field."""
    values = dict(values or {})
    kind = values.pop("kind", KIND_BEZIER)
    if kind not in REFERENCE_KINDS:
        raise ValueError(f"field '{where}.kind' must be one of {list(REFERENCE_KINDS)}, got {kind!r}")
    allowed = {
        KIND_BEZIER: {"theta", "psi"},
        KIND_STEPS: {"t_s", "theta_rad", "psi_rad"},
        KIND_SINUSOID: {"theta", "psi"},
        KIND_CSV: {"path"},
    }[kind]
    unknown = sorted(set(values) - allowed)
    if unknown:
        raise ValueError(f"field '{where}': unknown key(s) {unknown} for kind {kind!r}; known: {sorted(allowed)}")
    base = ReferenceSpec()
    params = base.to_parameters() | {"reference.kind": kind}

    def number(value: Any, name: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"field '{where}.{name}' must be a finite number, got {value!r}")
        return float(value)

    if kind in (KIND_BEZIER, KIND_SINUSOID):
        names = (
            ("start_rad", "end_rad", "t_start_s", "t_end_s")
            if kind == KIND_BEZIER
            else ("offset_rad", "amplitude_rad", "frequency_hz")
        )
        prefix = "reference." if kind == KIND_BEZIER else "reference.sinusoid."
        for axis in ("theta", "psi"):
            sub = values.get(axis) or {}
            if not isinstance(sub, dict):
                raise ValueError(f"field '{where}.{axis}' must be a mapping, got {sub!r}")
            bad = sorted(set(sub) - set(names))
            if bad:
                raise ValueError(f"field '{where}.{axis}': unknown key(s) {bad}; known: {list(names)}")
            for name, value in sub.items():
                params[f"{prefix}{axis}.{name}"] = number(value, f"{axis}.{name}")
    elif kind == KIND_STEPS:
        for name in ("t_s", "theta_rad", "psi_rad"):
            seq = values.get(name)
            if not isinstance(seq, list) or not seq:
                raise ValueError(f"field '{where}.{name}' must be a non-empty list of numbers, got {seq!r}")
            params[f"reference.steps.{name}"] = [number(v, f"{name}[{i}]") for i, v in enumerate(seq)]
    else:
        path = values.get("path")
        if not isinstance(path, str) or not path:
            raise ValueError(f"field '{where}.path' must be the path of a CSV file, got {path!r}")
        full = Path(path)
        if not full.is_absolute() and base_dir is not None:
            full = base_dir / full
        params["reference.csv.path"] = str(full.resolve())
    try:
        return ReferenceSpec.from_parameters(params)
    except ValueError as exc:
        raise ValueError(f"field '{where}': {exc}") from exc
