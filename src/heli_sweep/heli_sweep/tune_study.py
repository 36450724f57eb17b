"""The study of ``heli-sil tune``: Optuna's TPE over a tune file's search space (:mod:`heli_sweep.tune_spec`),
each trial scored on the validation plants (:mod:`heli_sweep.tune_objective`), every run through the sweep
runner's path from points to rows (:func:`heli_sweep.runner.stream_rows`: the batched engine where the controller
is batched, in process otherwise — plug-ins —, a local pool, this process with one job, or Dask).

The tuning directory (``--out``, default ``runs/tune-<name>``):

    DIR/tune.yaml       the tune file as given, with what it resolved to (fingerprint, plants)
    DIR/tune.db         the Optuna study (SQLite, RDB storage): every trial, its values and attributes
    DIR/results.parquet every run (the sweep's results table: parts while running, one row per run id)
    DIR/best.yaml       the best trial's options as a scenario fragment (sweep and scenario files include it)
    DIR/report/         heli_sweep.tune_report: report.md, history.png, importances.png, summary.json

Rounds: ``budget.parallel`` trials are asked at once (TPE with the constant liar, so that they differ), their runs
go out together — the GPI schemes' runs of every trial share a batch of the batched engine, the baselines' a
batch per trial (their options are the batch's) — and each trial is told its objective once all its runs have a
row. The sampler is seeded per round from (``sampler.seed``, the number of trials in the study), so a tuning is
reproducible on one machine.

Resuming: the same command again. The study is loaded (``load_if_exists``) and must be the same tuning (the
fingerprint of method, plants and objective; ranges, budget and sampler may change: "widen and go on"); the
finished trials count, and every run that has a row is not run again. A trial that was RUNNING in a process
that is gone — killed (SIGKILL), crashed, the machine lost — is failed and queued again with the same values
(Optuna's ``RetryHeartbeatStaleTrialCallback``): on this machine at once (its owner's pid and start time no
longer exist), on others once its heartbeat is older than :data:`GRACE_PERIOD_S`. A failed trial never counts;
the budget counts completed trials. Two processes (two machines with one storage) can share a study: each asks
while fewer than ``budget.trials`` are complete or running.

Test-only fault: ``HELI_SIL_TUNE_FAULT_KILL=N`` SIGKILLs this process once a task's rows are written in a round
that began with at least N complete trials (its trials RUNNING, some of their runs stored).
"""

from __future__ import annotations

import os
import signal
import socket
import sys
import textwrap
import threading
import time
import warnings
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from heli_common.execution import STATUS_OK
from heli_sweep.executors import Executor, make_executor
from heli_sweep.failures import InfrastructureError
from heli_sweep.planning import DEFAULT_BATCH
from heli_sweep.runner import EXIT_INTERRUPTED, SweepOptions, stream_rows
from heli_sweep.spec import DEFAULT_BACKEND, Point, SweepError, derive_seed
from heli_sweep.table import ResultsTable, write_text_atomically
from heli_sweep.tune_objective import aggregate, plant_score
from heli_sweep.tune_spec import KIND_CATEGORICAL, KIND_INT, TuneError, TuneSpec

TUNE_DB = "tune.db"
TUNE_FILE = "tune.yaml"
BEST_FILE = "best.yaml"
HEARTBEAT_S = 30  # a running trial's heartbeat, recorded in the storage
GRACE_PERIOD_S = 120  # a trial of another machine whose heartbeat is older is failed and queued again
SQLITE_TIMEOUT_S = 60  # how long a write waits for another process' lock on tune.db
FAULT_KILL_ENV = "HELI_SIL_TUNE_FAULT_KILL"
REFERENCE_LABEL = "reference"
TRIAL_LABEL = "trial"
ATTR_FINGERPRINT = "fingerprint"
ATTR_OWNER = "owner"
ATTR_SCORES = "plant_scores"
ATTR_RUNS = "run_ids"
ATTR_OPTIONS = "options"
ATTR_FAILED_RUNS = "failed_runs"
ATTR_WALL = "round_wall_s"


