"""How much of a maintenance benchmark run's result is its warm start's draw: the same teacher
runs, cloned again from other seeds, on the run's held-out episodes.

A run of ``benchmarks/maintenance_agent.py`` draws a data set, an estimator, teacher runs, a
clone of them (the warm start: in most runs validation keeps it as the agent) and a PPO run.
This takes one such run folder, collects its estimator agent's teacher runs again (the same
seeds and config, so the same data), clones them ``--clones`` times, clone ``k`` with its
weights and batch order drawn from the run's seed plus ``k`` (clone 0 is the run's own warm
start, bit for bit on the machine and torch that made the run: the script checks and says so),
and plays every clone on the run's held-out episodes. It prints one row per clone (mean return
with its 95 % interval, failures, false alarms and maintenances per episode, ``gap_closed``
against the run's own oracle and best baseline on the same episodes) and last the spread of
``gap_closed`` over the clones; ``spread.json`` beside the clones' agent files holds the rows
and every clone's episodes. With ``--teacher-episodes N`` the clones learn from N ordinary
teacher episodes of the run's seed block (and as many obstructed ones as its config adds)
instead of the run's own: what more or fewer teacher runs would do to the same run.

    python studies/warm_start_spread.py runs/bench_agent_s0 [--clones 4] [--episodes N]
        [--teacher-episodes N] [--workers 2] [--out RUN/warm_start_spread]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.evaluate import load_evaluation  # noqa: E402
from agents.evaluation import EpisodeStats  # noqa: E402
from agents.evaluation_stats import gap_closed, summarise  # noqa: E402
from agents.policy_specs import BASELINES, PolicySpec, run_specs  # noqa: E402
from predictors.cli import integer_at_least  # noqa: E402

AGENT = "ppo_estimator"


def reference_results(evaluation: dict[str, Any], seeds: list[int]) -> dict[str, dict[str, Any]]:
    """The run's baselines and oracle summarised over ``seeds`` (their episodes there)."""
    out = {}
    for name, entry in evaluation["policies"].items():
        if name not in (*BASELINES, "oracle"):
            continue
        rows = {row["seed"]: row for row in entry["episodes_detail"]}
        missing = [s for s in seeds if s not in rows]
        if missing:
            raise ValueError(f"the run's {name!r} did not play the held-out seeds {missing}")
        out[name] = summarise([EpisodeStats(**rows[s]) for s in seeds])
    return out


def clone_files(
    run: Path, clones: int, out: Path, progress: bool, teacher_episodes: int | None = None
) -> list[Path]:
    """The run's estimator agent's warm start cloned ``clones`` times, from its own teacher
    runs or from ``teacher_episodes`` ordinary ones (and as many obstructed ones again as its
    ``obstructed_fraction`` adds); the clones' agent files."""
    import torch

    from agents import pretrain
    from agents.agent_io import save_agent
    from agents.config import AgentConfig
    from agents.environments import make_vec_env
    from agents.teacher_runs import teacher_runs
    from agents.training import agent_meta, build_model

    saved = json.loads((run / "agents" / AGENT / "config.json").read_text())
    config = AgentConfig.from_dict(saved["config"])
    if not config.pretrain.enabled:
        raise ValueError(f"{run}: its agent has no warm start ([pretrain] teacher = 'none')")
    files = {role: str(path) for role, path in saved["estimator_files"].items()}
    for role, path in files.items():
        if not Path(path).is_file():
            raise FileNotFoundError(f"{run}: the agent's {role} estimator is missing: {path}")
    torch.set_num_threads(1)  # as train_agent: the clone's sums in the run's order
    own = run / "agents" / AGENT / "pretrained.zip"
    if teacher_episodes is not None:
        pretraining = dataclasses.replace(config.pretrain, episodes=teacher_episodes)
        config, own = config.replace(pretrain=pretraining), None
    fitted = config.features
    source = config.replace(  # as the run collected them: the features' fitted parts unset
        features=dataclasses.replace(
            fitted, peak_sensitivity=None, readout=None, reference_bound=None
        )
    )
    config, data = teacher_runs(source, files, progress).for_agent(source, files)
    if own is not None and config.features.to_dict() != fitted.to_dict():
        print("warning: the features fitted on the teacher runs differ from the run's", flush=True)
    paths = []
    for k in range(clones):
        seed = config.seed + k
        vec = make_vec_env(config.replace(n_envs=1, vec_env="dummy"), files)
        try:
            model = build_model(config, vec, seed=seed)
            report = pretrain.clone(model, data, config.pretrain, seed=seed)
        finally:
            vec.close()
        agreement = ", ".join(f"{a} {v:.3f}" for a, v in report["agreement"].items())
        print(f"clone {k} (seed {seed}): agreement with the teacher {agreement}", flush=True)
        meta = agent_meta(config, f"clone_{k}", 0)
        paths.append(save_agent(model, out / f"clone_{k}.zip", meta, files))
    if own is not None and own.is_file():
        same = _policy_weights(paths[0]) == _policy_weights(own)
        print(
            "clone 0 is the run's warm start, bit for bit"
            if same
            else "warning: clone 0 differs from the run's warm start (another machine or torch?)",
            flush=True,
        )
    return paths


