"""Maintenance rules ranked on the same recorded run-to-failure cycles: what the features tell.

Plays the first maintenance cycle of each seed to failure at nominal speed, in the agent's
observation stack (:func:`agents.observation_stack.observation_wrappers`: an agent file's estimator
and features with ``--agent``, else the features of ``--config``, by default ``ppo.toml``, whose
``[env]`` the cycles run in either way), and records per period the
features, the true wear and which joints demagnetise. Each rule's first "maintain" is exact on
these records (:func:`agents.maintenance_rules.first_maintain`), and an episode's return is
estimated by renewal (:func:`agents.maintenance_rules.renewal_return`, an approximation):
compare rules with it, and quote ``benchmarks/maintenance_agent.py`` for the returns of played
episodes.

Rules, each threshold searched on the fit cycles (training seed block; the best mean return
with its two neighbours, so that a threshold at the edge of a failure is not chosen by luck)
and reported on the check cycles (tuning seed block):

* ``oracle``: the largest true wear reaches the threshold (as :class:`agents.baselines.Oracle`);
* ``wear_index``: the features' wear index (slow) reaches it: each joint's peak ratio over its
  sensitivity, the largest over the joints (sensitivities fitted on the fit cycles as the warm
  start fits them, :func:`agents.feature_calibration.fit_peak_sensitivity`, unless the agent has
  its own);
* ``wear_index, demag known``: the same with separate sensitivities for demagnetised and sound
  joints, read with each joint's true state: what a demagnetisation-aware index could reach;
* ``fitted wear``: per joint, boosted trees of its true wear on its own features (the peak,
  level and their fast ratios, the rise of each of the features' ``readout_quantiles``, by
  default the median's), fitted on the fit cycles as the warm start fits the agent's
  ``fitted_wear`` (:func:`agents.wear_readout.fit_wear_readout`); the largest over the joints:
  what a read-out of the features tells; it never falls along the ripple's columns
  (``FeatureConfig.readout_increasing``); ``fitted wear, bands unweighted``: the same trees
  fitted with every period alike (``TreeSettings(balance=0)``), which read high wear low;
  ``fitted wear, ripple free``: without the ripple's constraint;
* ``linear read-out``: the same with a least-squares line per joint instead of the trees
  (:func:`agents.maintenance_rules.linear_readout`, what ``fitted_wear`` was before): a line
  over all wears splits the difference between magnet states, so its rule holds only in a
  narrow band of thresholds;
* with the features' ``drag_ratio`` (``--config ppo_drag``): ``drag_index``, the wear index of
  the drag ratios (each joint's over its drag per unit of wear, fitted alike), and
  ``drag_index, J4 by its peak``, the same with the wrist's peak ratio over its sensitivity
  instead (the wrist's drag spreads more between robots than its peak,
  ``studies/wear_signatures.py``); with the ``ripple_rise`` too (``--config engineered_features``):
  ``ripple_index, J3 by its drag``, the ripple rises over their rise per unit of wear, with the
  vertical axis's drag ratio instead (its screw shows almost no ripple);
* ``fitted_wear feature``, where the agent's features have one: that feature itself, with the
  trees its warm start fitted on the teacher's runs;
* with ``--agent``: the agent's own decisions, with its maintain logit shifted by each
  ``--offsets`` value (0: as it acts); where it would slow down, the records run on at
  nominal speed.

Each threshold rule's row also gives its return with the threshold ``BAND`` lower and higher:
how much a policy that puts its threshold a little off loses.

Then, per joint and magnet state, the fitted wear's error (as the warm start fits it, and with
each of its choices undone) on the check cycles where the joint is worn
(:func:`agents.wear_readout_error.readout_errors`): its bias, its spread between robots (a
cycle's mean error, which a threshold cannot undo) and within a cycle (what smoothing over time
could undo).

The last lines give the returns of the wear index and of the agent (at the first offset, 0 by
default) over the oracle's: ``wear_index_over_oracle: X``, ``agent_over_oracle: Y``.

    python studies/maintenance_rules.py [--cycles 60] [--config ppo_drag] [--agent runs/demo/agents/ppo_estimator/best.zip]
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.maintenance_rules import (  # noqa: E402
    Records,
    demag_aware_index,
    first_maintain,
    linear_readout,
    renewal_return,
)
from agents.wear_readout_error import ERROR_MIN_WEAR, readout_errors  # noqa: E402

#: Thresholds searched for the wear-based rules (largest joint wear or wear index).
THRESHOLDS = tuple(np.round(np.arange(0.30, 1.301, 0.025), 3))
#: How far off a rule's threshold is moved for the returns beside it.
BAND = 0.05
#: The quantiles whose rise the ``fitted wear`` rule reads where the features set none.
READOUT_QUANTILES = (0.5,)
#: Where the fit cycles start in the training seed block and the check cycles in the tuning
#: block: after what the warm start and the baselines' search use.
FIT_START, CHECK_START = 900, 300


def record(env: Any, seeds: list[int], progress: bool, label: str) -> Records:
    """Each seed's first cycle, run to failure at nominal speed in ``env`` (the top of an
    observation stack, :class:`agents.engineered_features.PolicyFeatures` with a read-out), its true
    wear read from ``info``."""
    from tqdm.auto import tqdm

    from scara_gym.envs.maintenance import ACTION_NOMINAL
    from scara_gym.episodes import play

    rows: dict[str, list[np.ndarray]] = {}
    columns, wear, demag, cycle, length, failed = [], [], [], [], [], []
    throughput, periods = 0.0, 0
    flags: np.ndarray | None = None  # the cycle's demagnetising joints, read at its reset

    def nominal(obs: dict[str, np.ndarray], info: dict[str, Any]) -> int:
        """Runs at nominal speed; records the period's features, columns and true state."""
        nonlocal flags
        if flags is None:
            flags = env.unwrapped.wear.demag.astype(np.float32)
        for key, value in obs.items():
            rows.setdefault(key, []).append(np.asarray(value, dtype=np.float32))
        columns.append(np.array(env.joint_columns))
        wear.append(np.asarray(info["health"], dtype=np.float32))
        demag.append(flags)
        cycle.append(len(length))
        return ACTION_NOMINAL

    for seed in tqdm(seeds, desc=label, unit="cycle", disable=not progress):
        n, terminated, flags = 0, False, None
        for step in play(env, nominal, int(seed)):
            throughput += float(step.next_info["reward_terms"]["throughput"])
            n += 1
            terminated = step.terminated
        periods += n
        length.append(n)
        failed.append(bool(terminated))
    return Records(
        features={k: np.stack(v) for k, v in rows.items()},
        columns=np.stack(columns),
        wear=np.stack(wear),
        demag=np.stack(demag),
        cycle=np.asarray(cycle),
        length=np.asarray(length),
        failed=np.asarray(failed),
        throughput_per_period=throughput / max(periods, 1),
    )


