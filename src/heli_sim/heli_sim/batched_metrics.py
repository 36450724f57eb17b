"""The metrics of a run, written once over a run axis: streamed from the steps of N runs (memory independent
of the run length), and called with N = 1 by :mod:`heli_analysis.metrics` and the report's bag path
(docs/decisions.md#metric-windows, #one-model-many-engines):

* tracking, e = γ − γ*, per axis: IE = ∫e dt, IAE = ∫|e| dt, MSE = mean(e²) over the whole run and from
  ``window_start_s`` (45 s) on (the rectangle rule of the sampled loop: each sample weighs Ts), and max |e|
  from the window start;
* velocity estimates against plant truth after ``velocity_warmup_s`` (1 s): RMSE, max |error|, mean error;
  the convergence time (|error| < ``convergence_tolerance_rad_s`` for every later sample); the RMSE of the
  friction torque β̂ against the true friction — for the velocities the loop used (the estimator's in the
  paper's scheme, the integral reconstructor's in the comparison scheme) and for every shadow estimator;
* PWM: max |U| and the fraction of samples at a limit (``pwm_limit``).

:class:`MetricsAccumulator` buffers ``chunk`` steps of every signal as (chunk, N) arrays and reduces each
chunk, so a sweep keeps a few megabytes per batch whatever its length. :func:`metrics_from_arrays` feeds
whole trajectories (a run record, a bag) through the same accumulator, so a batched run, an in-process run and
a graph run are measured by the same code. Names of the metrics: :func:`metric_names`; their parameters and
defaults: :class:`MetricOptions` (also the report's and the public API's, heli_sil.MetricOptions).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from heli_common.params import DEFAULT_PWM_LIMIT
from heli_common.record import Table
from heli_common.signals import AXES

LOOP_SOURCE = "loop"
DEFAULT_CHUNK = 256
SATURATION_TOLERANCE_PWM = 1e-9
DEFAULT_TRACKING_WINDOW_START_S = 45.0  # Table 3: the first reference motion starts at 45 s
DEFAULT_VELOCITY_WARMUP_S = 1.0
DEFAULT_CONVERGENCE_TOLERANCE_RAD_S = 0.05
OptionalArray = np.ndarray | None
Columns = Mapping[str, np.ndarray] | Table  # a table of a record (in-process or read from a bag)


@dataclass(frozen=True)
class MetricOptions:
    """The metrics' parameters, for every engine, the report (:mod:`heli_analysis.run_metrics`), the sweep
    file's ``metrics`` section and the public API (``heli_sil.MetricOptions``)."""

    window_start_s: float = DEFAULT_TRACKING_WINDOW_START_S
    velocity_warmup_s: float = DEFAULT_VELOCITY_WARMUP_S
    convergence_tolerance_rad_s: float = DEFAULT_CONVERGENCE_TOLERANCE_RAD_S
    pwm_limit: float = DEFAULT_PWM_LIMIT


DEFAULT_METRIC_OPTIONS = MetricOptions()


def source_prefix(source: str) -> str:
    return "" if source == LOOP_SOURCE else f"shadow_{source}_"


def metric_names(sources: Sequence[str] = (LOOP_SOURCE,)) -> list[str]:
    """Every metric of a run with these velocity sources (``loop`` and shadow estimator names)."""
    names = []
    for axis in AXES:
        for metric in ("ie", "iae", "mse"):
            names += [f"{metric}_{axis}_whole", f"{metric}_{axis}_window"]
        names += [f"maxabs_e_{axis}_window", f"u_{axis}_maxabs", f"u_{axis}_sat_fraction"]
    for source in sources:
        pre = source_prefix(source)
        for axis in AXES:
            names += [
                f"{pre}vel_rmse_{axis}",
                f"{pre}vel_maxabs_{axis}",
                f"{pre}vel_mean_{axis}",
                f"{pre}vel_conv_{axis}_s",
                f"{pre}beta_rmse_{axis}",
            ]
    return names


class _Sums:
    """Σx, Σ|x|, Σx², max|x| and the sample count of each run over the kept samples of a (rows, N) block: the
    one reduction of every metric (a dropped sample adds an exact 0 and does not count)."""

    def __init__(self, n: int) -> None:
        self.sum = np.zeros(n)
        self.abs = np.zeros(n)
        self.sq = np.zeros(n)
        self.max = np.zeros(n)
        self.count = np.zeros(n, dtype=np.int64)

    def add(self, x: np.ndarray, keep: np.ndarray) -> None:
        """``keep``: (rows, N) or (rows, 1) booleans."""
        if not keep.any():
            return
        # where(keep, x, 0) equals x bit for bit when every sample is kept: skip the copy (most blocks)
        every = bool(keep.all())
        xk = x if every else np.where(keep, x, 0.0)
        a = np.abs(xk)
        self.sum += xk.sum(axis=0)
        self.abs += a.sum(axis=0)
        self.sq += (xk * xk).sum(axis=0)
        self.max = np.maximum(self.max, a.max(axis=0))
        self.count += x.shape[0] if every else np.broadcast_to(keep, x.shape).sum(axis=0)


