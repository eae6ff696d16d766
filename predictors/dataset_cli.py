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
    source.add_argument("--protocol", choices=["study"], help="record from the simulator")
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
    logs = parser.add_argument_group("logs")
    logs.add_argument(
        "--label-column",
        metavar="NAME",
        help="label column (for ur3: Robot_ProtectiveStop (default) or grip_lost)",
    )
    logs.add_argument("--time-column", metavar="NAME", help="time column (seconds or ISO 8601)")
    logs.add_argument(
        "--channels",
        metavar="A,B,...",
        help="comma-separated current columns (default: every column of numbers but the label, "
        "time and segment columns; a column named t, time or timestamp must then be given as "
        "--time-column)",
    )
    logs.add_argument(
        "--sample-rate-hz",
        type=float,
        metavar="HZ",
        help="sample rate when the log has no time column",
    )
    logs.add_argument(
        "--label-names", metavar="A,B,...", help="comma-separated label names, in index order"
    )
    logs.add_argument("--segment-column", metavar="NAME", help="recording id column")
    logs.add_argument("--sep", metavar="CHAR", help="CSV separator (default: detected)")
    logs.add_argument("--decimal", default=".", metavar="CHAR", help="CSV decimal mark")
    parser.set_defaults(func=run_dataset)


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
        DroppedRowsWarning,
        load_current_log,
        load_ur3_cobotops,
        record_study_dataset,
    )
    from predictors.datasets.atomic import check_output_path

    out = check_output_path(args.out)  # before the recording or conversion, not after it
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DroppedRowsWarning)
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
            ds = load_current_log(
                args.from_log,
                label_column=args.label_column,
                time_column=args.time_column,
                channels=_names(args.channels),
                sample_rate_hz=args.sample_rate_hz,
                label_names=_names(args.label_names),
                segment_column=args.segment_column,
                sep=args.sep,
                decimal=args.decimal,
            )
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    path = ds.save(out)
    print(ds.summary())
    if "credit" in ds.meta:
        print(f"data: {ds.meta['credit']}")
    print(f"written: {path}")
    return 0