@dataclass
class TuneOptions:
    out: Path
    backend: str | None = None
    scheduler: str | None = None  # None: local pool (or this process with jobs = 1); 'local' / 'tcp://…': Dask
    jobs: int = os.cpu_count() or 1
    batch_size: int = DEFAULT_BATCH
    progress: bool = True


@dataclass
class TuneOutcome:
    directory: Path
    budget: int
    complete: int = 0
    told: int = 0  # trials finished by this process now
    runs: int = 0  # runs run by this process now (the others had rows)
    retried: list[int] = field(default_factory=list)  # trials of dead processes failed and queued again
    running_elsewhere: int = 0
    interrupted: bool = False
    stopped: InfrastructureError | None = None
    wall_s: float = 0.0
    best_value: float | None = None
    best_trial: int | None = None
    fragment: Path | None = None

    @property
    def exit_code(self) -> int:
        if self.stopped is not None:
            return self.stopped.exit_code
        return EXIT_INTERRUPTED if self.interrupted else 0

    @property
    def finished(self) -> bool:
        return self.complete >= self.budget and not self.interrupted and self.stopped is None


# --- the storage and its trials ------------------------------------------------------------------------------


@contextmanager
def _quiet() -> Iterator[None]:
    """Optuna's warnings about what is used here as documented: ExperimentalWarning (the heartbeat, the retry
    of stale trials) and that the storage's heartbeat "is supposed to be used with Study.optimize" (the rounds
    ask and tell, and record the heartbeat themselves, :class:`_Heartbeat`)."""
    import optuna

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        warnings.filterwarnings("ignore", message="Heartbeat of storage is supposed to be used with Study.optimize")
        yield


def storage(out: Path) -> Any:
    """The RDB storage of a tuning directory: SQLite ``tune.db``, with heartbeats and the retry of stale trials."""
    import optuna

    with _quiet():
        return optuna.storages.RDBStorage(
            f"sqlite:///{(Path(out) / TUNE_DB).resolve()}",
            engine_kwargs={"connect_args": {"timeout": SQLITE_TIMEOUT_S}},
            heartbeat_interval=HEARTBEAT_S,
            grace_period=GRACE_PERIOD_S,
            heartbeat_stale_trial_callback=optuna.storages.RetryHeartbeatStaleTrialCallback(),
        )


def load_study(spec: TuneSpec, out: Path, create: bool = False) -> Any:
    """The study of a tuning directory (``create``: a new one if there is none); a study of another tuning (the
    fingerprint differs) is a :class:`TuneError`."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    store = storage(out)
    if create:
        study = optuna.create_study(study_name=spec.name, storage=store, direction="minimize", load_if_exists=True)
    else:
        try:
            study = optuna.load_study(study_name=spec.name, storage=store)
        except KeyError as exc:
            raise TuneError(f"tune {spec.where}: {out} holds no study {spec.name!r} (run the tuning first)") from exc
    stored = study.user_attrs.get(ATTR_FINGERPRINT)
    if stored is None and create:
        study.set_user_attr(ATTR_FINGERPRINT, spec.fingerprint())
    elif stored != spec.fingerprint():
        raise TuneError(
            f"tune {spec.where}: {out} holds a tuning of another method, plants or objective (only 'tune' ranges, "
            "'budget' and 'sampler' may change between runs of one study); use another --out"
        )
    return study


def distributions(spec: TuneSpec) -> dict[str, Any]:
    """The search space as Optuna distributions."""
    from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution

    out: dict[str, Any] = {}
    for t in spec.tunables:
        if t.kind == KIND_CATEGORICAL:
            out[t.name] = CategoricalDistribution(list(t.choices))
        elif t.kind == KIND_INT:
            out[t.name] = IntDistribution(int(t.low or 0), int(t.high or 0), log=t.log)
        else:
            out[t.name] = FloatDistribution(float(t.low or 0.0), float(t.high or 0.0), log=t.log)
    return out


def _sampler(spec: TuneSpec, n_trials: int) -> Any:
    import optuna

    return optuna.samplers.TPESampler(
        seed=derive_seed(spec.sampler_seed, n_trials),
        n_startup_trials=spec.startup_trials,
        multivariate=True,
        constant_liar=True,
    )


def _start_time(pid: int) -> str | None:
    """The start time of a process (clock ticks since boot, /proc/PID/stat field 22), which tells a process
    from a later one with the same pid; None when it is gone or /proc cannot say."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text(encoding="ascii")
    except OSError:
        return None
    return text.rpartition(")")[2].split()[19]


