"""The wear read-out's error on teacher runs it was not fitted on, by band of the true wear.

An agent's ``fitted_wear`` (:func:`agents.engineered_features.wear_readout`) is the largest over the
joints of boosted trees fitted on the warm start's teacher runs
(:func:`agents.wear_readout.fit_wear_readout`); where it reads a worn joint low, a policy
cloned from a teacher that maintains at a true wear waits too long. This collects the teacher
runs that ``--seed``'s warm start collects with ``--episodes`` (:func:`agents.pretrain.collect`
on :func:`agents.teacher_runs.teacher_seeds`, obstructed runs in the config's proportion),
in two halves, and fits the read-out on them as the warm start does, then with one choice
changed at a time:

* ``as fitted``: every wear band weighs alike (:func:`agents.wear_readout.band_weights`) and
  the read-out never falls along the ripple's columns (``FeatureConfig.readout_increasing``);
* ``ripple free``: without that constraint;
* ``bands unweighted``: every period alike (``TreeSettings(balance=0)``);
* ``first half``: fitted on the first half of the episodes alone (half the warm start's data).

Each is judged on ``--held`` teacher runs of the tuning seed block (from offset
:data:`HELD_START`, which no baseline search reaches): the mean (bias) and RMSE of the
largest-joint read-out against the true largest wear, per band of the true wear, and the mean
error at a true wear of 0.8-1.0 of the worst episodes (error between robots, which no
threshold undoes). A joint whose channel reads dead counts as
:data:`agents.engineered_features.UNSEEN_WEAR`, as in the agents; references are not checked for
obstructions (no bound is fitted here).

The last line is ``readout_rmse_high: X``, the as-fitted read-out's RMSE at a true largest wear
of 0.8-1.0.

    python studies/wear_readout_error.py [--config engineered_features] [--seed 1] [--episodes 60] [--held 50]
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.wear_readout_error import BANDS, HIGH, band_errors, worst_episodes  # noqa: E402

#: Offset of the judged episodes in the tuning seed block (the baselines search from 0).
HELD_START = 20_000


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--config", default="engineered_features", help="agent config (name or .toml)"
    )
    parser.add_argument("--seed", type=int, default=1, help="training seed (0..999)")
    parser.add_argument("--episodes", type=int, default=60, help="teacher episodes (>= 4)")
    parser.add_argument("--held", type=int, default=50, help="judged episodes (>= 1)")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args()
    if args.episodes < 4:
        parser.error(f"--episodes must be at least 4 (two halves of two), got {args.episodes}")
    if args.held < 1:
        parser.error(f"--held must be at least 1, got {args.held}")

    import torch
    from tqdm.auto import tqdm

    from agents import pretrain
    from agents import seeds as seed_blocks
    from agents.config import load_config
    from agents.engineered_features import wear_readout
    from agents.environments import make_env
    from agents.observation_stack import observation_wrappers
    from agents.teacher_runs import teacher_seeds
    from agents.wear_readout import TreeSettings, fit_wear_readout

    torch.set_num_threads(1)
    config = load_config(args.config, seed=args.seed)
    config = config.replace(pretrain=replace(config.pretrain, episodes=args.episodes))
    features = config.features
    if features.readout_quantiles is None:
        parser.error(f"config {args.config!r} has no wear read-out (readout_quantiles unset)")
    env = observation_wrappers(make_env(config.env, config.max_episode_steps), None, features)[-1]
    gamma = float(config.hyperparams.get("gamma", 0.99))
    ordinary, obstructed = teacher_seeds(config)
    half, half_obstructed = len(ordinary) // 2, len(obstructed) // 2
    held = seed_blocks.seeds(seed_blocks.TUNING, args.held, start=HELD_START)
    progress = not args.no_progress

    def collect(seeds: list[int], extra: list[int] = (), bar: bool = progress) -> dict:
        return pretrain.collect(env, config.pretrain, seeds, gamma, config.reward_scale, bar, extra)

    try:
        parts = [
            collect(ordinary[:half], obstructed[:half_obstructed]),
            collect(ordinary[half:], obstructed[half_obstructed:]),
        ]
        judged = [  # one run each, so that each period's episode is known
            collect([seed], bar=False)
            for seed in tqdm(held, desc="judged episodes", unit="episode", disable=not progress)
        ]
    finally:
        env.close()
    columns = np.concatenate([p["columns"] for p in parts])
    wear = np.concatenate([p["wear"] for p in parts])
    increasing = features.readout_increasing
    readouts = {
        "as fitted": fit_wear_readout(columns, wear, seed=args.seed, increasing=increasing),
        "ripple free": fit_wear_readout(columns, wear, seed=args.seed),
        "bands unweighted": fit_wear_readout(
            columns, wear, TreeSettings(balance=0.0), seed=args.seed, increasing=increasing
        ),
        "first half": fit_wear_readout(
            parts[0]["columns"], parts[0]["wear"], seed=args.seed, increasing=increasing
        ),
    }
    held_columns = np.concatenate([j["columns"] for j in judged])
    held_dead = np.concatenate([j["dead"] for j in judged])
    truth = np.concatenate([j["wear"] for j in judged]).max(axis=1)
    episode = np.concatenate(
        [np.full(len(j["wear"]), s) for j, s in zip(judged, held, strict=True)]
    )

    print(
        f"\nread-out fitted on {len(ordinary)} + {len(obstructed)} obstructed teacher episodes "
        f"of seed {args.seed} ({len(wear)} periods; first half {len(parts[0]['wear'])}), "
        f"judged on {len(held)} teacher episodes of the tuning block ({len(truth)} periods); "
        "error of the largest-joint read-out, bias / RMSE, by the true largest wear"
    )
    head = " ".join(f"{f'[{lo:.1f}, {hi:.1f})':>15}" for lo, hi in BANDS)
    print(f"{'read-out':17} {head}   worst episodes at {HIGH[0]}-{HIGH[1]}")
    high = (truth >= HIGH[0]) & (truth < HIGH[1])
    rmse_high = 0.0
    for name, trees in readouts.items():
        fitted = wear_readout(held_columns, trees, held_dead)[:, 0]
        cells = " ".join(f"{f'{b:+.3f} / {r:.3f}':>15}" for b, r, _ in band_errors(fitted, truth))
        worst = ", ".join(f"{s}: {e:+.2f}" for s, e in worst_episodes(fitted, truth, episode))
        if name == "as fitted":
            rmse_high = float(np.sqrt(np.mean((fitted[high] - truth[high]) ** 2)))
        print(f"{name:17} {cells}   {worst}")
    counts = " ".join(f"{n:>15d}" for _, _, n in band_errors(truth, truth))
    print(f"{'periods':17} {counts}")
    print(f"readout_rmse_high: {rmse_high:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
