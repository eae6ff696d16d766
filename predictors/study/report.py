"""The study's Markdown report, rendered from a results dict alone (so that it can be
rendered again from ``results.json``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def _fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def _sd(entry: dict[str, Any], key: str, n_folds: int) -> str:
    """`` ± sd (folds a, b, ...)`` over cross-validation folds; nothing for one fold."""
    if n_folds < 2 or f"{key}_sd" not in entry:
        return ""
    folds = entry.get(f"fold_{key}") or []
    return f" ± {entry[f'{key}_sd']:.4f} (folds {', '.join(f'{v:.3f}' for v in folds)})"


def members_text(entry: dict[str, Any], key: str) -> str:
    """`` (members 0.9 ± 0.01 over K seeds)`` for a seed ensemble's entry, else nothing."""
    if f"member_{key}" not in entry:
        return ""
    n = len(entry[f"member_{key}"])
    return (
        f" (members {entry[f'member_{key}_mean']:.4f} ± {entry[f'member_{key}_sd']:.4f} "
        f"over {n} seeds)"
    )


def split_section(cv: dict[str, Any]) -> list[str]:
    """The split rule, each fold's groups and the train / validation / test samples per label."""
    folds = cv["folds"]
    lines = [
        "",
        "## Split",
        "",
        f"Rule: {cv['rule']}.",
        f"Groups: {cv.get('group_column') or 'segments'}; folds: {cv['n_folds']}. "
        "Counts are samples per label, train / validation / test"
        + (
            f" (validation: the last {cv['validation_tail_fraction']:g} of each training "
            "recording, as windows validate)."
            if cv.get("validation_tail_fraction")
            else " (validation: whole training groups)."
        ),
        "",
    ]
    if len(folds) > 1:
        lines += ["| fold | test groups | validation groups |", "|---|---|---|"]
        for f in folds:
            lines.append(f"| {f['index']} | {_groups(f['test_groups'])} | {_validation(f)} |")
        lines.append("")
    labels = list(folds[0]["counts"])
    head = (
        " | ".join(f"fold {f['index']}" for f in folds) if len(folds) > 1 else "train / val. / test"
    )
    lines += [f"| label | {head} |", "|---|" + "---|" * len(folds)]
    for label in labels:
        cells = []
        for f in folds:
            c = f["counts"][label]
            cells.append(f"{c['train']} / {c['validation']} / {c['test']}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    for f in folds:
        if f.get("untrained_classes"):
            lines.append(
                f"\n- fold {f['index']}: classes {f['untrained_classes']} are not trained on "
                "(allowed by --allow-missing-classes)"
            )
        if f.get("untested_classes") and len(folds) == 1:
            lines.append(f"\n- classes {f['untested_classes']} are not tested")
    return lines


#: At most this many group names are listed in a cell of the report.
_MAX_GROUPS_SHOWN = 12


def _groups(names: list[str]) -> str:
    shown = ", ".join(names[:_MAX_GROUPS_SHOWN])
    return shown + (
        f" (+{len(names) - _MAX_GROUPS_SHOWN})" if len(names) > _MAX_GROUPS_SHOWN else ""
    )


def _validation(fold: dict[str, Any]) -> str:
    """A fold's validation groups; rotations (several choices, in turn) joined by ``|``."""
    rotations = fold.get("validation_rotations") or []
    if len(rotations) > 1:
        return " \\| ".join(_groups(r) for r in rotations)
    return _groups(fold["validation_groups"]) or "(tail)"


def ensemble_section(results: dict[str, Any], names: list[str]) -> list[str]:
    """The seed ensembles against their members: each ensemble's score, the members' mean
    ± sd over seeds and each member's score (nothing when no model is an ensemble)."""
    rows = []
    for n in names:
        for label, part, key in (
            ("accuracy", "classification", "accuracy"),
            ("mean R²", "regression_mean", "r2"),
        ):
            entry = results[n].get(part) or {}
            if f"member_{key}" in entry:
                members = ", ".join(
                    f"{s}: {v:.4f}"
                    for s, v in zip(entry["ensemble_seeds"], entry[f"member_{key}"], strict=True)
                )
                rows.append(
                    f"| {n} | {label} | {_fmt(entry[key])} | "
                    f"{_fmt(entry[f'member_{key}_mean'])} ± {_fmt(entry[f'member_{key}_sd'])} | "
                    f"{members} |"
                )
    if not rows:
        return []
    return [
        "",
        "## Seed ensembles",
        "",
        "Each ensemble averages its members' outputs; the members are scored alone on the same "
        "test targets (mean ± sd over seeds; a member's score is its mean over folds).",
        "",
        "| model | score | ensemble | members mean ± sd | member by seed |",
        "|---|---|---|---|---|",
        *rows,
    ]


def render_report(results: dict[str, Any]) -> str:
    """The Markdown report of a results dict."""
    meta = results["meta"]
    data = meta["data"]
    names = meta["models"]
    n_folds = (results.get("cv") or {}).get("n_folds", 1)
    lines = [
        f"# Study report: preset `{meta['preset']['name']}`, seed {meta['seed']}",
        "",
        f"Data: {data.get('source')} - {data['n_samples']} samples x "
        f"{len(data['channel_names'])} channels at {data['sample_rate_hz']:.4g} Hz "
        + (
            f"(train {data['n_train']}, test {data['n_test']}, {data['n_segments']} segments)."
            if n_folds < 2
            else f"({data['n_segments']} segments, cross-validated over {n_folds} folds)."
        ),
    ]
    if data.get("credit"):
        lines += ["", f"Data set credit: {data['credit']}."]
    lines += [
        "",
        f"Scoring: {meta['scoring']}; test targets: {meta['n_test_targets']}.",
        f"Wall time: {meta['wall_s']:.0f} s with {meta['machine'].get('torch_threads')} torch "
        f"thread(s) on {meta['machine']['cpus']} CPUs.",
        "",
    ]
    for note in meta["notes"]:
        lines.append(f"- {note}")
    if results.get("cv"):
        lines += split_section(results["cv"])
    if "classification" in meta["tasks"]:
        lines += [
            "",
            "## State classification (test part)",
            "",
            "| model | accuracy | incorrect | balanced acc. | macro F1 | ECE |",
            "|---|---|---|---|---|---|",
        ]
        for n in names:
            c = results[n].get("classification")
            if c:
                lines.append(
                    f"| {n} | {_fmt(c['accuracy'])}{_sd(c, 'accuracy', n_folds)} | "
                    f"{c['n_incorrect']} | "
                    f"{_fmt(c['balanced_accuracy'])} | {_fmt(c['macro_f1'])} | "
                    f"{_fmt(c['ece'])} |"
                )
    if "regression" in meta["tasks"]:
        chans = data["channel_names"]
        lines += [
            "",
            "## Next-step current regression (test part)",
            "",
            "RMSE and MAE in the currents' unit; R² per joint.",
            "",
            "| model | "
            + " | ".join(f"{c} RMSE / MAE / R²" for c in chans)
            + " | mean R² | mean R² - naive |",
            "|---|" + "---|" * (len(chans) + 2),
        ]
        for n in names:
            r = results[n].get("regression")
            if r:
                cells = [
                    f"{_fmt(r[c]['rmse'])} / {_fmt(r[c]['mae'])} / {_fmt(r[c]['r2'])}"
                    for c in chans
                ]
                lines.append(
                    f"| {n} | " + " | ".join(cells) + f" | "
                    f"{_fmt(results[n]['regression_mean']['r2'])}"
                    f"{_sd(results[n]['regression_mean'], 'r2', n_folds)} | "
                    f"{_fmt(results[n].get('r2_over_naive'))} |"
                )
    lines += ensemble_section(results, names)
    bo_rows = [
        (n, t, results[n]["bo"]["per_task"][t])
        for n in names
        if "bo" in results[n]
        for t in results[n]["bo"]["per_task"]
    ]
    if bo_rows:
        lines += [
            "",
            "## Bayesian optimisation",
            "",
            "Final epochs: epochs the selected model trained (early stopping); the "
            "hand-tuned twin trains its fixed epochs. Total epochs: over all trials."
            + (
                " The rows are fold 0's; each fold's best validation loss and parameters "
                "are in results.json's `folds`."
                if n_folds > 1
                else ""
            ),
            "",
            "| model | task | trials (done / pruned / failed) | best val. loss | "
            "hand-tuned val. loss | final epochs | hand-tuned epochs | epoch cut | "
            "total epochs | wall s | best parameters |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for n, t, b in bo_rows:
            params = ", ".join(
                f"{k}={_fmt(v, 3) if isinstance(v, float) else v}"
                for k, v in b["best_params"].items()
            )
            lines.append(
                f"| {n} | {t} | {b['n_complete']} / {b['n_pruned']} / {b['n_failed']} | "
                f"{_fmt(b['best_val_loss'])} | {_fmt(b['hand_tuned_val_loss'])} | "
                f"{b['final_epochs']} | {b['hand_tuned_epochs']} | "
                f"{100 * b['epoch_reduction']:.1f} % | {b['epochs_trained_total']} | "
                f"{b['wall_s']:.0f} | {params} |"
            )
    figs = meta.get("figures") or []
    if figs:
        lines += ["", "## Figures", ""]
        for f in figs:
            rel = Path(f).name
            lines.append(f"- ![{rel}](figures/{rel})")
    lines.append("")
    return "\n".join(lines)