def pwm_at_limit(u: np.ndarray, low: float, high: float) -> np.ndarray:
    """The samples of U at or beyond a limit (within :data:`SATURATION_TOLERANCE_PWM`): what the PWM-at-limit
    fraction counts, streamed (:class:`MetricsAccumulator`) and in the report's PWM statistics
    (:func:`heli_analysis.metrics.pwm_stats`)."""
    return (u >= high - SATURATION_TOLERANCE_PWM) | (u <= low + SATURATION_TOLERANCE_PWM)


def _kept_sums(values: np.ndarray, keep: np.ndarray) -> _Sums:
    """The accumulator's sums of one run's kept samples (1-D arrays), in its blocks: its numbers, bit for bit."""
    sums = _Sums(1)
    x, k = np.asarray(values, dtype=float)[:, None], np.asarray(keep, dtype=bool)[:, None]
    for i in range(0, len(x), DEFAULT_CHUNK):
        sums.add(x[i : i + DEFAULT_CHUNK], k[i : i + DEFAULT_CHUNK])
    return sums


def kept_error_stats(err: np.ndarray, keep: np.ndarray) -> tuple[float, float, float, int]:
    """(RMSE, max |x|, mean, count) of one run's kept samples (1-D arrays) by the accumulator's reduction, in
    its blocks (NaN if none is kept): the report's numbers that the streamed metrics do not list (the friction
    error's mean and max, the sample counts; :mod:`heli_analysis.run_metrics`)."""
    sums = _kept_sums(err, keep)
    n = int(sums.count[0])
    if n == 0:
        return math.nan, math.nan, math.nan, 0
    return float(np.sqrt(sums.sq[0] / n)), float(sums.max[0]), float(sums.sum[0] / n), n


def record_period_s(t_s: np.ndarray) -> float:
    """The weight Ts of every sample of a record given by its times: the median spacing (a lockstep record is
    uniform up to its stamps' rounding); 0 for fewer than two samples."""
    t = np.asarray(t_s, dtype=float)
    return float(np.median(np.diff(t))) if t.size > 1 else 0.0


def kept_tracking(e: np.ndarray, keep: np.ndarray, ts_s: float) -> tuple[float, float, float]:
    """(IE, IAE, MSE) of one run's kept samples (1-D arrays) by the accumulator's reduction in its blocks:
    IE = Ts·Σe, IAE = Ts·Σ|e|, MSE = Σe²/n (NaN if none is kept), as :meth:`MetricsAccumulator.finish`."""
    sums = _kept_sums(e, keep)
    n = int(sums.count[0])
    return float(sums.sum[0] * ts_s), float(sums.abs[0] * ts_s), float(sums.sq[0] / n) if n else math.nan


