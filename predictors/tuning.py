"""Bayesian optimisation of the estimators' hyper-parameters with Optuna.

The objective of a trial is the best validation loss (cross-entropy or MSE in scaled units)
of an estimator trained with the trial's hyper-parameters on the training part; the
validation windows are the chronological tail of each training segment, so the test part is
never seen. Poor trials are pruned on their per-epoch validation loss.

Studies live in an Optuna storage, so that any number of worker processes, on one machine or
many, can work on one study and a study can be resumed:

- ``None``: a SQLite file ``optuna.db`` in the output folder;
- any SQLAlchemy URL Optuna accepts (``sqlite:///file.db``, ``postgresql://user@host/db``):
  an RDB storage with heartbeats, so that the trial of a worker that died (even by SIGKILL)
  is marked FAIL once its heartbeat is older than the grace period, and re-queued;
- ``journal:PATH`` or a path ending in ``.journal``: Optuna's journal file (one machine or a
  shared file system; it has no heartbeat, so a killed worker's trial stays RUNNING);
- a path ending in ``.db``, ``.sqlite`` or ``.sqlite3``: that SQLite file.
"""

from __future__ import annotations

import dataclasses
import json
import math
import multiprocessing as mp
import os
import socket
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from predictors.datasets import CurrentDataset
from predictors.datasets.atomic import atomic_write
from predictors.estimator import Estimator, HyperParams, fit_estimator
from predictors.models import LAYER_DISPLAY, READOUTS, validate_layer, validate_task
from predictors.training import OPTIMIZERS, EpochRecord, set_threads

#: Samplers: Gaussian-process BO (default), TPE, and random search for comparison.
SAMPLERS: tuple[str, ...] = ("gp", "tpe", "random")
#: Pruners of poor trials on the intermediate validation loss.
PRUNERS: tuple[str, ...] = ("median", "none")
#: Attempts to open an RDB storage whose tables another worker may be creating.
_SCHEMA_RETRIES = 5
#: The file name of the default SQLite storage inside the output folder.
DEFAULT_DB_NAME = "optuna.db"


