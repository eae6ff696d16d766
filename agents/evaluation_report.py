"""The reports of an evaluation: a rich table (:func:`evaluation_table`,
:func:`print_evaluation`), a Markdown table (:func:`markdown_table`) and a PNG plot of the mean
returns (:func:`plot_evaluation`).
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

from agents.policy_specs import BASELINES
from predictors.datasets.atomic import atomic_write


def _parameter_text(name: str, entry: dict[str, Any]) -> str:
    v = entry.get("parameter")
    if v is None:
        return ""
    if entry.get("kind") == "fixed_interval":
        return f"every {int(v)} steps"
    return f"threshold {v:g}"


def _wear_text(entry: dict[str, Any]) -> str:
    """The mean largest wear at a maintenance (absent from evaluations written before it)."""
    wear = entry.get("wear_at_maintenance")
    return "-" if wear is None else f"{wear:.2f}"


def _slow_text(entry: dict[str, Any]) -> str:
    """The share of working periods at the slow speed (absent from evaluations written
    before it)."""
    share = entry.get("slow_share")
    return "-" if share is None else f"{share:.2f}"


def evaluation_table(result: dict[str, Any]) -> Any:
    """A rich Table of the evaluation (one row per policy)."""
    from rich.table import Table

    n = next(iter(result["policies"].values()))["episodes"]
    env = result.get("settings", {}).get("env") or {}
    robots = "outside the training ranges" if "randomization" in env else "randomised robots"
    table = Table(title=f"Maintenance policies on {n} held-out episodes ({robots})")
    for col, justify in (
        ("policy", "left"),
        ("parameter", "left"),
        ("mean return", "right"),
        ("95 % CI", "right"),
        ("failures", "right"),
        ("false alarms", "right"),
        ("maint.", "right"),
        ("cycles", "right"),
        ("downtime \\[s]", "right"),  # escaped: "[s]" alone is rich's markup for strike-through
        ("wear at maint.", "right"),
        ("slow share", "right"),
    ):
        table.add_column(col, justify=justify)
    for name, e in result["policies"].items():
        ci = e.get("ci95")
        table.add_row(
            name,
            _parameter_text(name, e),
            f"{e['mean_return']:.1f}",
            f"[{ci[0]:.1f}, {ci[1]:.1f}]" if ci else "-",
            f"{e['failures']}/{e['episodes']}",
            f"{e['false_alarms']:.2f}",
            f"{e['maintenances']:.2f}",
            f"{e['throughput_cycles']:.1f}",
            f"{e['downtime_s']:.0f}",
            _wear_text(e),
            _slow_text(e),
        )
    return table


def markdown_table(result: dict[str, Any]) -> str:
    """The evaluation as a Markdown table (for the README)."""
    lines = [
        "| policy | parameter | mean return | 95 % CI | failures | false alarms | "
        "maintenances | cycles | downtime [s] | wear at maintenance | slow share |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, e in result["policies"].items():
        ci = e.get("ci95")
        ci_text = f"[{ci[0]:.1f}, {ci[1]:.1f}]" if ci else "-"
        lines.append(
            f"| {name} | {_parameter_text(name, e)} | {e['mean_return']:.1f} | {ci_text} | "
            f"{e['failures']}/{e['episodes']} | {e['false_alarms']:.2f} | "
            f"{e['maintenances']:.2f} | {e['throughput_cycles']:.1f} | {e['downtime_s']:.0f} | "
            f"{_wear_text(e)} | {_slow_text(e)} |"
        )
    return "\n".join(lines)


def plot_evaluation(result: dict[str, Any], path: str | os.PathLike) -> Path:
    """Mean return with 95 % CI per policy, as a PNG written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result["policies"])
    means = [result["policies"][n]["mean_return"] for n in names]
    halves = [result["policies"][n].get("ci95_half_width") or 0.0 for n in names]
    colors = [
        "#888888" if n in BASELINES else "#d62728" if n == "oracle" else "#1f77b4" for n in names
    ]
    fig, ax = plt.subplots(figsize=(8, 0.45 * len(names) + 1.5))
    ax.barh(names, means, xerr=halves, color=colors, capsize=3)
    ax.invert_yaxis()
    ax.axvline(0, color="black", linewidth=0.8)
    ax.set_xlabel("mean episode return (95 % CI)")
    gap = result.get("gap_closed")
    title = "held-out episodes"
    if gap is not None:
        title += f" — gap closed {gap:.2f} (vs {result.get('best_baseline')})"
    ax.set_title(title)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    path = Path(path)
    with atomic_write(path) as handle:
        handle.write(buf.getvalue())
    return path


#: Columns of the console where stdout is not a terminal: room for the whole evaluation table.
LOG_WIDTH = 176


def report_console() -> Any:
    """A rich console for the reports; where stdout is a log file or a pipe, rich's fallback of
    80 columns would wrap the evaluation table's every cell, so it is :data:`LOG_WIDTH` wide."""
    from rich.console import Console

    console = Console()
    return console if console.is_terminal else Console(width=LOG_WIDTH)


def print_evaluation(result: dict[str, Any], console: Any = None) -> None:
    """The table, then the best baseline and, as the last line, ``gap_closed: X`` (nan where the
    oracle does not beat the best baseline), on ``console``, by default :func:`report_console`."""
    console = console or report_console()
    console.print(evaluation_table(result))
    if result.get("best_baseline") is not None:
        gap = result.get("gap_closed")
        console.print(f"best non-oracle baseline: {result['best_baseline']}")
        console.print(f"gap_closed: {'nan' if gap is None else f'{gap:.3f}'}")


__all__ = [
    "LOG_WIDTH",
    "evaluation_table",
    "markdown_table",
    "plot_evaluation",
    "print_evaluation",
    "report_console",
]