class MetricsAccumulator:
    """Streams the per-step signals of N runs (:meth:`add` once per step, in order from step 0), and
    :meth:`finish` returns one ``{metric: value}`` per run."""

    def __init__(
        self,
        n: int,
        ts_s: float,
        sources: Sequence[str] = (LOOP_SOURCE,),
        settings: MetricOptions = DEFAULT_METRIC_OPTIONS,
        chunk: int = DEFAULT_CHUNK,
    ) -> None:
        self.n, self.ts_s, self.settings, self.chunk = n, ts_s, settings, chunk
        self.sources = list(sources)
        self._names = ["e_theta", "e_psi", "u_theta", "u_psi", "vt_theta", "vt_psi", "ft_theta", "ft_psi"]
        for s in self.sources:
            self._names += [f"v_{s}_theta", f"v_{s}_psi", f"b_{s}_theta", f"b_{s}_psi"]
        self._buf = {name: np.zeros((chunk, n)) for name in self._names}
        self._source_buffers = [
            (
                s,
                tuple(
                    self._buf[f"{q}_{s}_{a}"] for q, a in (("v", "theta"), ("v", "psi"), ("b", "theta"), ("b", "psi"))
                ),
            )
            for s in self.sources
        ]
        self._t = np.zeros(chunk)  # sample times t_k of a record (add_block's ``t``); else k·Ts
        self._explicit_t = False
        self._t0: float | None = None
        self._row = 0
        self._step0 = 0
        self._steps = 0
        self.whole = {a: _Sums(n) for a in AXES}
        self.window = {a: _Sums(n) for a in AXES}
        self.u_max = {a: np.zeros(n) for a in AXES}
        self.u_sat = {a: np.zeros(n) for a in AXES}
        self.vel = {(s, a): _Sums(n) for s in self.sources for a in AXES}
        self.beta = {(s, a): _Sums(n) for s in self.sources for a in AXES}
        self.last_outside = {(s, a): np.full(n, -1, dtype=np.int64) for s in self.sources for a in AXES}

    def add(
        self,
        e_theta: np.ndarray,
        e_psi: np.ndarray,
        u_theta: np.ndarray,
        u_psi: np.ndarray,
        true_theta_dot: np.ndarray,
        true_psi_dot: np.ndarray,
        friction_theta: np.ndarray,
        friction_psi: np.ndarray,
        estimates: Mapping[str, tuple[np.ndarray, np.ndarray, OptionalArray, OptionalArray]],
    ) -> None:
        """One step: tracking errors, command, true velocities and friction, and per source (θ̇̂, ψ̇̂, β̂θ, β̂ψ)
        (β̂ None when the source has none: NaN)."""
        r = self._row
        b = self._buf
        for name, value in (
            ("e_theta", e_theta),
            ("e_psi", e_psi),
            ("u_theta", u_theta),
            ("u_psi", u_psi),
            ("vt_theta", true_theta_dot),
            ("vt_psi", true_psi_dot),
            ("ft_theta", friction_theta),
            ("ft_psi", friction_psi),
        ):
            b[name][r] = value
        for s, (v_theta, v_psi, b_theta, b_psi) in self._source_buffers:
            td, pd, bt, bp = estimates[s]
            v_theta[r] = td
            v_psi[r] = pd
            b_theta[r] = np.nan if bt is None else bt
            b_psi[r] = np.nan if bp is None else bp
        self._row += 1
        self._steps += 1
        if self._row == self.chunk:
            self._reduce()

    def add_block(self, signals: Mapping[str, np.ndarray]) -> None:
        """Many steps at once: ``signals`` maps every buffered signal name (``e_theta``, ``u_psi``, ``vt_theta``,
        ``ft_psi``, ``v_<source>_theta``, ``b_<source>_psi`` …) to a (steps, N) array."""
        total = len(next(iter(signals.values())))
        done = 0
        t = signals.get("t")
        if t is not None:
            self._explicit_t = True
            if self._t0 is None and len(t):
                self._t0 = float(t[0])
        while done < total:
            rows = min(self.chunk - self._row, total - done)
            for name in self._names:
                self._buf[name][self._row : self._row + rows] = signals[name][done : done + rows]
            if t is not None:
                self._t[self._row : self._row + rows] = t[done : done + rows]
            self._row += rows
            self._steps += rows
            done += rows
            if self._row == self.chunk:
                self._reduce()

    def _reduce(self) -> None:
        rows = self._row
        if rows == 0:
            return
        st = self.settings
        t = self._t[:rows] if self._explicit_t else np.arange(self._step0, self._step0 + rows) * self.ts_s
        t0 = self._t0 if self._t0 is not None else 0.0
        every = np.ones((rows, 1), dtype=bool)
        in_window = (t >= st.window_start_s)[:, None]
        after_warmup = (t >= t0 + st.velocity_warmup_s)[:, None]
        b = {k: v[:rows] for k, v in self._buf.items()}
        for a in AXES:
            e = b[f"e_{a}"]
            self.whole[a].add(e, every)
            self.window[a].add(e, in_window)
            u = b[f"u_{a}"]
            self.u_max[a] = np.maximum(self.u_max[a], np.abs(u).max(axis=0))
            self.u_sat[a] += pwm_at_limit(u, -st.pwm_limit, st.pwm_limit).sum(axis=0)
            for s in self.sources:
                # a sample where the estimate or the truth is missing (NaN in a bag) is dropped
                err = b[f"v_{s}_{a}"] - b[f"vt_{a}"]
                finite = np.isfinite(err)
                self.vel[(s, a)].add(err, after_warmup & finite)
                outside = finite & ~(np.abs(err) < st.convergence_tolerance_rad_s)
                any_out = outside.any(axis=0)
                last = rows - 1 - np.argmax(outside[::-1], axis=0)
                self.last_outside[(s, a)] = np.where(any_out, self._step0 + last, self.last_outside[(s, a)])
                beta_err = b[f"b_{s}_{a}"] - b[f"ft_{a}"]
                self.beta[(s, a)].add(beta_err, after_warmup & np.isfinite(beta_err))
        self._step0 += rows
        self._row = 0

    def finish(self) -> list[dict[str, float]]:
        """The metrics of every run (NaN where a window or source has no sample)."""
        self._reduce()
        ts = self.ts_s
        n_total = self._steps
        cols: dict[str, np.ndarray] = {}
        nan = np.full(self.n, np.nan)

        def mean(total: np.ndarray, count: np.ndarray | int) -> np.ndarray:
            count = np.broadcast_to(count, total.shape)
            return np.where(count > 0, total / np.maximum(count, 1), nan)

        for a in AXES:
            w, win = self.whole[a], self.window[a]
            cols[f"ie_{a}_whole"], cols[f"iae_{a}_whole"] = w.sum * ts, w.abs * ts
            cols[f"mse_{a}_whole"] = mean(w.sq, w.count)
            cols[f"ie_{a}_window"], cols[f"iae_{a}_window"] = win.sum * ts, win.abs * ts
            cols[f"mse_{a}_window"] = mean(win.sq, win.count)
            cols[f"maxabs_e_{a}_window"] = np.where(win.count > 0, win.max, nan)
            cols[f"u_{a}_maxabs"] = self.u_max[a] if n_total else nan
            cols[f"u_{a}_sat_fraction"] = mean(self.u_sat[a], n_total)
        for s in self.sources:
            pre = source_prefix(s)
            for a in AXES:
                v, bt = self.vel[(s, a)], self.beta[(s, a)]
                cols[f"{pre}vel_rmse_{a}"] = np.sqrt(mean(v.sq, v.count))
                cols[f"{pre}vel_maxabs_{a}"] = np.where(v.count > 0, v.max, nan)
                cols[f"{pre}vel_mean_{a}"] = mean(v.sum, v.count)
                last = self.last_outside[(s, a)]
                conv = np.where(last < 0, 0.0, (last + 1) * ts - 0.0)
                cols[f"{pre}vel_conv_{a}_s"] = np.where(last == n_total - 1, np.nan, conv) if n_total else nan
                cols[f"{pre}beta_rmse_{a}"] = np.sqrt(mean(bt.sq, bt.count))
        return [{name: float(values[i]) for name, values in cols.items()} for i in range(self.n)]


