"""Cross-check of scara_gym's electrical machine against gym-electric-motor's PMSM, and its cost.

gym-electric-motor (GEM) is not a dependency of the package. Install it into the venv for this
script only; its runtime needs (gymnasium, numpy, scipy, matplotlib) are already there, and
``--no-deps`` keeps its test extras out:

    .venv/bin/pip install --no-deps gym-electric-motor==3.0.3
    python benchmarks/pmsm_crosscheck.py [--repeats 30]

Per motor class (200 W, 100 W) and operating point (motor speed, torque) the electrical stage
runs to steady state; GEM's motor gives the same point independently: i_q by inverting its
torque equation, (u_d, u_q) as the zero of its electrical ODE, and i_q again by integrating its
ODE under our steady voltages. The voltage envelope (the largest i_q the SVPWM limit allows) is
checked against the root of GEM's steady voltage magnitude. Also printed: the required phase-peak
voltage of each joint at its maximum speed and peak current against U_DC / sqrt(3), and the
stage's CPU time per decision period (960 sub-steps x 4 joints).

Last line: ``pmsm_crosscheck_max_rel_error: X`` (goal X <= 0.01).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from scara_gym.motor.electrical import ElectricalBank
from scara_gym.motor.inverter import InverterParams, q_current_envelope, steady_state_voltage
from scara_gym.motor.pmsm import (
    TWO_PI,
    JointDrive,
    PMSMParams,
    Transmission,
    default_drives,
    servo_100w,
    servo_200w,
)

try:
    from gym_electric_motor.physical_systems.electric_motors import (
        PermanentMagnetSynchronousMotor,
    )
except ImportError as exc:  # pragma: no cover - the script says how to install it
    raise SystemExit(
        "gym-electric-motor is needed: .venv/bin/pip install --no-deps gym-electric-motor==3.0.3"
    ) from exc

RPM = TWO_PI / 60.0
PHYSICS_DT = 1.0 / 960.0  # the environment's default sub-step [s]
STEPS_PER_PERIOD = 960
SETTLE_STEPS = 480  # 0.5 s: hundreds of electrical and loop time constants
# (motor speed [rpm], torque as a fraction of the peak torque); braking at one point
OPERATING_POINTS = ((1000.0, 0.3), (3000.0, 0.6), (4500.0, -0.6), (6000.0, 0.9))
ENVELOPE_LINK = InverterParams(dc_link_v=240.0)  # a sagging link, where the limit binds at speed
ENVELOPE_SPEED_RPM = 6000.0


def gem_motor(m: PMSMParams) -> PermanentMagnetSynchronousMotor:
    return PermanentMagnetSynchronousMotor(
        motor_parameter=dict(
            p=m.pole_pairs,
            l_d=m.inductance_h,
            l_q=m.inductance_h,
            r_s=m.stator_resistance_ohm,
            psi_p=m.flux_linkage_wb,
            j_rotor=m.rotor_inertia_kgm2,
        ),
        limit_values=dict(i=4.0 * m.peak_current_a, u=2.0 * 400.0, omega=2.0 * m.max_speed_rad_s),
        nominal_values=dict(i=m.peak_current_a, u=2.0 * 283.0, omega=m.max_speed_rad_s),
    )


def gem_steady_voltage(motor, i_d: float, i_q: float, omega_m: float) -> np.ndarray:
    """(u_d, u_q) where GEM's current derivatives vanish (its ODE is affine in u)."""
    state = np.array([i_d, i_q, 0.0])
    f0 = motor.electrical_ode(state, [0.0, 0.0], omega_m)[:2]
    columns = [motor.electrical_ode(state, e, omega_m)[:2] - f0 for e in ([1.0, 0.0], [0.0, 1.0])]
    return np.linalg.solve(np.column_stack(columns), -f0)


def gem_current_under(motor, u: np.ndarray, omega_m: float, seconds: float) -> np.ndarray:
    """GEM's currents after ``seconds`` from rest under constant voltages ``u``."""
    sol = solve_ivp(
        lambda t, x: motor.electrical_ode(x, u, omega_m),
        (0.0, seconds),
        np.zeros(3),
        method="LSODA",
        rtol=1e-10,
        atol=1e-12,
    )
    return sol.y[:2, -1]


def ours_steady(m: PMSMParams, omega_e: float, i_q_ref: float, inverter: InverterParams):
    drive = JointDrive(m, Transmission.gearbox(1.0, 1.0))
    bank = ElectricalBank((drive,), PHYSICS_DT, inverter=inverter)
    out = bank.run(np.full((1, SETTLE_STEPS), i_q_ref), np.full((1, SETTLE_STEPS), omega_e))
    return out.i_q_a[0, -1], out.u_d_v[0, -1], out.u_q_v[0, -1], out.voltage_saturated[0, -1]


def rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1e-12)


