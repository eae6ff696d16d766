"""Cost of the electrical stage (ElectricalBank.run) per decision period against bare MuJoCo.

One run, one core: each case's period (960 sub-steps x 4 joints of ``default_drives()``) and
``mujoco.mj_step`` with ``nstep`` = 960 on ``ScaraCurrentEnv().model`` (from the robot's state a
few environment steps in, in motion) are timed side by side, alternating in repetitions, in CPU
time of the calling thread; the figures are medians over repetitions (the ratio: the median of
the repetitions' ratios). The saturated cases hold the
reference at or near the voltage envelope at high speed, where the limit binds. The fast path's
deviation from the reference integrator (``ElectricalBank.run_reference``, RK4 at
``REFERENCE_STEP_RATE``, itself within ~3e-5 A of the exact solution: the deviation is mostly
the reference's own error at the kinks where the limit binds) is taken over the first
``--reference-steps`` sub-steps of each case (the reference is slow: ~2 s per 240 steps; 0
skips it).

    python benchmarks/electrical_cost.py [--repeats 15] [--reference-steps 240]

Last line: ``electrical_share_of_physics: X``, the worst case's cost over bare MuJoCo's
(goal: well under 0.1 at the environment's defaults).
"""

from __future__ import annotations

import argparse
import os
import time

import mujoco
import numpy as np

from scara_gym import ScaraCurrentEnv
from scara_gym.motor.electrical import ElectricalBank
from scara_gym.motor.inverter import InverterParams
from scara_gym.motor.pmsm import default_drives

STEPS = 960  # sub-steps per decision period at the environment's defaults
PHYSICS_DT = 1.0 / 960.0  # [s]
NOMINAL = InverterParams()  # 283 V: the environment's default link
SAGGING = InverterParams(dc_link_v=240.0)  # the envelope falls below the peak current at speed
JUMP_PERIOD = 20  # sub-steps between the 5 % case's reference steps
SATURATED_SHARE = 0.05
MOVING_STEPS = 5  # environment steps before the bare MuJoCo period is taken


def cases() -> dict[str, tuple[np.ndarray, np.ndarray, InverterParams, np.ndarray | None]]:
    """(i_q reference, electrical speed (joints, steps), inverter, flux scale) per case."""
    drives = default_drives()
    top = np.array([d.motor.pole_pairs * d.motor.max_speed_rad_s for d in drives])[:, None]
    peak = np.array([d.motor.peak_current_a for d in drives])[:, None]
    k = np.arange(STEPS)
    held = np.repeat(top, STEPS, axis=1)
    bump = np.sin(np.pi * k / STEPS) ** 2
    slope = np.sin(2.0 * np.pi * k / STEPS)
    up = (k // (JUMP_PERIOD // 2)) % 2 == 1  # half of each jump period at the peak
    ripple = 1.0 + 0.03 * np.sin(2.0 * np.pi * 7.0 * k / STEPS)
    return {
        "unsaturated: full-speed move, 60 % peak current, 283 V": (
            0.6 * peak * slope,
            top * bump,
            NOMINAL,
            None,
        ),
        "5 % saturated: max speed, reference 20 % -> 100 % peak every 20 steps, 283 V": (
            np.where(up, 1.0, 0.2) * peak,
            held,
            NOMINAL,
            None,
        ),
        "5 % saturated: max speed, peak current for the first 5 % of the period, 240 V": (
            np.where(k < SATURATED_SHARE * STEPS, 1.0, 0.2) * peak,
            held,
            SAGGING,
            None,
        ),
        "fully saturated: max speed, peak current (above the envelope), 240 V": (
            np.repeat(peak, STEPS, axis=1),
            held,
            SAGGING,
            None,
        ),
        "fully saturated: speed rippling 3 % at 97 % of max, Psi_f at 90 %, 240 V": (
            np.repeat(peak, STEPS, axis=1),
            0.97 * top * ripple,
            SAGGING,
            np.full(4, 0.9),
        ),
    }


def deviation(drives, inverter, ref, omega, flux, steps: int) -> float:
    """Max |i_q - i_q of the reference integrator| [A] over the first ``steps`` sub-steps."""
    fast = ElectricalBank(drives, PHYSICS_DT, inverter=inverter)
    slow = ElectricalBank(drives, PHYSICS_DT, inverter=inverter)
    a = fast.run(ref[:, :steps], omega[:, :steps], flux)
    b = slow.run_reference(ref[:, :steps], omega[:, :steps], flux)
    return float(np.max(np.abs(a.i_q_a - b.i_q_a)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--reference-steps", type=int, default=240)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    drives = default_drives()
    env = ScaraCurrentEnv()
    env.reset(seed=0)
    for _ in range(MOVING_STEPS):  # bare MuJoCo steps the robot in motion, as in the env
        env.step(0)
    model, data = env.model, mujoco.MjData(env.model)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, env.data, state, spec)
    ctrl = env.data.ctrl.copy()
    table = cases()
    banks = {name: ElectricalBank(drives, PHYSICS_DT, inverter=c[2]) for name, c in table.items()}
    times = {name: [] for name in table}
    physics = []
    for _ in range(args.repeats):
        mujoco.mj_setState(model, data, state, spec)
        data.ctrl[:] = ctrl
        t0 = time.thread_time()
        mujoco.mj_step(model, data, nstep=STEPS)
        physics.append(time.thread_time() - t0)
        for name, (ref, omega, _, flux) in table.items():
            banks[name].reset()
            t0 = time.thread_time()
            out = banks[name].run(ref, omega, flux)
            times[name].append(time.thread_time() - t0)
    env.close()
    bare = np.array(physics)
    print(f"bare MuJoCo period ({STEPS} x mj_step): {1e3 * np.median(bare):.3f} ms (median)")
    worst = 0.0
    for name, (ref, omega, inverter, flux) in table.items():
        share = float(np.median(np.array(times[name]) / bare))
        worst = max(worst, share)
        banks[name].reset()
        out = banks[name].run(ref, omega, flux)
        saturated = 100.0 * float(out.saturated_fraction.mean())
        line = (
            f"{name}: {1e3 * np.median(times[name]):.3f} ms, {share:.4f} of bare physics, "
            f"saturated {saturated:.1f} % of sub-steps"
        )
        if args.reference_steps > 0:
            error = deviation(drives, inverter, ref, omega, flux, args.reference_steps)
            line += f", max |i_q - reference| {error:.1e} A"
        print(line)
    print(f"electrical_share_of_physics: {worst:.4f}")


if __name__ == "__main__":
    main()