def metrics_from_arrays(
    ts_s: float,
    tracking: Columns | None,
    command: Columns | None,
    truth: Columns | None,
    estimates: Mapping[str, Columns | None],
    settings: MetricOptions = DEFAULT_METRIC_OPTIONS,
    t_s: np.ndarray | None = None,
) -> dict[str, float]:
    """The metrics of one whole run from its tables (``e_theta_rad`` …, ``u_theta_pwm`` …, truth's
    ``theta_dot_rad_s`` / ``friction_theta_nm`` …, and per source ``theta_dot_rad_s`` … and optional
    ``beta_theta_nm`` …; a missing table or column is NaN), through the same accumulator as a batch. ``t_s``:
    the record's sample times t_k (a bag's stamps), for the window and the warm-up (from t_0); None: k·Ts."""
    if t_s is not None:
        n_steps = len(t_s)
    elif tracking is not None:
        n_steps = len(tracking["e_theta_rad"])
    else:
        raise ValueError("metrics_from_arrays needs t_s or a tracking table")
    acc = MetricsAccumulator(1, ts_s, list(estimates), settings)
    nan = np.full(n_steps, np.nan)

    def col(table: Columns | None, name: str) -> np.ndarray:
        if table is None or name not in table:
            return nan
        return np.asarray(table[name], dtype=float)

    signals = {
        "e_theta": col(tracking, "e_theta_rad"),
        "e_psi": col(tracking, "e_psi_rad"),
        "u_theta": col(command, "u_theta_pwm"),
        "u_psi": col(command, "u_psi_pwm"),
        "vt_theta": col(truth, "theta_dot_rad_s"),
        "vt_psi": col(truth, "psi_dot_rad_s"),
        "ft_theta": col(truth, "friction_theta_nm"),
        "ft_psi": col(truth, "friction_psi_nm"),
    }
    for source, table in estimates.items():
        for axis in AXES:
            signals[f"v_{source}_{axis}"] = col(table, f"{axis}_dot_rad_s")
            signals[f"b_{source}_{axis}"] = col(table, f"beta_{axis}_nm")
    block = {k: v[:, None] for k, v in signals.items()}
    if t_s is not None:
        block["t"] = np.asarray(t_s, dtype=float)
    acc.add_block(block)
    return acc.finish()[0]


def nan_metrics(sources: Sequence[str] = (LOOP_SOURCE,)) -> dict[str, float]:
    return dict.fromkeys(metric_names(sources), math.nan)
