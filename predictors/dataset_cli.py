"""``scara-pdm dataset``: record or convert a labelled current data set."""

from __future__ import annotations

import argparse

from predictors.limits import MAX_SAMPLES_PER_STATE


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``dataset`` to ``scara-pdm``."""
    parser = subparsers.add_parser(
        "dataset",
        help="record the study's S1-S6 data set from the simulator, or convert a current log",
        description=(
            "Write one .npz data set of labelled currents: either the study's protocol recorded "
            "from ScaraCurrent-v0 (S1-S6, anti-pulse filtered to 20 Hz, chronological 80/20 "
            "split), or a measured log (the UR3 CobotOps file with 'ur3', or your own "
            "CSV / TSV / Parquet / NPZ)."
        ),
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--protocol",
        choices=["study", "maintenance"],
        help="record from the simulator: the study's S1-S6, or the health estimator's "
        "maintenance episodes (randomised robots run to failure and maintained at random "
        "wears, per-joint wear / RUL / obstruction labels)",
    )
    source.add_argument(
        "--from-log", metavar="PATH|ur3", help="convert a log file, or 'ur3' for UR3 CobotOps"
    )
    parser.add_argument("--out", required=True, metavar="FILE.npz", help="where to write")
    study = parser.add_argument_group("study protocol")
    study.add_argument(
        "--samples-per-state",
        type=int,
        default=10_000,
        metavar="N",
        help=f"filtered samples per state, 1..{MAX_SAMPLES_PER_STATE:,} (default 10000)",
    )
    study.add_argument("--seed", type=int, default=0, help="base seed of the resets (default 0)")
    study.add_argument(
        "--filter-n",
        type=int,
        default=12,
        metavar="N",
        help="anti-pulse filter block length, 3..14 (default 12)",
    )
    study.add_argument(
        "--randomize", action="store_true", help="draw a different robot of the class per episode"
    )
    study.add_argument(
        "--env-id",
        default="ScaraCurrent-v0",
        help="registered Gymnasium environment to record from",
    )
    study.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    health = parser.add_argument_group("maintenance protocol (the health estimator's data set)")
    health.add_argument(
        "--episodes", type=int, default=40, metavar="N", help="episodes, >= 1 (default 40)"
    )
    health.add_argument(
        "--first-seed",
        type=int,
        default=None,
        metavar="SEED",
        help="reset seed of the first episode (default: the data set's seed block, 1,000,000)",
    )
    health.add_argument(
        "--max-steps",
        type=int,
        default=None,
        metavar="N",
        help="cap on each episode's periods (default: the environment's time limit)",
    )
    health.add_argument(
        "--obstructed-fraction",
        type=float,
        default=0.25,
        metavar="F",
        help="that share of --episodes again, each with one obstruction for certain, in "
        "[0, 1] (default 0.25)",
    )
    add_log_options(parser, ur3_label=True)
    add_split_options(parser)
    parser.set_defaults(func=run_dataset)


#: The largest window a --windows range may reach [samples].
MAX_WINDOW = 100_000


def positive_hz(text: str) -> float:
    """An argparse type: a finite sample rate > 0 [Hz]."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a sample rate > 0 [Hz], got {text!r}")
    return value


def cv_text(text: str) -> str:
    """An argparse type: holdout, leave-one-group-out or group-kfold:K."""
    from predictors.datasets.splits import parse_cv

    try:
        kind, k = parse_cv(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err).removeprefix("--cv ")) from None
    return f"{kind}:{k}" if k else kind


def window_range(text: str) -> tuple[int, int]:
    """An argparse type: ``MIN-MAX`` window lengths [samples], 1 <= MIN <= MAX."""
    lo, sep, hi = text.partition("-")
    try:
        pair = (int(lo), int(hi if sep else lo))
    except ValueError:
        pair = (0, 0)
    if not (1 <= pair[0] <= pair[1] <= MAX_WINDOW):
        raise argparse.ArgumentTypeError(
            f"must be MIN-MAX window lengths in samples with 1 <= MIN <= MAX <= {MAX_WINDOW:,}, "
            f"e.g. 50-200; got {text!r}"
        )
    return pair