def _policy_weights(path: Path) -> bytes:
    """The policy's weights in an agent file (its ``policy.pth`` member)."""
    with zipfile.ZipFile(path) as archive:
        return archive.read("policy.pth")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="an --out folder of maintenance_agent.py")
    parser.add_argument("--clones", type=integer_at_least(1), default=4, help="clones (default 4)")
    parser.add_argument(
        "--episodes",
        type=integer_at_least(1),
        default=None,
        help="the first held-out episodes (default all)",
    )
    parser.add_argument("--workers", type=integer_at_least(1), default=2, help="worker processes")
    parser.add_argument("--out", type=Path, default=None, help="default RUN/warm_start_spread")
    parser.add_argument(
        "--teacher-episodes",
        type=integer_at_least(1),
        default=None,
        help="clone from this many ordinary teacher episodes instead of the run's own runs",
    )
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)

    evaluation = load_evaluation(args.run / "evaluation" / "evaluation.json")
    held_out = [int(s) for s in evaluation["seeds"]["held_out"]]
    episodes = args.episodes or len(held_out)
    if episodes > len(held_out):
        raise SystemExit(
            f"--episodes must be at most the run's {len(held_out)} held-out episodes, got "
            f"{args.episodes}"
        )
    seeds = held_out[:episodes]
    results = reference_results(evaluation, seeds)
    out = args.out or args.run / "warm_start_spread"
    paths = clone_files(args.run, args.clones, out, not args.no_progress, args.teacher_episodes)
    settings = evaluation["settings"]
    specs = [PolicySpec(p.stem, "agent", path=str(p)) for p in paths]
    played = run_specs(
        specs,
        seeds,
        {"randomize": True, **settings["env"]},
        int(settings["max_episode_steps"]),
        workers=args.workers,
        progress=not args.no_progress,
        desc="clones",
    )
    rows, gaps = [], []
    print(f"\n{args.run}: {len(seeds)} held-out episodes")
    print("| clone | mean return [95 %] | failures | false alarms | maintenances | gap_closed |")
    print("|---:|---:|---:|---:|---:|---:|")
    for spec, stats in zip(specs, played, strict=True):
        summary = summarise(stats)
        gap = gap_closed({**results, spec.name: summary}, agent=spec.name)
        lo, hi = summary["ci95"] or (float("nan"), float("nan"))
        print(
            f"| {spec.name} | {summary['mean_return']:.1f} [{lo:.1f}, {hi:.1f}] | "
            f"{summary['failures']} | {summary['false_alarms']:.2f} | "
            f"{summary['maintenances']:.2f} | {gap['gap_closed']:.3f} |"
        )
        gaps.append(gap["gap_closed"])
        detail = [episode.as_dict() for episode in stats]
        rows.append(
            {"clone": spec.name, "file": spec.path, **summary, **gap, "episodes_detail": detail}
        )
    spread = {
        "mean": float(np.mean(gaps)),
        "std": float(np.std(gaps, ddof=1)) if len(gaps) > 1 else 0.0,
        "min": float(np.min(gaps)),
        "max": float(np.max(gaps)),
    }
    (out / "spread.json").write_text(
        json.dumps({"run": str(args.run), "seeds": seeds, "clones": rows, "spread": spread})
    )
    print(
        f"gap_closed over {len(gaps)} clones: {spread['mean']:.3f} ± {spread['std']:.3f} "
        f"(min {spread['min']:.3f}, max {spread['max']:.3f})"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