# --------------------------------------------------------------------------------------
# Search space and settings
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SearchSpace:
    """Ranges of the study's tuned quantities (bounds inclusive).

    ``learning_rate`` [1/step] and ``hidden_size`` are sampled on a log scale; ``window`` is
    the input length in filtered samples.
    """

    learning_rate: tuple[float, float] = (1e-4, 1e-2)
    hidden_size: tuple[int, int] = (16, 256)
    num_layers: tuple[int, int] = (1, 2)
    dropout: tuple[float, float] = (0.0, 0.5)
    batch_size: tuple[int, ...] = (32, 64, 128, 256)
    epochs: tuple[int, int] = (10, 40)
    optimizers: tuple[str, ...] = ("adam", "adamw", "rmsprop", "sgd")
    window: tuple[int, int] = (10, 60)
    readouts: tuple[str, ...] = ("last",)
    input_diffs: tuple[bool, ...] = (False,)

    def __post_init__(self) -> None:
        lo, hi = self.learning_rate
        if not 0 < lo <= hi <= 10:
            raise ValueError(f"learning_rate range must satisfy 0 < lo <= hi <= 10, got {lo, hi}")
        for name, minimum in (("hidden_size", 1), ("num_layers", 1), ("epochs", 1), ("window", 1)):
            a, b = getattr(self, name)
            if not (isinstance(a, int) and isinstance(b, int) and minimum <= a <= b):
                raise ValueError(f"{name} range must be integers {minimum} <= lo <= hi, got {a, b}")
        d0, d1 = self.dropout
        if not 0.0 <= d0 <= d1 < 1.0:
            raise ValueError(f"dropout range must satisfy 0 <= lo <= hi < 1, got {d0, d1}")
        if not self.batch_size or any(not isinstance(b, int) or b < 1 for b in self.batch_size):
            raise ValueError(
                f"batch_size must be a non-empty tuple of integers >= 1, got {self.batch_size}"
            )
        if not self.optimizers or any(o not in OPTIMIZERS for o in self.optimizers):
            raise ValueError(
                f"optimizers must be a non-empty subset of {OPTIMIZERS}, got {self.optimizers}"
            )
        if not self.readouts or any(r not in READOUTS for r in self.readouts):
            raise ValueError(
                f"readouts must be a non-empty subset of {READOUTS}, got {self.readouts}"
            )
        if not self.input_diffs or any(not isinstance(d, bool) for d in self.input_diffs):
            raise ValueError(
                f"input_diffs must be a non-empty tuple of True/False, got {self.input_diffs}"
            )

    def suggest(self, trial: Any) -> HyperParams:
        """Draw one point from an Optuna trial (names equal :class:`HyperParams` fields)."""

        def choose(name: str, values: tuple) -> Any:
            if len(values) == 1:
                return values[0]
            return trial.suggest_categorical(name, list(values))

        def integer(name: str, bounds: tuple[int, int], log: bool = False) -> int:
            if bounds[0] == bounds[1]:
                return bounds[0]
            return trial.suggest_int(name, bounds[0], bounds[1], log=log)

        def real(name: str, bounds: tuple[float, float], log: bool = False) -> float:
            if bounds[0] == bounds[1]:
                return float(bounds[0])
            return trial.suggest_float(name, bounds[0], bounds[1], log=log)

        return HyperParams(
            learning_rate=real("learning_rate", self.learning_rate, log=True),
            hidden_size=integer("hidden_size", self.hidden_size, log=True),
            num_layers=integer("num_layers", self.num_layers),
            dropout=real("dropout", self.dropout),
            batch_size=int(choose("batch_size", self.batch_size)),
            epochs=integer("epochs", self.epochs),
            optimizer=str(choose("optimizer", self.optimizers)),
            window=integer("window", self.window),
            readout=str(choose("readout", self.readouts)),
            input_diff=bool(choose("input_diff", self.input_diffs)),
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {k: list(v) for k, v in dataclasses.asdict(self).items()}

    def dimensions(self) -> dict[str, tuple]:
        """The values or bounds of every dimension, keyed by its :class:`HyperParams` name (a
        dimension with one distinct value is fixed: no trial samples it)."""
        plural = {"optimizers": "optimizer", "readouts": "readout", "input_diffs": "input_diff"}
        return {plural.get(k, k): tuple(v) for k, v in dataclasses.asdict(self).items()}


@dataclass(frozen=True)
class TuneSettings:
    """How one study is run.

    ``n_startup_trials`` (random trials before the model-based sampler starts) defaults to a
    third of ``n_trials`` (2..10); ``n_trials=0`` runs none (only the best estimator is
    built). ``patience`` [epochs] is each trial's early stopping;
    ``max_windows`` subsamples the training windows; ``heartbeat_interval`` and
    ``grace_period`` [s] apply to RDB storages; a heartbeat-stale trial is re-queued up to
    ``max_retry`` times. ``enqueue`` holds parameter dicts to evaluate first.
    """

    layer: str = "lstm"
    task: str = "classification"
    sampler: str = "gp"
    n_trials: int = 20
    seed: int = 0
    pruner: str = "median"
    n_startup_trials: int | None = None
    pruner_startup_trials: int = 3
    pruner_warmup_epochs: int = 2
    patience: int = 5
    max_windows: int | None = None
    residual: bool = False
    balanced_classes: bool = False
    device: str = "auto"
    heartbeat_interval: int = 10
    grace_period: int | None = 30
    max_retry: int = 2
    timeout_s: float | None = None
    enqueue: tuple[dict[str, Any], ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "layer", validate_layer(self.layer))
        validate_task(self.task)
        if self.sampler not in SAMPLERS:
            raise ValueError(f"sampler must be one of {SAMPLERS}, got {self.sampler!r}")
        if self.pruner not in PRUNERS:
            raise ValueError(f"pruner must be one of {PRUNERS}, got {self.pruner!r}")
        for name, lo in (
            ("n_trials", 0),
            ("seed", 0),
            ("pruner_startup_trials", 0),
            ("pruner_warmup_epochs", 0),
            ("patience", 0),
            ("heartbeat_interval", 1),
            ("max_retry", 0),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
        if self.n_startup_trials is not None and (
            not isinstance(self.n_startup_trials, int) or self.n_startup_trials < 0
        ):
            raise ValueError(
                f"n_startup_trials must be None or >= 0, got {self.n_startup_trials!r}"
            )
        if self.grace_period is not None and (
            not isinstance(self.grace_period, int) or self.grace_period <= self.heartbeat_interval
        ):
            raise ValueError(
                f"grace_period must be None or an integer > heartbeat_interval "
                f"({self.heartbeat_interval}), got {self.grace_period!r}"
            )
        if self.max_windows is not None and (
            not isinstance(self.max_windows, int) or self.max_windows < 16
        ):
            raise ValueError(
                f"max_windows must be None or an integer >= 16, got {self.max_windows!r}"
            )
        if self.timeout_s is not None and not self.timeout_s > 0:
            raise ValueError(f"timeout_s must be None or > 0, got {self.timeout_s!r}")

    @property
    def startup_trials(self) -> int:
        """Random trials before the sampler's model takes over."""
        if self.n_startup_trials is not None:
            return self.n_startup_trials
        return int(min(10, max(2, self.n_trials // 3)))

    def train_overrides(self) -> dict[str, Any]:
        """The training settings a trial takes from these settings."""
        return {
            "patience": self.patience,
            "device": self.device,
            "balanced_classes": self.balanced_classes,
        }

    def default_study_name(self) -> str:
        """``<layer>-<task>-<sampler>``, e.g. ``lstm-classification-gp``."""
        return f"{self.layer}-{self.task}-{self.sampler}"


# --------------------------------------------------------------------------------------
# Storage, sampler, pruner, study
# --------------------------------------------------------------------------------------
def resolve_storage(storage: str | os.PathLike | None, out_dir: str | os.PathLike) -> str:
    """The storage as a canonical string: an RDB URL or ``journal:ABSOLUTE_PATH``."""
    if storage is None:
        path = Path(out_dir).resolve() / DEFAULT_DB_NAME
        path.parent.mkdir(parents=True, exist_ok=True)
        return f"sqlite:///{path}"
    text = os.fspath(storage)
    if text.startswith("journal:"):
        path = Path(text[len("journal:") :]).expanduser()
        if not path.name:
            raise ValueError("storage 'journal:PATH' needs a file path after 'journal:'")
        path.resolve().parent.mkdir(parents=True, exist_ok=True)
        return f"journal:{path.resolve()}"
    if "://" in text:
        return _with_postgres_driver(text)
    suffix = Path(text).suffix.lower()
    if suffix == ".journal":
        return resolve_storage(f"journal:{text}", out_dir)
    if suffix in (".db", ".sqlite", ".sqlite3"):
        path = Path(text).expanduser().resolve()
        path.parent.mkdir(parents=True, exist_ok=True)
        return f"sqlite:///{path}"
    raise ValueError(
        f"storage must be None, an Optuna RDB URL (sqlite:///..., postgresql://...), "
        f"'journal:PATH', or a file ending in .db/.sqlite/.sqlite3/.journal; got {text!r}"
    )


def _with_postgres_driver(url: str) -> str:
    """``postgresql://`` names no driver, and SQLAlchemy 2.1 then wants psycopg 3; with only
    psycopg2 installed (the ``postgres`` extra) the URL gets ``+psycopg2``."""
    import importlib.util

    scheme, rest = url.split("://", 1)
    if scheme not in ("postgresql", "postgres"):
        return url
    if importlib.util.find_spec("psycopg") is None and importlib.util.find_spec("psycopg2"):
        return f"postgresql+psycopg2://{rest}"
    return f"postgresql://{rest}"


def open_storage(
    storage: str,
    *,
    heartbeat_interval: int = 10,
    grace_period: int | None = 30,
    max_retry: int = 2,
) -> Any:
    """An Optuna storage object for a :func:`resolve_storage` string.

    RDB storages get heartbeats and a callback that re-queues a heartbeat-stale trial
    (Optuna's ``RetryHeartbeatStaleTrialCallback``, formerly ``RetryFailedTrialCallback``).
    """
    import optuna
    from optuna.storages import JournalStorage, RDBStorage, RetryHeartbeatStaleTrialCallback
    from optuna.storages.journal import JournalFileBackend

    if storage.startswith("journal:"):
        return JournalStorage(JournalFileBackend(storage[len("journal:") :]))
    from sqlalchemy.exc import DBAPIError

    engine_kwargs: dict[str, Any] = {"pool_pre_ping": True}
    if storage.startswith("sqlite"):
        engine_kwargs = {"connect_args": {"timeout": 120}}
    # Workers that meet an empty database at the same moment race to create Optuna's tables;
    # the losers fail once with an integrity error and find the tables on the next try.
    for attempt in range(_SCHEMA_RETRIES):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                return RDBStorage(
                    storage,
                    engine_kwargs=engine_kwargs,
                    heartbeat_interval=heartbeat_interval,
                    grace_period=grace_period,
                    heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(
                        max_retry=max_retry
                    ),
                )
        except DBAPIError:
            if attempt == _SCHEMA_RETRIES - 1:
                raise
            time.sleep(0.5 * (attempt + 1) + 0.5 * np.random.default_rng().random())
    raise AssertionError("unreachable")


def make_sampler(name: str, seed: int, n_startup_trials: int) -> Any:
    """``"gp"`` (GPSampler), ``"tpe"`` (TPESampler) or ``"random"`` (RandomSampler)."""
    from optuna.samplers import GPSampler, RandomSampler, TPESampler

    if name == "gp":
        return GPSampler(
            seed=seed, n_startup_trials=n_startup_trials, warn_independent_sampling=False
        )
    if name == "tpe":
        return TPESampler(seed=seed, n_startup_trials=n_startup_trials)
    if name == "random":
        return RandomSampler(seed=seed)
    raise ValueError(f"sampler must be one of {SAMPLERS}, got {name!r}")


def make_pruner(settings: TuneSettings) -> Any:
    """A median pruner on the per-epoch validation loss, or none."""
    from optuna.pruners import MedianPruner, NopPruner

    if settings.pruner == "none":
        return NopPruner()
    return MedianPruner(
        n_startup_trials=settings.pruner_startup_trials,
        n_warmup_steps=settings.pruner_warmup_epochs,
    )


def open_study(settings: TuneSettings, storage: str, study_name: str, *, worker: int = 0) -> Any:
    """Create the study or load it (``load_if_exists``); worker ``k`` seeds its sampler with
    ``seed + k`` so that workers do not propose the same points (and a resumed study reseeds
    it by its number of trials, so that it does not repeat its first points)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    store = open_storage(
        storage,
        heartbeat_interval=settings.heartbeat_interval,
        grace_period=settings.grace_period,
        max_retry=settings.max_retry,
    )
    study = optuna.create_study(
        storage=store,
        study_name=study_name,
        direction="minimize",
        sampler=make_sampler(settings.sampler, settings.seed + worker, settings.startup_trials),
        pruner=make_pruner(settings),
        load_if_exists=True,
    )
    from optuna.trial import TrialState

    n_existing = len(
        study.get_trials(
            deepcopy=False,
            states=(TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL, TrialState.RUNNING),
        )
    )
    if n_existing:
        # A resumed study: a sampler seeded as before would replay its first random points.
        study.sampler = make_sampler(
            settings.sampler, settings.seed + worker + 7919 * n_existing, settings.startup_trials
        )
    if worker == 0 and not study.user_attrs.get("scara_pdm_settings"):
        study.set_user_attr("scara_pdm_settings", _settings_json(settings))
        for params in settings.enqueue:
            study.enqueue_trial(dict(params), skip_if_exists=True)
    return study


def _settings_json(settings: TuneSettings) -> dict[str, Any]:
    d = dataclasses.asdict(settings)
    d["enqueue"] = [dict(p) for p in settings.enqueue]
    return json.loads(json.dumps(d, default=str))


# --------------------------------------------------------------------------------------
# The objective
# --------------------------------------------------------------------------------------
class _StoppedByPruner(Exception):
    """Raised from the epoch callback to end a trial the pruner judged poor."""


@dataclass
class _BestKeeper:
    """Keeps the best estimator trained in this process (saves a retrain at the end)."""

    value: float = math.inf
    number: int | None = None
    estimator: Estimator | None = None


def make_objective(
    datasets: CurrentDataset | Sequence[CurrentDataset],
    settings: TuneSettings,
    space: SearchSpace,
    keeper: _BestKeeper | None = None,
) -> Any:
    """The Optuna objective: train with the trial's values, report every epoch's validation
    loss (pruning), return the best validation loss.

    Optuna's GPSampler learns only from completed trials, so a pruned trial would leave no
    trace and the same point would be proposed again; with ``sampler="gp"`` a trial the
    pruner stops is therefore completed with its best validation loss so far (a pessimistic
    value) and marked with the user attribute ``stopped_by_pruner``.
    """
    import optuna

    worker_id = f"{socket.gethostname()}:{os.getpid()}"
    complete_pruned = settings.sampler == "gp"

    def objective(trial: optuna.Trial) -> float:
        hp = space.suggest(trial)
        trial.set_user_attr("worker", worker_id)
        start = time.perf_counter()
        best_so_far = [math.inf]

        def on_epoch(rec: EpochRecord) -> None:
            value = rec.val_loss if math.isfinite(rec.val_loss) else 1e30
            best_so_far[0] = min(best_so_far[0], value)
            trial.report(value, rec.epoch)
            if trial.should_prune():
                trial.set_user_attr("epochs_trained", rec.epoch)
                trial.set_user_attr("wall_s", time.perf_counter() - start)
                if complete_pruned:
                    trial.set_user_attr("stopped_by_pruner", rec.epoch)
                    raise _StoppedByPruner
                raise optuna.TrialPruned(f"pruned at epoch {rec.epoch}")

        try:
            fit = fit_estimator(
                datasets,
                settings.layer,
                settings.task,
                hp,
                seed=settings.seed,
                max_windows=settings.max_windows,
                train_overrides=settings.train_overrides(),
                residual=settings.residual,
                callback=on_epoch,
            )
        except _StoppedByPruner:
            return float(best_so_far[0])
        res = fit.train
        trial.set_user_attr("epochs_trained", res.epochs_trained)
        trial.set_user_attr("best_epoch", res.best_epoch)
        trial.set_user_attr("wall_s", time.perf_counter() - start)
        best = res.history[res.best_epoch - 1] if res.best_epoch else None
        if best is not None and best.val_accuracy is not None:
            trial.set_user_attr("val_accuracy", best.val_accuracy)
        if not math.isfinite(res.best_val_loss):
            return float("nan")  # diverged: Optuna marks the trial FAIL
        if keeper is not None and res.best_val_loss < keeper.value:
            keeper.value, keeper.number, keeper.estimator = (
                res.best_val_loss,
                trial.number,
                (fit.estimator),
            )
        return float(res.best_val_loss)

    return objective


# --------------------------------------------------------------------------------------
# Running: one process or several
# --------------------------------------------------------------------------------------
def run_worker(
    datasets: CurrentDataset | Sequence[CurrentDataset],
    settings: TuneSettings,
    space: SearchSpace,
    storage: str,
    study_name: str,
    n_trials: int,
    *,
    worker: int = 0,
    progress: bool = False,
    keeper: _BestKeeper | None = None,
) -> Any:
    """Run ``n_trials`` trials of the study in this process; returns the study."""
    import optuna

    study = open_study(settings, storage, study_name, worker=worker)
    objective = make_objective(datasets, settings, space, keeper)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        study.optimize(
            objective,
            n_trials=n_trials,
            timeout=settings.timeout_s,
            catch=(ValueError,),
            show_progress_bar=progress,
        )
    return study


def _worker_entry(payload: dict[str, Any]) -> None:
    """Child-process entry of :func:`tune` with ``workers > 1``."""
    set_threads(payload["threads"])
    run_worker(
        payload["datasets"],
        payload["settings"],
        payload["space"],
        payload["storage"],
        payload["study_name"],
        payload["n_trials"],
        worker=payload["worker"],
    )


def split_trials(n_trials: int, workers: int) -> list[int]:
    """Share ``n_trials`` among ``workers`` (the first ones get the remainder)."""
    if workers < 1 or n_trials < 1:
        raise ValueError(f"workers and n_trials must be >= 1, got {workers} and {n_trials}")
    base, rest = divmod(n_trials, workers)
    return [base + (1 if k < rest else 0) for k in range(workers) if base + (k < rest) > 0]


@dataclass
class TuneResult:
    """A finished (or resumed) study's summary and its best estimator."""

    study_name: str
    storage: str
    settings: TuneSettings
    best_params: dict[str, Any]
    best_hyperparams: HyperParams
    best_value: float
    best_trial: int
    n_trials: int
    n_complete: int  # completed and not stopped by the pruner
    n_pruned: int  # pruned, or stopped by the pruner and completed (GP sampler)
    n_failed: int
    epochs_trained_total: int
    wall_s: float
    history: list[dict[str, Any]] = field(default_factory=list)
    estimator: Estimator | None = None
    estimator_path: Path | None = None

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (without the estimator)."""
        return {
            "study_name": self.study_name,
            "storage": _redact(self.storage),
            "layer": self.settings.layer,
            "task": self.settings.task,
            "sampler": self.settings.sampler,
            "n_trials": self.n_trials,
            "n_complete": self.n_complete,
            "n_pruned": self.n_pruned,
            "n_failed": self.n_failed,
            "best_trial": self.best_trial,
            "best_value": self.best_value,
            "best_params": self.best_params,
            "best_hyperparams": self.best_hyperparams.to_dict(),
            "best_epochs": (
                self.estimator.spec.info.get("epochs_trained")
                if self.estimator is not None
                else None
            ),
            "epochs_trained_total": self.epochs_trained_total,
            "wall_s": self.wall_s,
            "estimator_path": str(self.estimator_path) if self.estimator_path else None,
            "history": self.history,
        }


def _redact(url: str) -> str:
    """The storage URL without a password."""
    if "://" in url and "@" in url:
        scheme, rest = url.split("://", 1)
        creds, host = rest.rsplit("@", 1)
        user = creds.split(":", 1)[0]
        return f"{scheme}://{user}:***@{host}" if ":" in creds else url
    return url


def trial_history(study: Any) -> list[dict[str, Any]]:
    """Per trial: number, state, value, params, epochs trained, wall time (JSON-ready)."""
    from optuna.trial import TrialState

    rows = []
    for t in study.get_trials(deepcopy=False):
        value = None
        if t.state == TrialState.COMPLETE and t.value is not None and math.isfinite(t.value):
            value = float(t.value)
        last_value = None
        if t.intermediate_values:
            inter = t.intermediate_values[max(t.intermediate_values)]
            last_value = float(inter) if math.isfinite(inter) else None
        rows.append(
            {
                "number": t.number,
                "state": t.state.name,
                "value": value,
                "last_intermediate": last_value,
                "params": dict(t.params),
                "epochs_trained": int(t.user_attrs.get("epochs_trained", 0)),
                "wall_s": t.user_attrs.get("wall_s"),
                "worker": t.user_attrs.get("worker"),
                "retry_of": t.system_attrs.get("failed_trial"),
                "pruned": t.state == TrialState.PRUNED or "stopped_by_pruner" in t.user_attrs,
            }
        )
    return rows


def best_hyperparams(params: dict[str, Any], space: SearchSpace) -> HyperParams:
    """HyperParams from a trial's params; fixed dimensions of ``space`` fill the rest."""
    fixed = {name: values[0] for name, values in space.dimensions().items()}
    return HyperParams.from_dict({**fixed, **params})


def count_finished(study: Any) -> int:
    """Trials of the study that completed or were pruned (failed ones are not counted)."""
    from optuna.trial import TrialState

    return len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED)))


def tune(
    datasets: CurrentDataset | Sequence[CurrentDataset],
    settings: TuneSettings,
    space: SearchSpace | None = None,
    *,
    storage: str | os.PathLike | None = None,
    study_name: str | None = None,
    workers: int = 1,
    out_dir: str | os.PathLike = "runs/tune",
    total_trials: int | None = None,
    save: bool = True,
    build_estimator: bool = True,
    progress: bool = True,
) -> TuneResult:
    """Run ``settings.n_trials`` more trials of a study (created or resumed), then build the
    best estimator and, with ``save``, write it and a summary into ``out_dir``.

    ``total_trials``, when given, instead runs only as many trials as the study lacks to have
    that many completed or pruned ones (a rerun after an interruption finishes the budget).
    ``workers > 1`` starts that many local processes on the same study (the trials are shared
    out); other machines may join the same study with the same storage URL and name.
    ``build_estimator=False`` skips building (and saving) the best estimator, for workers whose
    study is finished elsewhere.
    """
    space = space or SearchSpace()
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 256:
        raise ValueError(f"workers must be an integer in 1..256, got {workers!r}")
    if total_trials is not None and (not isinstance(total_trials, int) or total_trials < 1):
        raise ValueError(f"total_trials must be None or an integer >= 1, got {total_trials!r}")
    out = Path(out_dir)
    url = resolve_storage(storage, out)
    name = study_name or settings.default_study_name()
    start = time.perf_counter()
    keeper = _BestKeeper()
    n_new = settings.n_trials
    study = None
    if total_trials is not None or workers > 1 or n_new == 0:
        study = open_study(settings, url, name)  # created once, before any workers race
        if total_trials is not None:
            n_new = max(0, total_trials - count_finished(study))
    if n_new == 0:
        pass
    elif workers == 1:
        study = run_worker(
            datasets, settings, space, url, name, n_new, progress=progress, keeper=keeper
        )
    else:
        total_threads = set_threads()
        ctx = mp.get_context("spawn")
        procs = []
        for k, n in enumerate(split_trials(n_new, workers)):
            payload = {
                "datasets": datasets,
                "settings": settings,
                "space": space,
                "storage": url,
                "study_name": name,
                "n_trials": n,
                "worker": k,
                "threads": max(1, total_threads // workers),
            }
            p = ctx.Process(target=_worker_entry, args=(payload,), name=f"tune-worker-{k}")
            p.start()
            procs.append(p)
        _wait_workers(procs, study, n_new, progress)
        bad = [p.exitcode for p in procs if p.exitcode != 0]
        if bad:
            raise RuntimeError(f"{len(bad)} tuning worker(s) exited with codes {bad}")
    assert study is not None
    return _finish(
        study,
        datasets,
        settings,
        space,
        url,
        name,
        keeper,
        out,
        save,
        build_estimator,
        time.perf_counter() - start,
    )


def _wait_workers(procs: list, study: Any, n_new: int, progress: bool) -> None:
    from optuna.trial import TrialState
    from tqdm.auto import tqdm

    done_states = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)
    before = len(study.get_trials(deepcopy=False, states=done_states))
    with tqdm(total=n_new, desc="trials", unit="trial", disable=not progress) as bar:
        while any(p.is_alive() for p in procs):
            time.sleep(1.0)
            done = len(study.get_trials(deepcopy=False, states=done_states)) - before
            bar.update(max(0, min(done, n_new) - bar.n))
        for p in procs:
            p.join()


def _finish(
    study: Any,
    datasets: CurrentDataset | Sequence[CurrentDataset],
    settings: TuneSettings,
    space: SearchSpace,
    url: str,
    name: str,
    keeper: _BestKeeper,
    out: Path,
    save: bool,
    build_estimator: bool,
    wall_s: float,
) -> TuneResult:
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False)
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    if not complete:
        raise RuntimeError(f"study {name!r} has no completed trial yet; run more trials")
    best = study.best_trial
    hp = best_hyperparams(best.params, space)
    estimator = None
    if not build_estimator:
        pass
    elif keeper.number == best.number and keeper.estimator is not None:
        estimator = keeper.estimator
    else:  # trained elsewhere: the same seed and data give the same weights again
        estimator = fit_estimator(
            datasets,
            settings.layer,
            settings.task,
            hp,
            seed=settings.seed,
            max_windows=settings.max_windows,
            train_overrides=settings.train_overrides(),
            residual=settings.residual,
        ).estimator
    epochs_total = sum(int(t.user_attrs.get("epochs_trained", 0)) for t in trials)
    result = TuneResult(
        study_name=name,
        storage=url,
        settings=settings,
        best_params=dict(best.params),
        best_hyperparams=hp,
        best_value=float(best.value),
        best_trial=best.number,
        n_trials=len(trials),
        n_complete=sum("stopped_by_pruner" not in t.user_attrs for t in complete),
        n_pruned=sum(
            t.state == TrialState.PRUNED or "stopped_by_pruner" in t.user_attrs for t in trials
        ),
        n_failed=sum(t.state == TrialState.FAIL for t in trials),
        epochs_trained_total=epochs_total,
        wall_s=wall_s,
        history=trial_history(study),
        estimator=estimator,
    )
    if save:
        stem = f"best-{settings.layer}-{settings.task}"
        if estimator is not None:
            result.estimator_path = estimator.save(out / f"{stem}.safetensors")
        with atomic_write(out / f"{stem}.json") as handle:
            handle.write(json.dumps(result.summary(), indent=2, default=_json_default).encode())
    return result


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    return str(value)


def model_display_name(layer: str, tuned: bool) -> str:
    """``"LSTM"`` or ``"BO-LSTM"``."""
    base = LAYER_DISPLAY[validate_layer(layer)]
    return f"BO-{base}" if tuned else base
