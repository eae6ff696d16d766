"""What an estimator wrapper costs per environment step, and what streaming saves.

1. The wrapped step against the bare step: ``ScaraCurrent-v0`` alone and wrapped in
   :class:`predictors.wrappers.EstimatorObservation` (an LSTM classifier and an LSTM
   regressor), stepped in alternating blocks with the same actions so that both see the same
   machine load; the goal is a ratio of at most 1.2.
2. Streaming against re-running: the estimator's per-step work on one period's 20 filtered
   samples, (a) streaming with the carried hidden state (what the wrapper does), (b) re-running
   the model on the window of the last ``window`` samples for each new sample (a stateless
   windowed estimator), (c) re-running the whole episode so far for each step.
3. The health estimator's wrapper (:class:`predictors.health.HealthObservation`) against the
   same bare step, in the same alternating blocks; the goal is a ratio of at most 1.2.

    python benchmarks/estimator_overhead.py [--classifier FILE] [--health FILE] [--steps 300]

Without ``--classifier`` an untrained LSTM of hidden size 32 and window 40 on the RMS channels
stands in (the cost does not depend on the weights); the regressor is always a stand-in, on the
classifier's inputs (channels, jitter, sensor mode), and the environment has its sensor mode.
Without ``--health`` an untrained health estimator of the default size on the RMS channels and
their jitter stands in.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _stand_in(task: str, hidden: int, window: int, seed: int, like=None):
    """An untrained LSTM; with ``like`` (an estimator's spec) on its channels, filter, sensor
    mode, jitter and self-calibration, else on the four RMS channels."""
    import torch

    from agents.maintenance_data import MAINTENANCE_LABELS
    from predictors.estimator import Estimator, EstimatorSpec, HyperParams, Scaling
    from predictors.models import ModelConfig, build_model

    torch.manual_seed(seed)
    channels = tuple(like.channel_names) if like else ("J1_rms", "J2_rms", "J3_rms", "J4_rms")
    c = len(channels)
    k = len(MAINTENANCE_LABELS) if task == "classification" else c
    cfg = ModelConfig(layer="lstm", task=task, n_inputs=c, n_outputs=k, hidden_size=hidden)
    spec = EstimatorSpec(
        model=cfg,
        hyperparams=HyperParams(hidden_size=hidden, window=window),
        scaling=Scaling((0.5,) * c, (0.4,) * c),
        channel_names=channels,
        label_names=MAINTENANCE_LABELS if task == "classification" else (),
        sample_rate_hz=like.sample_rate_hz if like else 20.0,
        filter_n=like.filter_n if like else 12,
        sensor_mode=like.sensor_mode if like else "rms",
        reference_steps=like.reference_steps if like else None,
        jitter=like.jitter if like else (),
    )
    return Estimator(build_model(cfg), spec)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--classifier", default=None, help="an estimator file (default: stand-in)")
    parser.add_argument(
        "--health", default=None, help="a health estimator file (default: stand-in)"
    )
    parser.add_argument("--steps", type=int, default=300, help="steps per environment")
    parser.add_argument("--block", type=int, default=10, help="steps per alternating block")
    args = parser.parse_args()

    import gymnasium as gym
    import numpy as np
    import torch

    import scara_gym  # noqa: F401
    from predictors.estimator import load_estimator
    from predictors.filters import estimator_inputs
    from predictors.health.estimator import load_health_estimator, untrained_estimator
    from predictors.health.wrapper import HealthObservation
    from predictors.wrappers import EstimatorObservation, env_sensor_facts, jitter_indices

    torch.set_num_threads(1)
    classifier = (
        load_estimator(args.classifier)
        if args.classifier
        else _stand_in("classification", 32, 40, 0)
    )
    spec = classifier.spec
    regressor = _stand_in("regression", spec.model.hidden_size, classifier.window, 1, spec)
    env_kwargs = {"randomize": True, "sensor_mode": spec.sensor_mode or "rms"}
    bare = gym.make("ScaraCurrent-v0", **env_kwargs)
    wrapped = EstimatorObservation(gym.make("ScaraCurrent-v0", **env_kwargs), classifier, regressor)
    if args.health:
        health_estimator = load_health_estimator(args.health)
    else:  # the recommended inputs: dq currents, the q currents' jitter, the command
        dq = tuple(f"J{j}_{a}" for j in range(1, 5) for a in "dq")
        q = tuple(c for c in dq if c.endswith("_q"))
        health_estimator = untrained_estimator(dq, jitter=q, command=True, sensor_mode="dq")
    hs = health_estimator.spec
    health_kwargs = {
        "randomize": True,
        "sensor_mode": hs.sensor_mode or "rms",
        "command_observation": hs.command,
    }
    bare_health = gym.make("ScaraCurrent-v0", **health_kwargs)
    health = HealthObservation(gym.make("ScaraCurrent-v0", **health_kwargs), health_estimator)
    n = spec.filter_n or 1
    jitter = jitter_indices(spec, env_sensor_facts(bare))
    rng = np.random.default_rng(0)
    actions = rng.choice([0, 0, 0, 1], size=args.steps)
    envs = {"bare": bare, "wrapped": wrapped, "bare_health": bare_health, "health": health}
    times = dict.fromkeys(envs, 0.0)
    for env in envs.values():
        env.reset(seed=5_900_000)
    for start in range(0, args.steps, args.block):
        for name, env in envs.items():
            t0 = time.perf_counter()
            for a in actions[start : start + args.block]:
                _, _, term, trunc, _ = env.step(int(a))
                if term or trunc:
                    env.reset()
            times[name] += time.perf_counter() - t0
    bare_ms, wrapped_ms, bare_health_ms, health_ms = (1e3 * times[k] / args.steps for k in envs)
    print(
        f"estimator: {spec.model.layer.upper()} hidden {spec.model.hidden_size}, window "
        f"{classifier.window} samples, {len(spec.channel_names)} inputs "
        f"({len(spec.jitter)} jitter), sensor mode {env_kwargs['sensor_mode']!r} "
        "(classifier + regressor), torch threads 1"
    )
    print(f"{'bare step':<44} {bare_ms:8.3f} ms")
    print(f"{'wrapped step (classifier + regressor)':<44} {wrapped_ms:8.3f} ms")
    print(f"wrapped / bare: {wrapped_ms / bare_ms:.3f}  (goal <= 1.2)")
    hc = health_estimator.spec.config
    print(
        f"health estimator: {hc.layer.upper()} outer {hc.outer_hidden}, inner {hc.inner} "
        f"{hc.inner_hidden}, {hc.n_inputs} inputs, environment {health_kwargs}"
        + (f" ({args.health})" if args.health else " (untrained stand-in)")
    )
    print(f"{'bare step (that environment)':<44} {bare_health_ms:8.3f} ms")
    print(f"{'health-wrapped step (HealthObservation)':<44} {health_ms:8.3f} ms")
    print(f"health_wrapped / bare: {health_ms / bare_health_ms:.3f}  (goal <= 1.2)")

    # streaming against re-running, on one recorded episode's filtered samples
    obs, _ = bare.reset(seed=5_900_001)
    periods = [estimator_inputs(obs["currents"], n, jitter)]
    for a in actions[:120]:
        obs, *_ = bare.step(int(a))
        periods.append(estimator_inputs(obs["currents"], n, jitter))
    w = classifier.window
    state = classifier.init_state()
    t_stream = t_window = t_history = 0.0
    history = np.zeros((0, len(spec.channel_names)), np.float32)
    for x in periods:
        t0 = time.perf_counter()
        _, state = classifier.step(x, state)
        t_stream += time.perf_counter() - t0
        history = np.concatenate([history, x])
        t0 = time.perf_counter()
        ends = range(history.shape[0] - x.shape[0], history.shape[0])
        wins = np.stack(
            [history[max(0, e - w + 1) : e + 1] for e in ends if e + 1 >= w] or [history[-w:]]
        )
        classifier.predict_proba(wins)
        t_window += time.perf_counter() - t0
        t0 = time.perf_counter()
        classifier.step(history, classifier.init_state())
        t_history += time.perf_counter() - t0
    m = len(periods)
    stream_ms, window_ms, history_ms = (1e3 * t / m for t in (t_stream, t_window, t_history))
    print()
    print(f"per step ({periods[0].shape[0]} new filtered samples), mean over {m} steps:")
    print(f"{'  streaming, carried hidden state':<44} {stream_ms:8.3f} ms")
    print(
        f"{'  re-running the window for each sample':<44} {window_ms:8.3f} ms "
        f"({window_ms / stream_ms:.1f} x streaming)"
    )
    print(
        f"{'  re-running the whole episode so far':<44} {history_ms:8.3f} ms "
        f"({history_ms / stream_ms:.1f} x streaming, and growing)"
    )
    bare.close()
    wrapped.close()
    bare_health.close()
    health.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
