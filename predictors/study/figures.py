"""The study's figures: predictions against actual currents, confusion matrices, BO
histories, and raw against filtered currents for simulator data."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from predictors import figures_models as fm
from predictors.datasets import CurrentDataset, record_raw_currents
from predictors.figures_data import plot_raw_vs_filtered
from predictors.study.data import UR3_CREDIT_LINE, is_ur3
from predictors.study.runs import BASELINE_FORECASTER, ModelRun


def write_figures(
    ds: CurrentDataset, runs: list[ModelRun], results: dict[str, Any], out: Path, seed: int
) -> list[str]:
    """Write the figures into ``out/figures``; returns their paths."""
    written: list[str] = []
    fig_dir = out / "figures"
    reg = [r for r in runs if r.task == "regression"]
    if reg:
        actual = reg[0].scored.targets
        preds = {
            r.name: r.scored.outputs
            for r in reg
            if r.name.startswith("BO-") or r.name == BASELINE_FORECASTER
        }
        written.append(
            str(
                fm.plot_prediction_vs_actual(
                    actual,
                    preds,
                    ds.channel_names,
                    fig_dir / "fig5_prediction_vs_actual.png",
                    sample_rate_hz=ds.sample_rate_hz,
                    title="Next-step current on the test part (Fig. 5)" + _credit_suffix(ds),
                )
            )
        )
    cls = [r for r in runs if r.task == "classification"]
    if cls:
        hand = {
            r.name: results[r.name]["classification"]["confusion"]
            for r in cls
            if not r.name.startswith("BO-")
        }
        bo = {
            r.name: results[r.name]["classification"]["confusion"]
            for r in cls
            if r.name.startswith("BO-")
        }
        if hand:
            written.append(
                str(
                    fm.plot_confusion_matrices(
                        hand,
                        ds.label_names,
                        fig_dir / "fig6_confusion_hand_tuned.png",
                        title="Hand-tuned models and MiniRocket (Fig. 6)" + _credit_suffix(ds),
                    )
                )
            )
        if bo:
            written.append(
                str(
                    fm.plot_confusion_matrices(
                        bo,
                        ds.label_names,
                        fig_dir / "fig7_confusion_bo.png",
                        title="Bayesian-optimised models (Fig. 7)" + _credit_suffix(ds),
                    )
                )
            )
    histories = {f"{r.name} {r.task}": r.bo["history"] for r in runs if r.bo}
    if histories:
        ref = {f"{r.name} {r.task}": r.bo["hand_tuned_val_loss"] for r in runs if r.bo}
        written.append(
            str(fm.plot_bo_history(histories, fig_dir / "bo_history.png", reference=ref))
        )
    fig4 = _figure4(ds, fig_dir / "fig4_raw_vs_filtered.png", seed)
    if fig4:
        written.append(fig4)
    return written


def _credit_suffix(ds: CurrentDataset) -> str:
    return "\nData: " + UR3_CREDIT_LINE if is_ur3(ds) else ""


def _figure4(ds: CurrentDataset, path: Path, seed: int) -> str | None:
    """Raw vs. filtered currents (Fig. 4): only for simulator data, where raw samples exist."""
    if (ds.meta or {}).get("source") != "simulator":
        return None
    env_kwargs = ds.meta.get("env_kwargs") or None
    try:
        raw, rate, channels = record_raw_currents("S2", n_steps=3, seed=seed, env_kwargs=env_kwargs)
    except (RuntimeError, ValueError) as err:  # the figure must not cost the results
        print(f"fig. 4 skipped: cannot record raw currents ({err})")
        return None
    return str(plot_raw_vs_filtered(raw, rate, (4, 8, 12), path, channel_names=channels))
