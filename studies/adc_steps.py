"""How many ADC steps the wrist's (J4's) RMS current spans in the study's scenarios S1–S6.

The J4 motor (100 W, 4.1 A peak) carries a few mA to tens of mA at the study's speeds
(V = 3 % and 6 %). On the Hall transducer's own ±19.2 A range a 12-bit ADC step is 9.4 mA, so
the current spans a few steps at most; on the range matched to the motor (the default
``sensor_range="matched"``, 1.25 x peak, ±5.1 A) a step is 2.5 mA. For each scenario this
runs the decision periods of one program cycle after ``reset(options={"scenario": ...})``
(about 58 periods at V = 3 %, 29 at 6 %; ``--periods`` sets a count instead) with an ideal
RMS sensor (the exact RMS reading, the same on either range) and prints J4's RMS current:
its mean over the samples where J4 moves (the wrist turns for a few seconds of each cycle and
holds still the rest), the largest reading, and the ADC steps (current / LSB) each spans on
the transducer's range and on the matched one.

    python studies/adc_steps.py [--periods N]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

#: The joint the table is about: the wrist, the smallest current of the four.
JOINT = 3
#: The reset seed of every scenario (the scenarios switch every fault process off).
SEED = 0
#: J4 moves where its joint speed exceeds this [rad/s] (its cruise at V = 3 % is 0.15 rad/s).
MOVING_RAD_S = 1e-3
#: The most periods one cycle may take (a stalled program ends the run).
MAX_PERIODS = 600
#: ADC samples per decision period (240 Hz x 1 s, the environment's defaults).
SAMPLES_PER_PERIOD = 240


def lsb_a(sensor_range: str) -> float:
    """J4's ADC step [A] with ``sensor_range`` (an environment built, not run)."""
    from scara_gym import ScaraCurrentEnv

    env = ScaraCurrentEnv(sensor_mode="rms", ideal_sensor=True, sensor_range=sensor_range)
    try:
        return float(env.sensors.lsb_a[JOINT])
    finally:
        env.close()


def j4_rms(scenario: str, periods: int | None) -> tuple[np.ndarray, np.ndarray]:
    """J4's ideal RMS readings [A] and whether J4 moves, per sample, over ``periods`` periods
    after the scenario's reset (None: until one program cycle is done)."""
    from scara_gym import ScaraCurrentEnv
    from scara_gym.envs.maintenance import ACTION_NOMINAL

    env = ScaraCurrentEnv(sensor_mode="rms", ideal_sensor=True)
    readings, moving = [], []
    try:
        env.reset(seed=SEED, options={"scenario": scenario})
        for _ in range(periods or MAX_PERIODS):
            obs, _, _, _, info = env.step(ACTION_NOMINAL)
            readings.append(obs["currents"][:, JOINT].astype(np.float64))
            moving.append(np.abs(info["joint_velocity"][:, JOINT]) > MOVING_RAD_S)
            if periods is None and info["cycles_done"] >= 1.0:
                break
    finally:
        env.close()
    return np.concatenate(readings), np.concatenate(moving)


def main(argv: list[str] | None = None) -> None:
    from scara_gym import SCENARIOS

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--periods", type=int, default=None, help="decision periods (default: one cycle)"
    )
    args = parser.parse_args(argv)
    if args.periods is not None and not 1 <= args.periods <= MAX_PERIODS:
        parser.error(f"--periods must lie in [1, {MAX_PERIODS}], got {args.periods}")
    old, new = lsb_a("transducer"), lsb_a("matched")
    print(f"J4 ADC step: {old * 1e3:.2f} mA on ±19.2 A (transducer), {new * 1e3:.2f} mA matched")
    span = f"{args.periods} periods" if args.periods else "one program cycle"
    print(f"{span} after reset, ideal RMS sensor; steps = current / LSB\n")
    print(
        "| scenario | periods | J4 RMS moving [A] | J4 RMS max [A] | steps ±19.2 A "
        "(moving / max) | steps matched (moving / max) |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    for scenario in SCENARIOS:
        rms, moving = j4_rms(scenario, args.periods)
        periods = len(rms) // SAMPLES_PER_PERIOD
        level = rms[moving].mean() if moving.any() else float("nan")
        top = rms.max()
        print(
            f"| {scenario} | {periods} | {level:.4f} | {top:.4f} | {level / old:.1f} / "
            f"{top / old:.1f} | {level / new:.1f} / {top / new:.1f} |"
        )


if __name__ == "__main__":
    main()
