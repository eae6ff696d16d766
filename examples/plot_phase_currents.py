"""Run ScaraCurrent-v0 for a few pick-and-place cycles and plot every joint's phase currents.

    python examples/plot_phase_currents.py [--seconds 4] [--speed 1.0] [--out runs/phase_currents.png]

The top row of each panel is what the Hall sensors and the PLC's ADC report (noise and EMI
spikes included); the thin line is the exact current (the same seed with ``ideal_sensor=True``).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import gymnasium as gym
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import scara_gym  # noqa: E402,F401


def record(seconds: int, speed: float, ideal: bool) -> tuple[np.ndarray, np.ndarray]:
    env = gym.make("ScaraCurrent-v0", sensor_mode="abc", ideal_sensor=ideal, faults=False)
    env.reset(seed=0, options={"speed": speed})
    currents, times = [], []
    for _ in range(seconds):
        obs, *_, info = env.step(0)
        currents.append(obs["currents"])
        times.append(info["sample_times_s"])
    env.close()
    return np.concatenate(times), np.concatenate(currents)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=int, default=4)
    parser.add_argument(
        "--speed", type=float, default=1.0, help="fraction of maximum speed, (0, 1]"
    )
    parser.add_argument("--out", type=Path, default=Path("runs/phase_currents.png"))
    args = parser.parse_args()
    t, measured = record(args.seconds, args.speed, ideal=False)
    _, exact = record(args.seconds, args.speed, ideal=True)
    fig, axes = plt.subplots(4, 1, figsize=(11, 9), sharex=True)
    for j, ax in enumerate(axes):
        for p, colour in enumerate(("tab:red", "tab:green", "tab:blue")):
            ax.plot(t, measured[:, 3 * j + p], color=colour, lw=0.8, label=f"i_{'abc'[p]} measured")
            ax.plot(t, exact[:, 3 * j + p], color="k", lw=0.4, alpha=0.6)
        span = 1.4 * max(np.abs(exact[:, 3 * j : 3 * j + 3]).max(), 0.05)
        ax.set_ylim(-span, span)  # EMI spikes run off the panel: the filter's job
        ax.set_ylabel(f"J{j + 1} [A]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", ncol=3, fontsize=8)
    axes[-1].set_xlabel("simulated time [s]")
    fig.suptitle(
        f"ScaraCurrent-v0 phase currents at {args.speed:.0%} speed (closed-loop Hall + 12-bit ADC, 240 Hz)"
    )
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(f".{args.out.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
