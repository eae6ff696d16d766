"""How far a reference taken after maintenance lies from the robot's own level, joint by joint.

For ``--robots`` randomised robots of the class (``engineered_features``'s environment: a ``"dq"``
sensor, ``randomize=True``), runs ``--periods`` periods at nominal speed from a reset and takes
each period's RMS of each joint's EMI-filtered q current, as the agents' features do. Every
window of ``reference_steps`` consecutive periods (after the first, which starts from rest)
then stands for a reference (:class:`predictors.reference.ReferenceLevels`), and its log-ratio
to the robot's typical level (the median of its periods) is its error.

The rows compare the rules that leave loud periods out of a reference: louder than twice the
median of the window (:data:`PREVIOUS_RULE`, the rule before) against louder than
:data:`~predictors.reference.OUTLIER_RATIO` times its
:data:`~predictors.reference.OUTLIER_ANCHOR_QUANTILE` (:func:`~predictors.reference.quadratic_mean`,
the rule in use). The wrist's current is a few per cent of the sensor's full scale, and two
EMI spikes of opposite polarity within one filter block pass the anti-pulse filter: its
``loud`` column (periods louder than the rule in use allows over the robot's lower quartile)
is far above the other joints'. A wrist reference about 0.7 in log above the
robot's level lies above the warm starts' reference bound: it reads as tainted by an
obstruction (:func:`agents.engineered_features.tainted_references`), the wrist's wear as unseen, and
the agent maintains a sound robot; the ``> 0.7`` column counts those.

    python studies/reference_levels.py [--robots 60] [--periods 40]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

#: The first reset seed of the robots (apart from every seed block of the pipeline).
FIRST_SEED = 7_000_000
#: Log-ratios of a reference to the robot's level that the table counts beyond.
OFF_BY = (0.3, 0.7)
#: The rule before: (anchor quantile, ratio) of a loud period.
PREVIOUS_RULE = (0.5, 2.0)


def period_levels(robots: int, periods: int, config_name: str) -> np.ndarray:
    """(robots, periods, joints) RMS [A] of each period's EMI-filtered q current per joint."""
    from tqdm.auto import tqdm

    from agents.baselines import joint_samples
    from agents.config import load_config
    from agents.environments import make_env
    from predictors.reference import channel_levels
    from scara_gym.envs.maintenance import ACTION_NOMINAL

    config = load_config(config_name)
    env = make_env(config.env, config.max_episode_steps)
    out = np.zeros((robots, periods, 4))
    for r in tqdm(range(robots), desc="robots", unit="robot"):
        env.reset(seed=FIRST_SEED + r)
        for t in range(periods):
            obs, *_ = env.step(ACTION_NOMINAL)
            samples = joint_samples(obs["currents"], config.features.filter_n)[:, 1::2]
            out[r, t] = channel_levels(samples.T)
    return out


def reference(window: np.ndarray, anchor: np.ndarray, ratio: float) -> np.ndarray:
    """The RMS over the ``window``'s periods (periods, joints) not louder than ``ratio`` times
    ``anchor`` (joints,)."""
    keep = window <= ratio * anchor
    return np.sqrt(np.where(keep, window**2, 0.0).sum(axis=0) / np.maximum(keep.sum(axis=0), 1))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=60)
    parser.add_argument("--periods", type=int, default=40)
    parser.add_argument(
        "--config", default="engineered_features", help="the agent config whose [env] runs"
    )
    args = parser.parse_args()
    if not 1 <= args.robots <= 10_000:
        parser.error(f"--robots must be in 1..10000, got {args.robots}")

    from agents.config import load_config
    from predictors.reference import OUTLIER_ANCHOR_QUANTILE, OUTLIER_RATIO, quadratic_mean

    steps = load_config(args.config).features.reference_steps
    if not steps + 2 <= args.periods <= 10_000:
        parser.error(
            f"--periods must be in {steps + 2}..10000 (reference_steps + 2), got {args.periods}"
        )
    levels = period_levels(args.robots, args.periods, args.config)[:, 1:]  # the first from rest
    typical = np.median(levels, axis=1)
    loud = levels > OUTLIER_RATIO * np.quantile(levels, OUTLIER_ANCHOR_QUANTILE, axis=1)[:, None]
    windows = [
        (r, levels[r, s : s + steps])
        for r in range(args.robots)
        for s in range(levels.shape[1] - steps + 1)
    ]
    rules = {
        "median x 2": lambda w: reference(
            w, np.quantile(w, PREVIOUS_RULE[0], axis=0), PREVIOUS_RULE[1]
        ),
        f"quartile x {OUTLIER_RATIO:g}": quadratic_mean,
    }
    print(
        f"\n{args.robots} robots, {len(windows)} windows of {steps} periods: log(reference / "
        "the robot's median period level)"
    )
    header = f"{'joint':6} {'loud':>6} {'rule':>16} {'mean':>7} {'sd':>6}"
    print(header + "".join(f" {f'> {x:g}':>7}" for x in OFF_BY))
    worst = {}
    for name, rule in rules.items():
        error = np.log(np.stack([rule(w) / typical[r] for r, w in windows]))
        worst[name] = float(np.mean(error[:, 3] > OFF_BY[-1]))
        for j in range(4):
            beyond = "".join(f" {np.mean(error[:, j] > x):7.3f}" for x in OFF_BY)
            print(
                f"J{j + 1:<5} {loud[..., j].mean():6.3f} {name:>16} {error[:, j].mean():+7.3f} "
                f"{error[:, j].std():6.3f}{beyond}"
            )
    print(
        f"wrist_references_off_by_{OFF_BY[-1]:g}: "
        + ", ".join(f"{name} {share:.4f}" for name, share in worst.items())
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
