"""Recurrent estimators against MiniRocket on a log with several recordings per class,
leave-one-recording-out: do the front-end and the normalisation per recording earn the LSTM
its place on logs like a user's own?

The log is made from the simulator like a user's fast three-phase log: the study's six states
S1-S6, phase currents (``sensor_mode="abc"``, 12 channels) at a 1 kHz ADC, anti-pulse filter
N = 4 (250 Hz), and ``randomize=True``, so that every episode is another robot of the class
(payload, friction, motor constants, sensor gains and offsets). Recording ``r`` of every state
is ``record_study_dataset(seed=first_seed + r)``; fold ``r`` trains on the other recordings
of every state and tests on recording ``r`` of every state (sklearn's ``LeaveOneGroupOut``
over the recording index). All models are scored on the same test targets: the samples that
end a window of the longest model's length.

Models: MiniRocket + ridge (:class:`~predictors.baselines.MiniRocketRidge`); the plain LSTM
(Eq. 4 as the study's, no front-end, global scaling); the LSTM with the learned front-end
(strided convolutions); the same with the causal normalisation per recording; and the seed
ensemble of the front-end LSTM (the mean of its seeds' probabilities). Each figure is the mean accuracy over folds,
given as mean ± sd over ``--seeds`` training seeds (MiniRocket: its kernels' seed).

The models' settings below were chosen on recordings of seeds 100-102 (one fold, one seed:
the normalisation's mode, the front-end's stride, epochs and windows per fit); the reported
figure uses recordings of seeds 0-4 (the default) and was run once.

    python benchmarks/recurrent_vs_minirocket.py --threads 1

Last lines: ``front_lstm_minus_minirocket_accuracy: X`` and ``front_lstm_accuracy_sd: X``.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from predictors.baselines import MiniRocketRidge  # noqa: E402
from predictors.datasets import CurrentDataset  # noqa: E402
from predictors.datasets.study_protocol import record_study_dataset  # noqa: E402
from predictors.estimator import HyperParams, build_windows, fit_estimator  # noqa: E402
from predictors.training import set_threads  # noqa: E402

#: The simulated sensor: phase currents at a fast ADC, every episode another robot.
ENV_KWARGS = {"randomize": True, "sensor_mode": "abc", "adc_rate": "plc_fast", "physics_rate": 4000}
#: Anti-pulse block length: 1 kHz ADC to 250 Hz samples.
FILTER_N = 4
#: Filtered samples per recording [samples] (6 s at 250 Hz).
SAMPLES_PER_RECORDING = 1500
#: Training windows per fit, evenly subsampled (bounds the CPU time of a fold).
MAX_TRAIN_WINDOWS = 2000
#: Training windows per recurrent fit (their CPU time bounds a run to about 15 minutes).
MAX_RECURRENT_WINDOWS = 1200
#: MiniRocket's feature budget and window [samples].
MINIROCKET_KERNELS = 10_000
MINIROCKET_WINDOW = 200
#: The plain LSTM: the study's Eq. 4 on a window of the quick preset's range.
PLAIN = HyperParams(
    learning_rate=3e-3, hidden_size=64, dropout=0.1, batch_size=64, epochs=12, window=50
)
#: The LSTM with the front-end: a 1 s window (several electrical periods), seen by the cell
#: as 16 steps of 16 samples each.
FRONT = dataclasses.replace(
    PLAIN, window=250, front_channels=32, front_kernel=8, front_stride=4, front_layers=2
)
#: The same with the causal normalisation per recording (running mean taken out).
FRONT_NORM = dataclasses.replace(FRONT, recording_norm="center")


def record_log(first_seed: int, n_recordings: int) -> tuple[list[CurrentDataset], int]:
    """One data set per recording index (every state once), all rows training rows."""
    out = []
    for r in range(n_recordings):
        ds = record_study_dataset(
            seed=first_seed + r,
            samples_per_state=SAMPLES_PER_RECORDING,
            filter_n=FILTER_N,
            env_kwargs=ENV_KWARGS,
            progress=False,
            test_fraction=0.0,
        )
        out.append(ds)
    return out, len(out[0].label_names)


def merge(parts: list[CurrentDataset]) -> CurrentDataset:
    """The recordings as one training data set (segments kept apart)."""
    segs, ts, offset, clock = [], [], 0, 0.0
    for ds in parts:
        segs.append(ds.segment + offset)
        ts.append(ds.t + clock)
        offset += int(ds.segment.max()) + 1
        clock = float(ts[-1][-1]) + 1.0
    first = parts[0]
    return CurrentDataset(
        x=np.concatenate([d.x for d in parts]),
        y=np.concatenate([d.y for d in parts]),
        t=np.concatenate(ts),
        segment=np.concatenate(segs),
        split=np.zeros(sum(len(d) for d in parts), dtype=np.uint8),
        channel_names=first.channel_names,
        label_names=first.label_names,
        sample_rate_hz=first.sample_rate_hz,
        meta={"source": "simulator", "filter": {"name": "anti_pulse_average", "n": FILTER_N}},
    )


def windows_on(ds: CurrentDataset, window: int, keys: np.ndarray) -> tuple[np.ndarray, ...]:
    """Test windows of ``ds`` whose target keys are in ``keys``, in the order of ``keys``."""
    X, y, _, k = build_windows(ds, window, "classification", 0, return_keys=True)
    pos = {int(v): i for i, v in enumerate(k)}
    idx = np.array([pos[int(v)] for v in keys])
    return X[idx], y[idx]


def common_keys(ds: CurrentDataset, windows: list[int]) -> np.ndarray:
    """Target keys that every window length has (those ending a window of the longest)."""
    sets = [set(build_windows(ds, w, "classification", 0, return_keys=True)[3]) for w in windows]
    return np.array(sorted(set.intersection(*sets)), dtype=np.int64)


def run(first_seed: int, n_recordings: int, seeds: list[int]) -> dict[str, np.ndarray]:
    """Accuracy per (seed, fold) for every model."""
    from sklearn.model_selection import LeaveOneGroupOut

    parts, n_classes = record_log(first_seed, n_recordings)
    groups = np.arange(n_recordings)
    folds = list(LeaveOneGroupOut().split(groups, groups=groups))
    names = ("minirocket", "plain_lstm", "front_lstm", "front_norm_lstm", "front_lstm_ensemble")
    acc = {n: np.full((len(seeds), len(folds)), np.nan) for n in names}
    for f, (train_idx, test_idx) in enumerate(folds):
        train = merge([parts[i] for i in train_idx])
        test = merge([parts[i] for i in test_idx])
        keys = common_keys(test, [MINIROCKET_WINDOW, PLAIN.window, FRONT.window])
        Xm, y_true = windows_on(test, MINIROCKET_WINDOW, keys)
        Xp, _ = windows_on(test, PLAIN.window, keys)
        Xtr, ytr, _ = build_windows(
            train, MINIROCKET_WINDOW, "classification", 0, max_windows=MAX_TRAIN_WINDOWS
        )
        probs = []
        for s, seed in enumerate(seeds):
            t0 = time.perf_counter()
            mr = MiniRocketRidge(n_kernels=MINIROCKET_KERNELS, seed=seed).fit(Xtr, ytr, n_classes)
            acc["minirocket"][s, f] = float(np.mean(mr.predict(Xm) == y_true))
            plain = fit_estimator(
                train, "lstm", "classification", PLAIN, seed=seed, max_windows=MAX_RECURRENT_WINDOWS
            ).estimator
            acc["plain_lstm"][s, f] = float(np.mean(plain.predict(Xp) == y_true))
            front = fit_estimator(
                train, "lstm", "classification", FRONT, seed=seed, max_windows=MAX_RECURRENT_WINDOWS
            ).estimator
            Xf, _ = windows_on(test, FRONT.window, keys)
            p = front.predict_proba(Xf)
            probs.append(p)
            normed = fit_estimator(
                train,
                "lstm",
                "classification",
                FRONT_NORM,
                seed=seed,
                max_windows=MAX_RECURRENT_WINDOWS,
            ).estimator
            test_normed = dataclasses.replace(
                test, x=normed.spec.recording_norm.apply_dataset(test).x
            )
            Xn, _ = windows_on(test_normed, FRONT.window, keys)
            acc["front_norm_lstm"][s, f] = float(np.mean(normed.predict(Xn) == y_true))
            acc["front_lstm"][s, f] = float(np.mean(p.argmax(axis=1) == y_true))
            acc["front_lstm_ensemble"][s, f] = float(
                np.mean(np.mean(probs, axis=0).argmax(axis=1) == y_true)
            )
            print(
                f"fold {f} seed {seed}: "
                + " ".join(f"{n} {acc[n][s, f]:.3f}" for n in names)
                + f" ({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
    return acc


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--first-seed", type=int, default=0, help="seed of recording 0")
    parser.add_argument("--recordings", type=int, default=5, help="recordings per state (>= 2)")
    parser.add_argument("--seeds", type=int, default=3, help="training seeds (>= 2)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args(argv)
    if args.recordings < 2 or args.seeds < 2 or args.first_seed < 0:
        raise SystemExit("--recordings and --seeds must be >= 2, --first-seed >= 0")
    set_threads(args.threads)
    start = time.perf_counter()
    acc = run(args.first_seed, args.recordings, list(range(args.seeds)))
    print(f"recordings per state: {args.recordings} (seeds {args.first_seed}..)")
    print("mean accuracy over leave-one-recording-out folds, mean ± sd over training seeds:")
    means = {}
    for name, a in acc.items():
        per_seed = a.mean(axis=1)
        means[name] = per_seed
        if name == "front_lstm_ensemble":  # the ensemble of all seeds is the last row
            print(f"  {name:20s} {per_seed[-1]:.3f} (all {len(per_seed)} seeds averaged)")
            continue
        print(
            f"  {name:20s} {statistics.mean(per_seed):.3f} ± {statistics.stdev(per_seed):.3f}"
            f"  folds {np.round(a.mean(axis=0), 3).tolist()}"
        )
    print(f"wall_s: {time.perf_counter() - start:.0f}")
    diff = statistics.mean(means["front_lstm"]) - statistics.mean(means["minirocket"])
    print(
        f"plain_lstm_minus_minirocket_accuracy: "
        f"{statistics.mean(means['plain_lstm']) - statistics.mean(means['minirocket']):.3f}"
    )
    print(f"front_lstm_minus_minirocket_accuracy: {diff:.3f}")
    print(f"front_lstm_accuracy_sd: {statistics.stdev(means['front_lstm']):.3f}")


if __name__ == "__main__":
    main()