def add_log_options(parser: argparse.ArgumentParser, *, ur3_label: bool = False) -> None:
    """The options that read a user's log (``dataset``, ``study``, ``tune``)."""
    logs = parser.add_argument_group("logs (a CSV / TSV / Parquet / NPZ of columns)")
    logs.add_argument(
        "--label-column",
        metavar="NAME",
        help="label column"
        + (" (for ur3: Robot_ProtectiveStop (default) or grip_lost)" if ur3_label else ""),
    )
    logs.add_argument(
        "--time-column",
        metavar="NAME",
        help="time column (seconds or ISO 8601); it may restart in each segment",
    )
    logs.add_argument(
        "--channels",
        metavar="A,B,...",
        help="comma-separated current columns (default: every column of numbers but the label, "
        "time, segment and group columns, with a warning naming them; a column named t, time "
        "or timestamp must then be given as --time-column)",
    )
    logs.add_argument(
        "--sample-rate-hz",
        type=positive_hz,
        metavar="HZ",
        help="sample rate when the log has no time column [Hz]",
    )
    logs.add_argument(
        "--label-names", metavar="A,B,...", help="comma-separated label names, in index order"
    )
    logs.add_argument(
        "--segment-column",
        metavar="NAME",
        help="recording id column: windows never span two recordings",
    )
    logs.add_argument(
        "--group-column",
        metavar="NAME",
        help="the unit a train/test split never cuts (default: the segment column)",
    )
    logs.add_argument("--sep", metavar="CHAR", help="CSV separator (default: detected)")
    logs.add_argument("--decimal", default=None, metavar="CHAR", help="CSV decimal mark (.)")


def add_split_options(parser: argparse.ArgumentParser) -> None:
    """The options that choose the train/test split by groups (``dataset``, ``study``, ``tune``)."""
    split = parser.add_argument_group("split (groups: --group-column, else the segments)")
    split.add_argument(
        "--cv",
        type=cv_text,
        default=None,
        metavar="KIND",
        help="holdout (the data set's chronological split, the default), leave-one-group-out, "
        "or group-kfold:K (K >= 2, stratified by label)",
    )
    split.add_argument(
        "--test-groups",
        metavar="A,B",
        help="a fixed hold-out: these groups are the test part, every other group trains",
    )
    split.add_argument(
        "--allow-missing-classes",
        action="store_true",
        help="score a fold even when its training part lacks a class (refused otherwise)",
    )
    split.add_argument(
        "--validation",
        choices=("tail", "groups"),
        default=None,
        help="early stopping and BO validate on the tail of each training recording (tail, "
        "the default) or on whole training groups (groups)",
    )
    split.add_argument(
        "--val-rotations",
        type=int,
        default=None,
        metavar="N",
        help="with --validation groups: N disjoint choices of validation groups (default 1); "
        "BO scores each trial by its mean validation loss over them and the members of a "
        "seed ensemble (--ensemble-seeds) validate on them in turn",
    )


def log_options(args: argparse.Namespace) -> dict:
    """:func:`load_current_log`'s keyword arguments from the parsed log options."""
    return {
        "label_column": args.label_column,
        "time_column": args.time_column,
        "channels": _names(args.channels),
        "sample_rate_hz": args.sample_rate_hz,
        "label_names": _names(args.label_names),
        "segment_column": args.segment_column,
        "group_column": args.group_column,
        "sep": args.sep,
        "decimal": args.decimal,
    }


def split_options(args: argparse.Namespace):
    """The :class:`~predictors.datasets.splits.SplitSpec` of the parsed split options, or None
    when none was given (the data set's own, or hold-out)."""
    from predictors.datasets.splits import split_spec

    if (
        args.cv is None
        and args.test_groups is None
        and not args.allow_missing_classes
        and args.validation is None
        and args.val_rotations is None
    ):
        return None
    return split_spec(
        args.cv,
        test_groups=args.test_groups,
        allow_missing_classes=args.allow_missing_classes,
        validation=args.validation,
        val_rotations=args.val_rotations,
    )


