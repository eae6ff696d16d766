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
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from predictors.datasets import split_spec  # noqa: E402
from predictors.study import UR3_CREDIT_LINE, run_study  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--preset", default="quick", choices=("quick", "full"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/bench/study_ur3")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--cv", default="holdout", help="holdout, leave-one-group-out, group-kfold:K")
    ap.add_argument("--validation", default="tail", choices=("tail", "groups"))
    args = ap.parse_args()
    spec = split_spec(args.cv, validation=args.validation)
    res = run_study(args.preset, "ur3", args.out, seed=args.seed, threads=args.threads, cv=spec)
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
    for layer in ("RNN", "LSTM", "BiLSTM"):
        b = res[f"BO-{layer}"]["bo"]
        print(
            f"BO-{layer}: trials {b['n_trials']}, final epochs {b['final_epochs']} vs "
            f"hand-tuned {b['hand_tuned_epochs']}, epochs over all trials "
            f"{b['epochs_trained_total']}"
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
