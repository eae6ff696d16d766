"""How each joint's wear shows in its currents, robot to robot: the RMS against the peak.

For randomised robots of the class (``randomize=True``), runs each joint at a fixed wear (the
wear process frozen, no obstructions or sensor faults) and prints, per joint, the log-ratio of
two statistics of its EMI-filtered currents over the same robot's with new parts, pooled over
``--periods`` periods at nominal speed: the RMS (what the RMS-threshold baseline and
``level_ratio`` read) and the ``--quantile`` of the absolute current (``peak_ratio``). A
statistic whose ratio spreads less over robots at the same wear tells wear apart better.

The ``peak, demag`` rows repeat the peak for the same robots with the worn joint demagnetised
(as ``WearConfig.demag_probability`` draws it for some joints: Psi_f falls with the wear),
which raises every current of the joint by the same factor: a self-calibrated ratio cannot tell
that from a higher wear.

The ``peak, motor`` rows give the same quantile of the motor's own q-axis current (from
``info``: what a perfect sensor would read, without the RMS converter's lag, the offset and the
ADC's steps). Where they spread as much as the ``peak`` rows, the spread is the robots'
physics (the payload's and the arm's inertia against the friction that wear raises), which no
better sensing of the amplitude undoes.

The ``drag, motor`` rows give the mean of the motor's q-axis current along the motion
(``i_q`` times the sign of the joint's velocity, where the joint moves faster than
``agents.current_trackers.MOVING_SHARE`` of its top speed): over a move from rest to rest the
inertia's current cancels, and what stays is the current that drives against friction, which wear
raises. Its spread bounds what an inertia-free statistic could read; reading it needs the currents'
sign and the motion's direction, which the RMS transducer does not give. Demagnetisation scales it
like every current of the joint (rows ``drag, motor, demag``). The ``drag, dq sensor`` rows
read the same from the q channel of ``sensor_mode="dq"`` (EMI-filtered, with the sensor's
errors), the direction and the moving samples taken from the program's commanded velocity
(``command_observation=True``: what the robot's controller knows from its program), filtered
alike. The ``peak, dq sensor`` rows give the peak of the q channel alone (what the features
read with a dq sensor), the ``peak, dq, d+q`` rows that of the d and q channels pooled: the d
current, which field-oriented control holds near 0, carries no torque and lowers the pooled
quantile. The ``ripple, dq sensor`` rows give the 0.75 quantile of the absolute
sample-to-sample change of the raw q channel where the joint moves, minus the same robot's
with new parts [A] (what ``ripple_rise`` reads): a bearing defect's torque ripple, periodic in
the motor angle and an absolute share of the rated torque, makes a turning motor's current
jitter, which the EMI filter averages away.

The ``rise`` rows give the ``--rise-quantile`` of the absolute current minus the same robot's
with new parts [A], a difference, not a ratio (what ``current_rise`` reads): friction and a
bearing defect's ripple (an absolute share of the rated torque) add current at the dwells and
slow stretches, while demagnetisation scales every current of the joint, so a low quantile's
rise moves unlike the peak's, on the shoulder even the other way.

    python studies/wear_signatures.py [--robots 12] [--periods 10] [--quantile 0.95]
        [--rise-quantile 0.5]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

JOINTS = ("J1", "J2", "J3", "J4")
WEARS = (0.5, 0.9)


def pooled_statistics(
    env, seed: int, wear: dict[str, float], periods: int, quantiles: tuple[float, float]
):
    """(RMS, each of ``quantiles`` of |i|, the first of ``quantiles`` of the motor's |i_q|, the
    motor's mean i_q along the motion) per joint [A], pooled over ``periods`` periods after
    one."""
    from agents.baselines import joint_samples
    from predictors.reference import channel_levels

    env.reset(seed=seed, options={"wear": wear} if wear else None)
    env.step(0)  # the first period starts from rest
    periods_seen, motor, velocity = [], [], []
    for _ in range(periods):
        obs, _, _, _, info = env.step(0)
        periods_seen.append(joint_samples(obs["currents"]))
        motor.append(info["motor_current_q"])
        velocity.append(info["joint_velocity"])
    samples = np.concatenate(periods_seen, axis=1)
    motor, velocity = np.concatenate(motor), np.concatenate(velocity)
    return (
        channel_levels(samples.T),
        *np.quantile(np.abs(samples), quantiles, axis=1),
        np.quantile(np.abs(motor), quantiles[0], axis=0),
        along_motion(motor, velocity),
    )


def along_motion(current: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """Per joint, the mean of signed ``current`` (samples, joints) [A] times the sign of
    ``velocity`` (samples, joints) where the joint moves (faster than
    :data:`agents.current_trackers.MOVING_SHARE` of its top speed over the pooled periods)."""
    from agents.current_trackers import MOVING_SHARE

    moving = np.abs(velocity) > MOVING_SHARE * np.abs(velocity).max(axis=0)
    return np.array(
        [np.mean(current[m, j] * np.sign(velocity[m, j])) for j, m in enumerate(moving.T)]
    )


def dq_sensor_statistics(
    env, seed: int, wear: dict[str, float], periods: int, quantile: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per joint, of the EMI-filtered currents of a ``sensor_mode="dq"`` env made with
    ``command_observation=True``, pooled over ``periods`` periods after one: :func:`along_motion`
    of the q channel along the commanded velocity [A], the ``quantile`` of the absolute q
    channel, the same of the d and q channels pooled [A]; and the
    :func:`agents.current_trackers.ripple_level` of the raw q channel [A]."""
    from agents.baselines import joint_samples
    from agents.current_trackers import moving_changes, ripple_level
    from agents.feature_config import FeatureConfig
    from predictors.filters import anti_pulse_average

    env.reset(seed=seed, options={"wear": wear} if wear else None)
    env.step(0)
    filter_n = FeatureConfig().filter_n  # the features' filter, for the currents and command
    pooled, velocity, jitter = [], [], []
    for _ in range(periods):
        obs = env.step(0)[0]
        pooled.append(joint_samples(obs["currents"], filter_n))
        command = np.asarray(obs["command_velocity"], dtype=np.float64)
        raw_q = np.asarray(obs["currents"], dtype=np.float64)[:, 1::2].T
        jitter.append(moving_changes(raw_q, command.T))
        velocity.append(anti_pulse_average(command, filter_n))
    samples = np.concatenate(pooled, axis=1)
    q = samples[:, 1::2]  # a joint's samples are (d, q) pairs
    return (
        along_motion(q.T, np.concatenate(velocity)),
        np.quantile(np.abs(q), quantile, axis=1),
        np.quantile(np.abs(samples), quantile, axis=1),
        ripple_level(jitter),
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=12)
    parser.add_argument("--periods", type=int, default=10)
    parser.add_argument("--quantile", type=float, default=0.95)
    parser.add_argument("--rise-quantile", type=float, default=0.5)
    parser.add_argument("--first-seed", type=int, default=100)
    args = parser.parse_args()
    if args.robots < 2 or args.periods < 1 or not 0.5 <= args.quantile <= 1.0:
        parser.error("--robots must be >= 2, --periods >= 1 and --quantile in [0.5, 1]")
    if not 0.0 <= args.rise_quantile <= 1.0:
        parser.error(f"--rise-quantile must be in [0, 1], got {args.rise_quantile}")
    quantiles = (args.quantile, args.rise_quantile)

    import gymnasium as gym

    import scara_gym  # noqa: F401  (registers ScaraCurrent-v0)
    from scara_gym.faults.config import FaultConfig
    from scara_gym.faults.wear import WearConfig

    def frozen_env(demag_probability: float, sensor_mode: str = "rms") -> gym.Env:
        frozen = WearConfig(rate=(1e-9, 1e-9), demag_probability=demag_probability)
        faults = FaultConfig(None, frozen, None, winding=None)  # wear stays where it is set
        return gym.make(
            "ScaraCurrent-v0",
            randomize=True,
            faults=faults,
            sensor_mode=sensor_mode,
            command_observation=sensor_mode == "dq",
        )

    env, demag_env, dq_env = frozen_env(0.0), frozen_env(1.0), frozen_env(0.0, "dq")
    kinds = (
        "rms",
        "peak",
        "peak, demag",
        "peak, motor",
        "drag, motor",
        "drag, motor, demag",
        "drag, dq sensor",
        "peak, dq sensor",
        "peak, dq, d+q",
        "ripple, dq sensor",
        "rise",
        "rise, demag",
    )
    ratios = {(k, w): np.zeros((args.robots, 4)) for k in kinds for w in WEARS}
    try:
        for r in range(args.robots):
            seed = args.first_seed + r
            new = pooled_statistics(env, seed, {}, args.periods, quantiles)
            dq_new = dq_sensor_statistics(dq_env, seed, {}, args.periods, args.quantile)
            for j, joint in enumerate(JOINTS):
                for w in WEARS:
                    worn = pooled_statistics(env, seed, {joint: w}, args.periods, quantiles)
                    demag = pooled_statistics(demag_env, seed, {joint: w}, args.periods, quantiles)
                    pairs = (
                        (worn[0], new[0]),
                        (worn[1], new[1]),
                        (demag[1], new[1]),
                        (worn[3], new[3]),
                        (worn[4], new[4]),
                        (demag[4], new[4]),
                    )
                    for k, (a, b) in zip(kinds[:6], pairs, strict=True):
                        ratios[(k, w)][r, j] = np.log(a[j] / b[j])
                    dq_worn = dq_sensor_statistics(
                        dq_env, seed, {joint: w}, args.periods, args.quantile
                    )
                    for k, a, b in zip(kinds[6:9], dq_worn[:3], dq_new[:3], strict=True):
                        ratios[(k, w)][r, j] = np.log(a[j] / b[j])
                    ratios[("ripple, dq sensor", w)][r, j] = dq_worn[3][j] - dq_new[3][j]
                    ratios[("rise", w)][r, j] = worn[2][j] - new[2][j]
                    ratios[("rise, demag", w)][r, j] = demag[2][j] - new[2][j]
    finally:
        for e in (env, demag_env, dq_env):
            e.close()
    print(
        f"log-ratio to the same robot with new parts (rise: difference [A] of the "
        f"{args.rise_quantile} quantile; ripple: difference [A]), {args.robots} randomised robots:"
    )
    print(f"{'statistic':18}  wear   " + "  ".join(f"{j:>25}" for j in JOINTS))
    for k in kinds:
        for w in WEARS:
            x = ratios[(k, w)]
            d = 3 if k.startswith("ripple") else 2  # the ripple's rises are tens of mA
            cells = [
                f"{m:5.{d}f} ± {s:4.{d}f} [{lo:5.{d}f},{hi:5.{d}f}]"
                for m, s, lo, hi in zip(x.mean(0), x.std(0), x.min(0), x.max(0), strict=True)
            ]
            print(f"{k:18}  {w:4.1f}   " + "  ".join(f"{c:>25}" for c in cells))
    spread = ratios[("peak", 0.9)].std(0) / ratios[("rms", 0.9)].std(0)
    print(
        "spread of the peak ratio over the RMS ratio's at wear 0.9: "
        + ", ".join(f"{j} {s:.2f}" for j, s in zip(JOINTS, spread, strict=True))
    )
    read = ("peak", "peak, motor", "drag, motor", "drag, dq sensor", "peak, dq sensor")
    for k in (*read, "ripple, dq sensor"):
        x = ratios[(k, 0.9)]
        print(
            f"{k} ratio at wear 0.9, spread over its mean (as a share of the wear it reads): "
            + ", ".join(
                f"{j} {s:.2f}" for j, s in zip(JOINTS, x.std(0) / np.abs(x.mean(0)), strict=True)
            )
        )
    for k in ("peak", "drag, motor", "rise"):
        reads = ratios[(f"{k}, demag", 0.9)].mean(0) / ratios[(k, 0.9)].mean(0)
        print(
            f"{k} of a demagnetised joint over a sound one's at wear 0.9: "
            + ", ".join(f"{j} {x:.2f}" for j, x in zip(JOINTS, reads, strict=True))
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