def owner_token() -> str:
    """This process, as a running trial's owner: host, pid and start time."""
    return f"{socket.gethostname()}:{os.getpid()}:{_start_time(os.getpid())}"


def owner_alive(token: str) -> bool | None:
    """Whether the process of an owner token is alive (None: of another machine, the heartbeat decides)."""
    host, _, rest = token.partition(":")
    pid_text, _, started = rest.partition(":")
    if host != socket.gethostname() or not pid_text.isdigit():
        return None
    if started == "None":  # no /proc where it ran: the pid alone
        try:
            os.kill(int(pid_text), 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True
    return _start_time(int(pid_text)) == started


def _store(study: Any) -> Any:
    """The study's storage (the :func:`storage` it was loaded with; Optuna keeps it without a public name)."""
    return study._storage


def reclaim(study: Any) -> list[int]:
    """Fail the RUNNING trials whose process is gone and queue each again with its values; returns their
    numbers. This machine's: at once (:func:`owner_alive`); other machines': Optuna's heartbeat check."""
    import optuna
    from optuna.trial import TrialState

    store = _store(study)
    study_id = store.get_study_id_from_name(study.study_name)
    with _quiet():
        retry = optuna.storages.RetryHeartbeatStaleTrialCallback()
    out = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        owner = t.user_attrs.get(ATTR_OWNER)
        if owner is None or owner_alive(owner) is not False:
            continue
        trial_id = store.get_trial_id_from_study_id_trial_number(study_id, t.number)
        try:
            store.set_trial_state_values(trial_id, state=TrialState.FAIL)
        except optuna.exceptions.UpdateFinishedTrialError:
            continue  # another process got there first
        retry(study, store.get_trial(trial_id))
        out.append(t.number)
    with _quiet():
        optuna.storages.fail_stale_trials(study)
    return out


def counts(study: Any) -> tuple[int, int]:
    """(complete, running) trials of the study."""
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.RUNNING))
    complete = sum(1 for t in trials if t.state == TrialState.COMPLETE)
    return complete, len(trials) - complete


class _Heartbeat:
    """Records the heartbeat of the round's trials every :data:`HEARTBEAT_S` while it runs (Optuna's
    ``optimize`` does it for one trial; the rounds here run several)."""

    def __init__(self, study: Any, numbers: Sequence[int]) -> None:
        store = _store(study)
        study_id = store.get_study_id_from_name(study.study_name)
        self.store = store
        self.ids = [store.get_trial_id_from_study_id_trial_number(study_id, n) for n in numbers]
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._beat, name="heli-tune-heartbeat", daemon=True)

    def _beat(self) -> None:
        while True:
            for trial_id in self.ids:
                self.store.record_heartbeat(trial_id)
            if self.stop.wait(HEARTBEAT_S):
                return

    def __enter__(self) -> _Heartbeat:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join()


# --- rounds --------------------------------------------------------------------------------------------------


class _Runs:
    """Every run's row (the directory's results table, read once, then kept up to date) and the one way runs
    are run (:func:`heli_sweep.runner.stream_rows` on the tuning's executor)."""

    def __init__(self, spec: TuneSpec, opts: TuneOptions, executor: Executor) -> None:
        self.spec = spec
        self.backend = opts.backend or spec.backend or DEFAULT_BACKEND
        self.table = ResultsTable(opts.out)
        self.rows = {r["run_id"]: r for r in self.table.rows()}
        self.sweep_opts = SweepOptions(out=opts.out, backend=self.backend, batch_size=opts.batch_size, progress=False)
        self.executor = executor
        self.fault = int(os.environ.get(FAULT_KILL_ENV, "-1") or -1)
        self.ran = 0

    def run(self, points: Sequence[Point], complete_before: int) -> None:
        """Run the points that have no row (each run id once)."""
        pending = list({p.run_id: p for p in points if p.run_id not in self.rows}.values())
        if not pending:
            return
        for rows in stream_rows(self.spec.plants, pending, self.backend, self.sweep_opts, self.executor, self.table):
            self.rows.update({r["run_id"]: r for r in rows})
            self.ran += len(rows)
            if 0 <= self.fault <= complete_before:
                os.kill(os.getpid(), signal.SIGKILL)