def agent_margins(model: Any, records: Records) -> np.ndarray:
    """Per period, the agent's maintain logit (Q-value) over its best other action's."""
    import torch

    from scara_gym.envs.maintenance import ACTION_MAINTAIN

    obs = {k: torch.as_tensor(v) for k, v in records.features.items()}
    with torch.no_grad():
        policy = model.policy
        if hasattr(policy, "q_net"):
            scores = policy.q_net(obs)
        else:
            scores = policy.get_distribution(obs).distribution.logits
    scores = scores.numpy()
    others = np.delete(scores, ACTION_MAINTAIN, axis=1).max(axis=1)
    return scores[:, ACTION_MAINTAIN] - others


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=60, help="fit and check cycles each")
    parser.add_argument(
        "--config",
        default="ppo",
        help="the agent config whose [env] and [features] the cycles are recorded in",
    )
    parser.add_argument("--agent", default=None, help="an agent file (scara-pdm train)")
    parser.add_argument("--offsets", default="0,1,2,3", help="maintain-logit shifts of the agent")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args()
    if not 2 <= args.cycles <= 10_000:
        parser.error(f"--cycles must be in 2..10000, got {args.cycles}")
    try:
        offsets = [float(x) for x in args.offsets.split(",")]
    except ValueError:
        parser.error(f"--offsets must be comma-separated numbers, got {args.offsets!r}")

    import torch

    from agents import seeds as seed_blocks
    from agents.config import load_config
    from agents.engineered_features import wear_index, wear_readout
    from agents.environments import make_env
    from agents.feature_calibration import fit_peak_sensitivity
    from agents.observation_stack import observation_wrappers
    from agents.wear_readout import TreeSettings, fit_wear_readout, readout_ready

    torch.set_num_threads(1)
    config = load_config(args.config)
    env = make_env(config.env, config.max_episode_steps)
    base = env.unwrapped
    estimators, features, model = None, config.features, None
    if args.agent:
        from agents.agent_io import load_policy

        policy = load_policy(args.agent, env)
        estimators, model = policy.estimators or None, policy.model
        features = policy.pipeline.wrappers[-1].config
    if features.readout_quantiles is None:  # the read-out's columns for the fitted wear
        features = replace(features, readout_quantiles=READOUT_QUANTILES)
    stack = observation_wrappers(env, estimators, features)[-1]
    progress = not args.no_progress
    fit_seeds = seed_blocks.seeds(seed_blocks.TRAINING, args.cycles, start=FIT_START)
    check_seeds = seed_blocks.seeds(seed_blocks.TUNING, args.cycles, start=CHECK_START)
    fit = record(stack, fit_seeds, progress, "fit cycles")
    check = record(stack, check_seeds, progress, "check cycles")

    peak = fit.features["peak_ratio"]
    sensitivity = features.peak_sensitivity or fit_peak_sensitivity(peak, fit.wear)
    # a joint's wear set to 0 leaves its periods out of the fit
    sound = np.asarray(fit_peak_sensitivity(peak, fit.wear * (fit.demag == 0)))
    demag = np.asarray(fit_peak_sensitivity(peak, fit.wear * (fit.demag > 0)))
    increasing = features.readout_increasing
    # the read-out as the warm start fits it, then each of its choices undone
    readouts = {
        "fitted wear": fit_wear_readout(fit.columns, fit.wear, increasing=increasing),
        "fitted wear, bands unweighted": fit_wear_readout(
            fit.columns, fit.wear, TreeSettings(balance=0.0), increasing=increasing
        ),
        **(
            {"fitted wear, ripple free": fit_wear_readout(fit.columns, fit.wear)}
            if increasing
            else {}
        ),
    }
    line = linear_readout(fit.columns, fit.wear)
    mc = base.maintenance_config
    weights = base.reward_weights
    horizon = int(env.spec.max_episode_steps or config.max_episode_steps)
    downtime = int(round(mc.downtime_s / base.decision_period))

    def value(records: Records, fire: np.ndarray, seed: int = 0) -> dict[str, float]:
        life, failed = first_maintain(records, fire)
        rng = np.random.default_rng(seed)
        ret = renewal_return(
            life,
            failed,
            records,
            horizon,
            downtime,
            weights.maintenance_cost,
            weights.failure_cost,
            rng,
        )
        maintained = life < records.length
        at = records.wear[(records.starts + life)[maintained]].max(axis=1)
        return {
            "return": ret,
            "failed": int(failed.sum()),
            "life_used": float(np.mean(life / records.length)),
            "wear_at_maintain": float(np.median(at)) if at.size else float("nan"),
        }

    by_unit = {
        "peak_ratio": sensitivity,
        **{
            key: fit_peak_sensitivity(fit.features[key], fit.wear)
            for key in ("drag_ratio", "ripple_rise")
            if key in fit.features
        },
    }

    def per_unit_wear(records: Records, key: str) -> np.ndarray:
        """Each joint's ``key`` feature over its rise per unit of wear (0 where it has none)."""
        scale = np.asarray(by_unit[key])
        return records.features[key] / np.where(scale > 0, scale, np.inf)

    def dq_indices(records: Records) -> dict[str, np.ndarray]:
        by_drag, by_peak = (
            per_unit_wear(records, "drag_ratio"),
            per_unit_wear(records, "peak_ratio"),
        )
        rules = {
            "drag_index": by_drag.max(axis=1),
            "drag_index, J4 by its peak": np.maximum(by_drag[:, :3].max(axis=1), by_peak[:, 3]),
        }
        if "ripple_rise" in by_unit:
            by_ripple = per_unit_wear(records, "ripple_rise")
            rules["ripple_index, J3 by its drag"] = np.maximum(
                by_ripple[:, [0, 1, 3]].max(axis=1), by_drag[:, 2]
            )
        return rules

    def indices(records: Records) -> dict[str, np.ndarray]:
        peak = records.features["peak_ratio"]
        return {
            "oracle": records.wear.max(axis=1),
            "wear_index": wear_index(peak, peak, sensitivity)[:, 0],
            "wear_index, demag known": demag_aware_index(records, sound, demag),
            **{name: wear_readout(records.columns, t)[:, 0] for name, t in readouts.items()},
            "linear read-out": np.max(
                np.where(
                    readout_ready(records.columns),
                    np.einsum("pjn,jn->pj", records.columns, line),
                    0.0,
                ),
                axis=1,
            ),
            **(dq_indices(records) if "drag_ratio" in records.features else {}),
            **(
                {"fitted_wear feature": records.features["fitted_wear"][:, 0]}
                if "fitted_wear" in records.features
                else {}
            ),
        }

    rows = []
    fit_indices, check_indices = indices(fit), indices(check)
    for name, on_fit in fit_indices.items():
        returns = np.array([value(fit, on_fit >= t)["return"] for t in THRESHOLDS])
        # with its neighbours: a threshold on the edge of a failure is not chosen by luck
        smooth = np.convolve(np.pad(returns, 1, mode="edge"), np.ones(3) / 3, mode="valid")
        best = THRESHOLDS[int(np.argmax(smooth))]
        row = value(check, check_indices[name] >= best)
        for side in (-BAND, BAND):
            row[f"{side:+g}"] = value(check, check_indices[name] >= best + side)["return"]
        rows.append((f"{name} >= {best:.3f}", row))
    if model is not None:
        margins = agent_margins(model, check)
        for b in offsets:
            rows.append((f"agent, offset {b:+g}", value(check, margins + b > 0)))

    print(
        f"\n{args.cycles} check cycles (tuning seeds), run to failure at nominal speed; "
        f"throughput {check.throughput_per_period:.3f} per period, "
        f"{int(check.failed.sum())} of them reach a failure"
    )
    print(
        f"sensitivities: all {np.round(sensitivity, 3).tolist()}, sound joints "
        f"{np.round(sound, 3).tolist()}, demagnetised {np.round(demag, 3).tolist()}"
    )
    print(
        f"{'rule':40} {'return':>8} {'failed':>7} {'life used':>10} {'wear at maintain':>17} "
        f"{f'at {-BAND:+g}':>9} {f'at {BAND:+g}':>9}"
    )
    for name, v in rows:
        beside = "".join(
            f" {v[k]:9.1f}" if k in v else " " * 10 for k in (f"{-BAND:+g}", f"{BAND:+g}")
        )
        print(
            f"{name:40} {v['return']:8.1f} {v['failed']:7d} {v['life_used']:10.3f} "
            f"{v['wear_at_maintain']:17.3f}{beside}"
        )
    print(
        f"\nthe fitted wear's error on the check cycles where a joint's wear is at least "
        f"{ERROR_MIN_WEAR}: between robots and within a robot's cycle"
    )
    print(
        f"{'read-out':29} {'joint':6} {'magnet':>8} {'bias':>7} {'between sd':>11} "
        f"{'within sd':>10} {'cycles':>7}"
    )
    for name, trees in readouts.items():
        for e in readout_errors(check, trees.predict(check.columns)):
            magnet = "demag" if e["demag"] else "sound"
            print(
                f"{name:29} {e['joint']:6} {magnet:>8} {e['bias']:+7.3f} "
                f"{e['between_sd']:11.3f} {e['within_sd']:10.3f} {e['cycles']:7d}"
            )
    oracle = rows[0][1]["return"]
    print(f"wear_index_over_oracle: {rows[1][1]['return'] / oracle:.3f}")
    if model is not None:
        print(f"agent_over_oracle: {rows[len(fit_indices)][1]['return'] / oracle:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