def print_folds(ds, folds) -> None:
    """The folds of a split: test groups, classes left out, samples per label in each part."""
    from predictors.datasets.splits import fold_dataset, split_counts

    for fold in folds:
        counts = split_counts(fold_dataset(ds, fold))
        cells = ", ".join(
            f"{label} {c['train']}/{c['validation']}/{c['test']}" for label, c in counts.items()
        )
        print(f"fold {fold.index}: test groups {', '.join(fold.test_groups)}")
        print(f"  samples per label (train/validation/test): {cells}")
        if fold.untrained_classes:
            print(f"  not trained on: {', '.join(fold.untrained_classes)}")


def _names(text: str | None) -> list[str] | None:
    if text is None:
        return None
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ValueError(f"expected a comma-separated list of names, got {text!r}")
    return names


def run_dataset(args: argparse.Namespace) -> int:
    """Build the data set the arguments ask for, save it, print a summary; return the exit code."""
    import sys
    import warnings

    from predictors.datasets import (  # here, not at the top: keeps numpy off --help
        ChannelsPickedWarning,
        DroppedRowsWarning,
        load_current_log,
        load_ur3_cobotops,
        record_study_dataset,
    )
    from predictors.datasets.atomic import check_output_path
    from predictors.datasets.splits import SplitSpec, fold_dataset, make_folds

    out = check_output_path(args.out)
    if args.protocol == "maintenance":
        return _run_maintenance(args, out)
    spec = split_options(args)  # bad split options fail before the recording or conversion
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DroppedRowsWarning)
        warnings.simplefilter("always", ChannelsPickedWarning)
        if args.protocol == "study":
            ds = record_study_dataset(
                seed=args.seed,
                samples_per_state=args.samples_per_state,
                filter_n=args.filter_n,
                env_kwargs={"randomize": True} if args.randomize else None,
                progress=not args.no_progress,
                env_id=args.env_id,
            )
        elif args.from_log.lower() == "ur3":
            ds = load_ur3_cobotops(label=args.label_column or "Robot_ProtectiveStop")
        else:
            options = log_options(args)
            options["decimal"] = options["decimal"] or "."
            ds = load_current_log(args.from_log, **options)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    folds = make_folds(ds, spec or SplitSpec(), check=spec is not None)
    if spec is not None:
        if len(folds) == 1:  # a fixed hold-out is stored as the data set's split
            ds = fold_dataset(ds, folds[0], spec)
        ds.meta["cv"] = spec.to_dict()
    elif folds[0].untrained_classes or folds[0].untested_classes:
        missing = [
            f"{what} {list(names)}"
            for what, names in (
                ("never trains on", folds[0].untrained_classes),
                ("never tests", folds[0].untested_classes),
            )
            if names
        ]
        print(
            f"warning: the data set's split ({ds.meta.get('split_rule', 'as saved')}) "
            f"{' and '.join(missing)}"
            + (": a study on it is refused" if folds[0].untrained_classes else "")
            + "; split by recordings with --cv leave-one-group-out or group-kfold:K (with "
            "--segment-column or --group-column naming them) or --test-groups",
            file=sys.stderr,
        )
    path = ds.save(out)
    print(ds.summary())
    if spec is not None:
        print(f"split: {spec.rule(ds.meta.get('columns', {}).get('group_column'))}")
        if len(folds) > 1:
            print(
                "(the train / test counts above are the saved chronological split, used "
                f"only with --cv holdout; study and tune take these {len(folds)} folds)"
            )
        print_folds(ds, folds)
    if "credit" in ds.meta:
        print(f"data: {ds.meta['credit']}")
    print(f"written: {path}")
    return 0


def _run_maintenance(args: argparse.Namespace, out) -> int:
    """Record the health estimator's data set (:func:`agents.health_data.record_health_dataset`:
    its behaviour policy lives with the agents, the command line joins both layers)."""
    from agents.health_data import HealthRecording, record_health_dataset
    from agents.seeds import DATASET

    recording = HealthRecording(
        n_episodes=args.episodes,
        first_seed=DATASET if args.first_seed is None else args.first_seed,
        filter_n=args.filter_n,
        max_steps=args.max_steps,
        obstructed_fraction=args.obstructed_fraction,
    )
    ds = record_health_dataset(recording, env_id=args.env_id, progress=not args.no_progress)
    path = ds.save(out)
    print(ds.summary())
    print(f"written: {path}")
    return 0