def crosscheck() -> float:
    worst = 0.0
    inverter = InverterParams()
    print("steady state against GEM 3.0.3 (relative differences)")
    print(
        f"{'motor':>6} {'rpm':>6} {'T [N·m]':>8} {'i_q [A]':>8} {'u_d [V]':>8} {'u_q [V]':>8}"
        f" {'d i_q':>9} {'d u_d':>9} {'d u_q':>9} {'d i_q(ode)':>10}"
    )
    for name, m in (("200 W", servo_200w()), ("100 W", servo_100w())):
        gem = gem_motor(m)
        peak_torque = m.torque_constant_nm_per_a * m.peak_current_a
        for rpm, fraction in OPERATING_POINTS:
            omega_m = rpm * RPM
            torque = fraction * peak_torque
            i_q, u_d, u_q, saturated = ours_steady(
                m, m.pole_pairs * omega_m, torque / m.torque_constant_nm_per_a, inverter
            )
            gem_iq = torque / gem.torque([0.0, 1.0, 0.0])
            gem_u = gem_steady_voltage(gem, 0.0, gem_iq, omega_m)
            gem_i = gem_current_under(gem, np.array([u_d, u_q]), omega_m, 0.1)
            errors = (rel(i_q, gem_iq), rel(u_d, gem_u[0]), rel(u_q, gem_u[1]), rel(gem_i[1], i_q))
            worst = max(worst, *errors)
            flag = "  (saturated!)" if saturated else ""
            print(
                f"{name:>6} {rpm:6.0f} {torque:8.4f} {i_q:8.4f} {u_d:8.3f} {u_q:8.3f} "
                + " ".join(f"{e:9.2e}" for e in errors[:3])
                + f" {errors[3]:10.2e}{flag}"
            )
    print(
        f"\nvoltage envelope at {ENVELOPE_SPEED_RPM:.0f} rpm, U_DC = {ENVELOPE_LINK.dc_link_v:g} V"
        " (largest steady i_q with i_d = 0)"
    )
    limit = ENVELOPE_LINK.voltage_limit_v
    for name, m in (("200 W", servo_200w()), ("100 W", servo_100w())):
        gem = gem_motor(m)
        omega_m = ENVELOPE_SPEED_RPM * RPM
        closed = float(q_current_envelope(m, ENVELOPE_LINK, m.pole_pairs * omega_m)[1])
        gem_root = brentq(
            lambda i, gem=gem, omega_m=omega_m: (
                np.hypot(*gem_steady_voltage(gem, 0.0, i, omega_m)) - limit
            ),
            0.0,
            4.0 * m.peak_current_a,
            xtol=1e-12,
        )
        delivered = ours_steady(m, m.pole_pairs * omega_m, m.peak_current_a, ENVELOPE_LINK)[0]
        errors = (rel(closed, gem_root), rel(delivered, gem_root))
        worst = max(worst, *errors)
        print(
            f"{name:>6} closed form {closed:.5f} A, GEM root {gem_root:.5f} A, delivered "
            f"{delivered:.5f} A (peak {m.peak_current_a:.3f} A): rel {errors[0]:.2e}, {errors[1]:.2e}"
        )
    return worst


def voltage_margins() -> None:
    inverter = InverterParams()
    limit = inverter.voltage_limit_v
    print(
        f"\nrequired phase-peak voltage at max speed and peak current, U_DC/sqrt(3) = {limit:.1f} V"
    )
    for joint, drive in zip(("J1", "J2", "J3", "J4"), default_drives(), strict=True):
        m = drive.motor
        u_d, u_q = steady_state_voltage(m, m.pole_pairs * m.max_speed_rad_s, m.peak_current_a)
        need = float(np.hypot(u_d, u_q))
        print(f"{joint}: {need:6.1f} V needed, margin {100.0 * (limit - need) / limit:5.2f} %")


def profile(steps: int, peak_speed_e: np.ndarray, peak_current: np.ndarray) -> tuple:
    """A point-to-point move per joint in one period: speed a smooth bump, current its slope."""
    s = np.sin(np.pi * np.arange(steps) / steps) ** 2
    ds = np.sin(2.0 * np.pi * np.arange(steps) / steps)
    return peak_current[:, None] * ds, peak_speed_e[:, None] * s


def held(steps: int, speed_e: np.ndarray, current: np.ndarray, share: float) -> tuple:
    """Speed held; the current at ``current`` for the first ``share`` of the period, then 20 %."""
    on = np.arange(steps) < share * steps
    ref = np.where(on, 1.0, 0.2) * current[:, None]
    return ref, np.repeat(speed_e[:, None], steps, axis=1)


def stage_cost(repeats: int) -> None:
    drives = default_drives()
    max_e = np.array([d.motor.pole_pairs * d.motor.max_speed_rad_s for d in drives])
    peak = np.array([d.motor.peak_current_a for d in drives])
    n = STEPS_PER_PERIOD
    nominal = InverterParams()
    cases = {
        "study speed (6 % of max), 30 % peak current": (
            profile(n, 0.06 * max_e, 0.3 * peak),
            nominal,
            None,
        ),
        "full speed, peak current": (profile(n, max_e, peak), nominal, None),
        "full speed, peak current, Psi_f at 90 %": (
            profile(n, max_e, peak),
            nominal,
            np.full(4, 0.9),
        ),
        "max speed held, peak current for 5 % of the period, 240 V link": (
            held(n, max_e, peak, 0.05),
            ENVELOPE_LINK,
            None,
        ),
        "max speed held, peak current all period, 240 V link (worst case)": (
            held(n, max_e, peak, 1.0),
            ENVELOPE_LINK,
            None,
        ),
    }
    print(f"\nstage cost per decision period ({n} sub-steps x 4 joints), CPU time, median")
    for name, ((ref, omega), inverter, flux) in cases.items():
        bank = ElectricalBank(drives, PHYSICS_DT, inverter=inverter)
        times = []
        for _ in range(repeats):
            bank.reset()
            t0 = time.thread_time()
            out = bank.run(ref, omega, flux_scale=flux)
            times.append(time.thread_time() - t0)
        sat = 100.0 * out.saturated_fraction.mean()
        print(f"{name}: {1e3 * np.median(times):.3f} ms (saturated {sat:.1f} % of sub-steps)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    worst = crosscheck()
    voltage_margins()
    stage_cost(args.repeats)
    print(f"pmsm_crosscheck_max_rel_error: {worst:.2e}")


if __name__ == "__main__":
    main()
