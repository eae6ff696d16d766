"""The study on a real robot's log: UR3 CobotOps (Tyrovolas et al., UCI ML Repository 2024,
doi:10.24432/C5J891, CC BY 4.0), about 1 Hz, six joint currents.

Next-step current regression of each joint against the naive "same as last sample" forecast,
and protective-stop classification (a rare label: balanced accuracy is printed beside
accuracy). ``--cv group-kfold:5`` runs every model on five folds of whole segments (the
recordings between the log's time gaps); the figures are then means over the folds.

Last lines: ``bo_lstm_r2_over_naive: X`` (the mean over joints of BO-LSTM's R² minus the naive
forecast's), ``bo_lstm_minus_minirocket_accuracy: X`` (BO-LSTM's protective-stop *balanced*
accuracy minus MiniRocket's, on the same folds) and ``bo_lstm_r2: X`` (BO-LSTM's mean R²).

    python benchmarks/study_ur3.py                  # quick preset (minutes)
    python benchmarks/study_ur3.py --cv group-kfold:5 --validation groups
    python benchmarks/study_ur3.py --preset full
    python benchmarks/study_ur3.py --layers lstm --cv leave-one-group-out --validation groups \
        --ensemble-seeds 3

``--ensemble-seeds K`` fits every recurrent model as a seed ensemble of K networks (the study's
``ensemble_size``, as ``scara-pdm study --ensemble-seeds K``) and prints its members' accuracy
and R² (mean ± sd over seeds); ``--layers``, ``--trials`` and ``--max-windows`` override the
preset as ``scara-pdm study``'s do (the goal lines need ``lstm``).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from predictors.datasets import split_spec  # noqa: E402
from predictors.model_cli import add_ensemble_option, ensemble_seeds, trial_ensembles  # noqa: E402
from predictors.models import validate_layer  # noqa: E402
from predictors.study import UR3_CREDIT_LINE, StudyPreset, get_preset, run_study  # noqa: E402
from predictors.tuning import model_display_name  # noqa: E402


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line, checked (a bad value exits with one line naming the option)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--preset", default="quick", choices=("quick", "full"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/bench/study_ur3")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--cv", default="holdout", help="holdout, leave-one-group-out, group-kfold:K")
    ap.add_argument("--validation", default="tail", choices=("tail", "groups"))
    ap.add_argument("--layers", default="rnn,lstm,bilstm", help="subset of rnn,lstm,bilstm")
    ap.add_argument("--trials", type=int, default=None, help="BO trials per model (the preset's)")
    ap.add_argument("--max-windows", type=int, default=None, help="training windows per fit cap")
    add_ensemble_option(ap, "every recurrent model (the hand-tuned twins and BO's)")
    args = ap.parse_args(argv)
    try:
        args.ensemble_seeds = ensemble_seeds(args)
        args.trial_ensembles = trial_ensembles(args)
        args.layers = [validate_layer(x.strip()) for x in args.layers.split(",") if x.strip()]
    except ValueError as err:
        ap.error(str(err))
    if "lstm" not in args.layers:
        ap.error(f"--layers must include lstm (the goal lines are BO-LSTM's), got {args.layers}")
    if args.trials is not None and args.trials < 1:
        ap.error(f"--trials must be >= 1, got {args.trials}")
    if args.max_windows is not None and args.max_windows < 16:
        ap.error(f"--max-windows must be >= 16, got {args.max_windows}")
    return args


def preset_of(args: argparse.Namespace) -> StudyPreset:
    """The preset with the command line's seed ensemble, trial budget and window cap."""
    sizes = {
        "ensemble_size": args.ensemble_seeds,
        "trial_ensemble": args.trial_ensembles,
        "n_trials": args.trials,
        "max_train_windows": args.max_windows,
    }
    return dataclasses.replace(
        get_preset(args.preset), **{k: v for k, v in sizes.items() if v is not None}
    )


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    spec = split_spec(args.cv, validation=args.validation)
    res = run_study(
        preset_of(args),
        "ur3",
        args.out,
        seed=args.seed,
        threads=args.threads,
        cv=spec,
        layers=args.layers,
    )
    names = res["meta"]["models"]
    chans = res["meta"]["data"]["channel_names"]
    print(f"\nData: {UR3_CREDIT_LINE}")
    print(
        f"Next-step regression on the test part ({res['meta']['n_test_targets']['regression']} "
        f"targets): R² per joint, RMSE [A] in brackets"
    )
    print(f"{'model':<11} " + " ".join(f"{c:>17}" for c in chans) + f" {'mean R2':>8}")
    for n in names:
        reg = res[n].get("regression")
        if reg:
            cells = " ".join(f"{reg[c]['r2']:>8.4f} ({reg[c]['rmse']:.3f})" for c in chans)
            print(f"{n:<11} {cells} {res[n]['regression_mean']['r2']:>8.4f}")
    print(
        f"\nProtective-stop classification on the test part "
        f"({res['meta']['n_test_targets']['classification']} targets)"
    )
    print(
        f"{'model':<11} {'accuracy':>9} {'balanced':>9} {'macro F1':>9} {'incorrect':>9} {'ECE':>7}"
    )
    for n in names:
        c = res[n].get("classification")
        if c:
            print(
                f"{n:<11} {c['accuracy']:>9.4f} {c['balanced_accuracy']:>9.4f} "
                f"{c['macro_f1']:>9.4f} {c['n_incorrect']:>9} {c['ece']:>7.4f}"
            )
    for layer in args.layers:
        name = model_display_name(layer, True)
        b = res[name]["bo"]
        print(
            f"{name}: trials {b['n_trials']}, final epochs {b['final_epochs']} vs "
            f"hand-tuned {b['hand_tuned_epochs']}, epochs over all trials "
            f"{b['epochs_trained_total']}"
        )
    if args.ensemble_seeds > 1:
        print(f"\nSeed ensembles of {args.ensemble_seeds}: members' scores, mean ± sd over seeds")
        for n in names:
            for key, entry in (
                ("accuracy", res[n].get("classification")),
                ("r2", res[n].get("regression_mean")),
            ):
                if entry and f"member_{key}" in entry:
                    print(
                        f"{n:<11} {key:<9} ensemble {entry[key]:.4f}, members "
                        f"{entry[f'member_{key}_mean']:.4f} ± {entry[f'member_{key}_sd']:.4f}"
                    )
    print(f"results in {args.out}")
    print(f"split: {res['cv']['rule']}")
    print(f"bo_lstm_r2_over_naive: {res['BO-LSTM']['r2_over_naive']:.4f}")
    bo, rocket = res["BO-LSTM"]["classification"], res["MiniRocket"]["classification"]
    print(
        "bo_lstm_minus_minirocket_accuracy: "
        f"{bo['balanced_accuracy'] - rocket['balanced_accuracy']:.4f}"
    )
    print(f"bo_lstm_r2: {res['BO-LSTM']['regression_mean']['r2']:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