def _labelled(points: list[Point], label: Any) -> list[Point]:
    for p in points:
        p.labels[TRIAL_LABEL] = label
    return points


def reference_rows(spec: TuneSpec, runs: _Runs) -> dict[str, Mapping[str, Any]]:
    """The reference method's row on every plant, by pair id (run where missing); a failed one is a
    :class:`TuneError` (the objective cannot be normalised on that plant)."""
    method = spec.reference_method()
    if method is None:
        return {}
    points = _labelled(spec.points(method), REFERENCE_LABEL)
    runs.run(points, -1)
    out: dict[str, Mapping[str, Any]] = {}
    for p in points:
        row = runs.rows[p.run_id]
        if row.get("status") != STATUS_OK:
            raise TuneError(
                f"tune {spec.where}: the objective's reference failed on plant {p.index} "
                f"({', '.join(f'{k}={v}' for k, v in p.labels.items() if k != TRIAL_LABEL)}): {row.get('error')}"
            )
        out[p.pair_id] = row
    return out


def _plain(value: Any) -> Any:
    """A value as the storage keeps user attributes (JSON)."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return int(value)
    return float(value)


def _round(
    study: Any, spec: TuneSpec, k: int, runs: _Runs, references: Mapping[str, Mapping[str, Any]], complete: int
) -> int:
    """Ask k trials, run their plants together, tell each its objective; returns the number told. On an
    interruption or a lost machinery the round's trials are failed and queued again (their stored runs are
    reused), then the exception goes on."""
    import optuna
    from optuna.trial import TrialState

    study.sampler = _sampler(spec, len(study.get_trials(deepcopy=False)))
    dists = distributions(spec)
    owner = owner_token()
    trials = []
    for _ in range(k):
        with _quiet():
            trial = study.ask(dists)
        trial.set_user_attr(ATTR_OWNER, owner)
        trials.append(trial)
    t0 = time.perf_counter()
    told = 0
    try:
        with _Heartbeat(study, [t.number for t in trials]):
            by_trial = {}
            for trial in trials:
                try:
                    by_trial[trial.number] = _labelled(spec.points(spec.method(trial.params)), trial.number)
                except (SweepError, ValueError) as exc:
                    raise TuneError(f"tune {spec.where}: trial {trial.number} {trial.params}: {exc}") from exc
            runs.run([p for pts in by_trial.values() for p in pts], complete)
            wall = (time.perf_counter() - t0) / len(trials)
            for trial in trials:
                points = by_trial[trial.number]
                rows = [runs.rows[p.run_id] for p in points]
                scores = [
                    plant_score(r, references.get(p.pair_id), spec.objective) for p, r in zip(points, rows, strict=True)
                ]
                trial.set_user_attr(ATTR_SCORES, scores)
                trial.set_user_attr(ATTR_RUNS, [p.run_id for p in points])
                trial.set_user_attr(ATTR_OPTIONS, {k: _plain(v) for k, v in spec.options_of(trial.params).items()})
                trial.set_user_attr(ATTR_FAILED_RUNS, sum(1 for r in rows if r.get("status") != STATUS_OK))
                trial.set_user_attr(ATTR_WALL, wall)
                study.tell(trial, aggregate(scores, spec.objective))
                told += 1
    except BaseException:
        with _quiet():
            retry = optuna.storages.RetryHeartbeatStaleTrialCallback()
        for trial in trials[told:]:
            frozen = study.tell(trial, state=TrialState.FAIL, skip_if_finished=True)
            if frozen.state == TrialState.FAIL:
                retry(study, frozen)
        raise
    return told


# --- the tuning ----------------------------------------------------------------------------------------------


class _Progress:
    def __init__(self, spec: TuneSpec, complete: int, enabled: bool) -> None:
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(
                total=spec.trials,
                initial=min(complete, spec.trials),
                unit="trial",
                desc=spec.name,
                dynamic_ncols=True,
                file=sys.stderr,
            )

    def update(self, n: int, best: float | None) -> None:
        if self.bar is not None:
            if best is not None:
                self.bar.set_postfix(best=f"{best:.4g}", refresh=False)
            self.bar.update(n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _best(study: Any) -> Any:
    """The best complete trial (None before the first)."""
    from optuna.trial import TrialState

    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    return min(done, key=lambda t: (t.value, t.number)) if done else None


def write_tune_file(spec: TuneSpec, out: Path) -> None:
    doc = dict(spec.source) | {
        "_resolved": {
            "tune_file": spec.where,
            "fingerprint": spec.fingerprint(),
            "plants": len(spec.points(spec.method(spec.defaults()))),
        }
    }
    write_text_atomically(out / TUNE_FILE, yaml.safe_dump(doc, sort_keys=False))


def fragment_text(spec: TuneSpec, trial: Any, plants: int) -> str:
    """The best trial's options as a scenario fragment (YAML with a header saying where it comes from)."""
    body = {
        "controller": {"name": spec.controller, "options": dict(trial.user_attrs[ATTR_OPTIONS])},
        "estimator": spec.estimator,
    }
    values = ", ".join(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}" for k, v in trial.params.items())
    head = textwrap.wrap(
        f"heli-sil tune {spec.where}: the best of its trials, trial {trial.number}, objective {trial.value:.6g} "
        f"({spec.objective.describe()}; {plants} validation plants). Tuned values: {values}. Include it in a "
        "sweep's choice ({include: FILE}) or at a scenario's top level (include: FILE).",
        width=114,
    )
    return "".join(f"# {line}\n" for line in head) + yaml.safe_dump(body, sort_keys=False)


def write_best(spec: TuneSpec, study: Any, out: Path) -> Path | None:
    """``best.yaml`` from the study's best trial (None before the first)."""
    best = _best(study)
    if best is None:
        return None
    path = out / BEST_FILE
    write_text_atomically(path, fragment_text(spec, best, len(best.user_attrs.get(ATTR_RUNS, []))))
    return path


def run_tuning(spec: TuneSpec, opts: TuneOptions) -> TuneOutcome:
    """Tune until ``spec.trials`` trials are complete (this process and any other sharing the study), then write
    the best fragment (the report is :func:`heli_sweep.tune_report.write_report`'s). Resumable (module
    docstring)."""
    t0 = time.perf_counter()
    out = Path(opts.out)
    out.mkdir(parents=True, exist_ok=True)
    study = load_study(spec, out, create=True)
    write_tune_file(spec, out)
    outcome = TuneOutcome(out, spec.trials)
    executor = make_executor(opts.scheduler, opts.jobs, serial=opts.jobs == 1)
    runs = _Runs(spec, opts, executor)
    progress: _Progress | None = None
    cancel = True
    try:
        references = reference_rows(spec, runs)
        outcome.retried += reclaim(study)
        progress = _Progress(spec, counts(study)[0], opts.progress)
        while True:
            outcome.retried += reclaim(study)
            complete, running = counts(study)
            remaining = spec.trials - complete - running
            if remaining <= 0:
                outcome.running_elsewhere = running
                break
            told = _round(study, spec, min(spec.parallel, remaining), runs, references, complete)
            outcome.told += told
            best = _best(study)
            progress.update(told, best.value if best is not None else None)
        cancel = False
    except KeyboardInterrupt:
        outcome.interrupted = True
    except InfrastructureError as exc:
        outcome.stopped = exc
    finally:
        if progress is not None:
            progress.close()
        executor.shutdown(cancel=cancel)
    outcome.runs = runs.ran
    outcome.complete = counts(study)[0]
    best = _best(study)
    if best is not None:
        outcome.best_value, outcome.best_trial = best.value, best.number
    if outcome.finished:
        runs.table.compact()
        outcome.fragment = write_best(spec, study, out)
    outcome.wall_s = time.perf_counter() - t0
    return outcome
