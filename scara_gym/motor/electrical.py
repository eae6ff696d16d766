"""The electrical machine and drive of each joint: dq voltage equations, current loops, inverter.

Per motor (L_d = L_q = L), with the plant's Psi_f (demagnetisation scales it):

    u_d = R i_d + L di_d/dt - w_e L i_q,    u_q = R i_q + L di_q/dt + w_e (L i_d + Psi_f),

driven by the PI current loops of :mod:`scara_gym.motor.current_loop` (i_d reference 0, i_q
reference the torque demand limited to the peak current) through the inverter's voltage limit
(:mod:`scara_gym.motor.inverter`). References and w_e are held over each physics sub-step.

With decoupling and back-calculation, the integrator's deviation w = z - R i obeys
w' = x + a (w - x) per sub-step in and out of saturation (x = j w_e (Psi_plant - Psi_control)),
and where the limit does not bind the current has the exact solution

    i' = p i + (1 - p) r + c (w - x),  a = exp(-R/L dt),  p = exp(-w_c dt),
    c = (a - p) / (L (w_c - R/L)),

so a period is first one compiled pass of these recurrences (the "free" solution, all joints),
checked against the circle at each step's start and end. The flagged steps then go
through the limit together by Newton sweeps over the period
(:func:`~scara_gym.motor.newton_sweep.sweep`, each sub-step solved by
:func:`~scara_gym.motor.saturated_steps.solve_sub_steps`). Where that path does not
hold (no decoupling, no anti-windup, the d axis not at rest) the joint goes through the
reference integrator, :func:`~scara_gym.motor.current_loop.integrate_sequential`, where the
limit binds; :meth:`ElectricalBank.run_reference` takes a whole period through it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scara_gym._compiled import clip, compiled
from scara_gym._validation import check_instance, check_real
from scara_gym.motor.current_loop import (
    REFERENCE_STEP_RATE,
    CurrentLoopParams,
    LoopConstants,
    integrate_sequential,
)
from scara_gym.motor.inverter import InverterParams
from scara_gym.motor.newton_sweep import sweep
from scara_gym.motor.pmsm import TWO_PI, JointDrive
from scara_gym.motor.transforms import dq_to_abc

# relative slack on the voltage circle, so rounding at the limit does not count as saturation
_LIMIT_SLACK = 1e-12


@dataclass
class ElectricalOutput:
    """The drive's currents and voltages at the end of each physics sub-step, arrays (joints, steps)."""

    i_d_a: np.ndarray  # delivered d-axis current (phase amplitude) [A]
    i_q_a: np.ndarray  # delivered q-axis current [A]
    u_d_v: np.ndarray  # applied d-axis voltage (phase peak) [V]
    u_q_v: np.ndarray
    i_q_reference_a: np.ndarray  # the q reference after the peak-current limit [A]
    voltage_saturated: np.ndarray  # bool: the voltage limit bound during the step

    @property
    def saturated_fraction(self) -> np.ndarray:
        """Fraction of the sub-steps in voltage saturation, per joint."""
        return self.voltage_saturated.mean(axis=1)

    def phase_currents(self, theta_e_rad: np.ndarray) -> np.ndarray:
        """Phase currents (joints, steps, 3) [A] at electrical angles (joints, steps)."""
        return dq_to_abc(np.stack((self.i_d_a, self.i_q_a), axis=-1), theta_e_rad)


@dataclass
class _Free:
    """The unsaturated solution from some step on, rows of joints.

    Currents and deviations (w = z - R i) are (rows, steps + 1): column k is step k's start,
    the last column the end; None is zero throughout. Voltages are (rows, steps).
    """

    i_q: np.ndarray
    w_q: np.ndarray | None
    i_d: np.ndarray | None
    w_d: np.ndarray | None
    u_d_start: np.ndarray
    u_q_start: np.ndarray
    u_d_end: np.ndarray
    u_q_end: np.ndarray
    over: np.ndarray  # bool: the command outside the circle at the step's start or end
    flagged: np.ndarray  # bool (rows,): ``over`` somewhere in the row
    end_current: np.ndarray  # complex (rows,): i_d + j i_q at the end, where nothing is flagged
    end_integrator: np.ndarray  # complex (rows,): z_d + j z_q there

    def state(self, row: int, k: int) -> tuple[complex, complex]:
        """(current, deviation) of ``row`` at column ``k``."""

        def at(y: np.ndarray | None) -> float:
            return 0.0 if y is None else float(y[row, k])

        return complex(at(self.i_d), at(self.i_q)), complex(at(self.w_d), at(self.w_q))


class ElectricalBank:
    """The joint motors' electrical side as one stage, stepped one decision period at a time.

    State (currents and integrators) carries over from one :meth:`run` to the next.
    """

    def __init__(
        self,
        drives: tuple[JointDrive, ...],
        physics_dt: float,
        inverter: InverterParams | None = None,
        loop: CurrentLoopParams | None = None,
    ) -> None:
        for k, d in enumerate(drives):
            check_instance(f"drives[{k}]", d, JointDrive)
        self.physics_dt = check_real("physics_dt", physics_dt, 0.0, low_open=True, unit="s")
        self.inverter = check_instance("inverter", inverter or InverterParams(), InverterParams)
        self.loop = check_instance("loop", loop or CurrentLoopParams(), CurrentLoopParams)
        self.drives = drives
        m = [d.motor for d in drives]
        self.resistance = np.array([x.stator_resistance_ohm for x in m])
        self.inductance = np.array([x.inductance_h for x in m])
        self.flux_linkage = np.array([x.flux_linkage_wb for x in m])
        self.peak_current = np.array([x.peak_current_a for x in m])
        bandwidth_hz = [self.loop.bandwidth_hz or x.current_loop_bandwidth_hz for x in m]
        self.bandwidth = TWO_PI * np.array(bandwidth_hz, dtype=float)
        self.voltage_limit = self.inverter.voltage_limit_v
        back_calculation = self.loop.anti_windup == "back_calculation"
        self.constants = tuple(
            LoopConstants(
                resistance=float(self.resistance[j]),
                inductance=float(self.inductance[j]),
                flux_control=float(self.flux_linkage[j]),
                bandwidth=float(self.bandwidth[j]),
                voltage_limit=self.voltage_limit,
                decoupling=self.loop.decoupling,
                anti_windup=back_calculation,
            )
            for j in range(len(drives))
        )
        # the vectorised path through the limit needs the deviation law above
        self.fast_saturation = self.loop.decoupling and back_calculation
        dt = self.physics_dt
        self._rate = self.resistance / self.inductance
        self._kp = self.bandwidth * self.inductance
        self._gain = self.resistance - self._kp  # u* = K_p r + (R - K_p) i + w + ...
        self._a = np.exp(-self._rate * dt)
        self._p = np.exp(-self.bandwidth * dt)
        gap = self.bandwidth - self._rate
        near = np.abs(gap * dt) < 1e-9  # w_c = R/L: the limit (a - p) / gap -> dt p
        safe_gap = np.where(near, 1.0, gap)
        self._c = np.where(near, dt * self._p, (self._a - self._p) / safe_gap) / self.inductance
        self._bound = (self.voltage_limit * (1.0 + _LIMIT_SLACK)) ** 2
        self.reset()

    def reset(self) -> None:
        """Currents and integrators to zero (a drive at rest, enabled)."""
        joints = len(self.drives)
        self.current = np.zeros(joints, dtype=complex)  # i_d + j i_q [A]
        self.integrator = np.zeros(joints, dtype=complex)  # z_d + j z_q [V]

    def _inputs(self, i_q_reference_a, omega_e_rad_s, flux_scale) -> tuple[np.ndarray, ...]:
        ref = np.asarray(i_q_reference_a, dtype=float)
        omega = np.asarray(omega_e_rad_s, dtype=float)
        if ref.shape != omega.shape or ref.ndim != 2 or ref.shape[0] != len(self.drives):
            raise ValueError(
                f"i_q_reference_a and omega_e_rad_s must both have shape (joints={len(self.drives)},"
                f" steps), got {ref.shape} and {omega.shape}"
            )
        scale = np.ones(len(self.drives)) if flux_scale is None else np.asarray(flux_scale, float)
        return _limited(ref, self.peak_current), omega, self.flux_linkage * scale.reshape(-1)

    def run(
        self,
        i_q_reference_a: np.ndarray,
        omega_e_rad_s: np.ndarray,
        flux_scale: np.ndarray | None = None,
    ) -> ElectricalOutput:
        """One period: references and electrical speeds (joints, steps), held over each step.

        ``flux_scale`` (joints,) scales the plant's Psi_f (demagnetisation); the controller's
        feed-forward keeps the nominal Psi_f.
        """
        ref, omega, flux_plant = self._inputs(i_q_reference_a, omega_e_rad_s, flux_scale)
        joints, steps = ref.shape
        if not self.loop.decoupling:
            out = tuple(np.empty((joints, steps)) for _ in range(4))
            out += (np.zeros((joints, steps), dtype=bool),)
            for j in range(joints):
                self._finish_joint(j, 0, ref, omega, flux_plant, out)
            return ElectricalOutput(*out[:4], ref, out[4])
        free = self._free(slice(None), 0, ref, omega, flux_plant)
        flagged = free.flagged
        i_q = free.i_q[:, 1:].copy()
        i_d = np.zeros((joints, steps)) if free.i_d is None else free.i_d[:, 1:].copy()
        out = (i_d, i_q, free.u_d_end, free.u_q_end, np.zeros((joints, steps), dtype=bool))
        if not flagged.any():  # the common case: the free solution holds throughout
            self.current[:], self.integrator[:] = free.end_current, free.end_integrator
            return ElectricalOutput(*out[:4], ref, out[4])
        at_rest = (self.current.real == 0.0) & (self.integrator.real == 0.0)  # before the period
        done = ~flagged
        self.current[done], self.integrator[done] = (
            free.end_current[done],
            free.end_integrator[done],
        )
        fast = flagged & at_rest if self.fast_saturation else np.zeros_like(flagged)
        rows = np.flatnonzero(fast)
        slow = set(np.flatnonzero(flagged & ~fast))
        if rows.size:
            slow.update(sweep(self, rows, free, ref, omega, flux_plant, out))
        for j in sorted(slow):
            k = int(np.argmax(free.over[j]))
            self._set_state(j, free, j, k)
            self._finish_joint(j, k, ref, omega, flux_plant, out)
        return ElectricalOutput(*out[:4], ref, out[4])

    def run_reference(
        self,
        i_q_reference_a: np.ndarray,
        omega_e_rad_s: np.ndarray,
        flux_scale: np.ndarray | None = None,
        step_rate: float = REFERENCE_STEP_RATE,
    ) -> ElectricalOutput:
        """:meth:`run` by the reference integrator alone, every step (slow: tests, benchmarks).

        ``step_rate`` bounds RK4's micro-step times the loop's fastest rate; the default's
        result lies within ~3e-5 A of the exact solution (the fast path's, within 1e-6 A).
        """
        check_real("step_rate", step_rate, 0.0, low_open=True)
        ref, omega, flux_plant = self._inputs(i_q_reference_a, omega_e_rad_s, flux_scale)
        joints, steps = ref.shape
        out = tuple(np.empty((joints, steps)) for _ in range(4))
        out += (np.zeros((joints, steps), dtype=bool),)
        for j in range(joints):
            state = self._state_list(j)
            integrate_sequential(
                self.constants[j], state, ref[j], omega[j], float(flux_plant[j]),
                self.physics_dt, 0, tuple(o[j] for o in out), False, step_rate,
            )  # fmt: skip
            self._store_state(j, state)
        return ElectricalOutput(*out[:4], ref, out[4])

    def _state_list(self, j: int) -> list[float]:
        i, z = self.current[j], self.integrator[j]
        return [i.real, i.imag, z.real, z.imag]

    def _store_state(self, j: int, state: list[float]) -> None:
        self.current[j] = complex(state[0], state[1])
        self.integrator[j] = complex(state[2], state[3])

    def _set_state(self, joint: int, free: _Free, row: int, k: int) -> None:
        current, deviation = free.state(row, k)
        self.current[joint] = current
        self.integrator[joint] = deviation + self.resistance[joint] * current

    def _finish_joint(
        self, j: int, k: int, ref: np.ndarray, omega: np.ndarray, flux_plant: np.ndarray, out
    ) -> None:
        """Steps ``k`` onwards of joint ``j`` from the state at step ``k``: the reference
        integrator where the limit binds, the free solution again once it lets go."""
        c = self.constants[j]
        steps = ref.shape[1]
        rows = tuple(o[j] for o in out)
        while k < steps:
            state = self._state_list(j)
            k = integrate_sequential(
                c, state, ref[j], omega[j], float(flux_plant[j]), self.physics_dt, k, rows,
                c.decoupling,
            )  # fmt: skip
            self._store_state(j, state)
            if k < steps:
                free = self._free(np.array([j]), k, ref, omega, flux_plant)
                m = int(np.argmax(free.over[0])) if free.over[0].any() else steps - k
                span = slice(k, k + m)
                for target, y in zip(out[:2], (free.i_d, free.i_q), strict=True):
                    target[j, span] = 0.0 if y is None else y[0, 1 : m + 1]
                out[2][j, span] = free.u_d_end[0, :m]
                out[3][j, span] = free.u_q_end[0, :m]
                self._set_state(j, free, 0, m)
                k += m

    def _free(
        self, rows, k0: int, ref: np.ndarray, omega: np.ndarray, flux_plant: np.ndarray
    ) -> _Free:
        """The unsaturated solution of joints ``rows`` (an index array or a slice) from step
        ``k0``, starting from their state, and where its command leaves the circle.

        x (the back-EMF mismatch) lies on the q axis alone. An axis whose state and drive are
        zero stays zero (returned as None).
        """
        r, w = ref[rows, k0:], omega[rows, k0:]
        joints, n = r.shape
        arrays = tuple(np.empty((joints, n + 1)) for _ in range(4))
        voltages = tuple(np.empty((joints, n)) for _ in range(4))
        over = np.empty((joints, n), dtype=np.bool_)
        flagged = np.empty(joints, dtype=np.bool_)
        ends = np.empty((2, joints), dtype=complex)
        axes = np.zeros(2, dtype=np.bool_)  # the q deviation, the d axis: somewhere non-zero
        _free_response(
            self._p[rows], self._a[rows], self._c[rows], self._gain[rows], self._kp[rows],
            self.inductance[rows], self.flux_linkage[rows], self.resistance[rows],
            flux_plant[rows], self.current[rows], self.integrator[rows],
            r, w, self._bound, *arrays, *voltages, over, flagged, ends, axes,
        )  # fmt: skip
        i_q, w_q, i_d, w_d = arrays
        q_deviation, d_axis = axes
        return _Free(
            i_q,
            w_q if q_deviation else None,
            i_d if d_axis else None,
            w_d if d_axis else None,
            *voltages,
            over,
            flagged,
            ends[0],
            ends[1],
        )


@compiled
def _limited(reference, peak):
    """The q reference (joints, steps) limited to each joint's peak current (joints,)."""
    out = np.empty_like(reference)
    for j in range(reference.shape[0]):
        for k in range(reference.shape[1]):
            out[j, k] = clip(reference[j, k], -peak[j], peak[j])
    return out


@compiled
def _free_response(
    p, a, c, gain, kp, inductance, flux_control, resistance, flux_plant, current, integrator,
    r, w, bound, i_q, w_q, i_d, w_d, u_d_start, u_q_start, u_d_end, u_q_end, over, flagged,
    ends, axes,
):  # fmt: skip
    """The free solution's recurrences per joint (see the module docstring), into the output
    arrays: currents and deviations (joints, steps + 1), voltages and flags (joints, steps),
    whether a row is flagged anywhere, the end's current and integrator (``ends``, complex
    (2, joints)), and whether the q deviation and the d axis are non-zero anywhere."""
    joints, n = r.shape
    for j in range(joints):
        pj, aj, cj, gj, lj = p[j], a[j], c[j], gain[j], inductance[j]
        mismatch = flux_plant[j] - flux_control[j]
        id_, iq = current[j].real, current[j].imag
        wd = integrator[j].real - resistance[j] * id_
        wq = integrator[j].imag - resistance[j] * iq
        axes[0] |= mismatch != 0.0 or wq != 0.0
        axes[1] |= wd != 0.0 or id_ != 0.0
        i_q[j, 0], w_q[j, 0], i_d[j, 0], w_d[j, 0] = iq, wq, id_, wd
        any_over = False
        for k in range(n):
            x = w[j, k] * mismatch
            base = kp[j] * r[j, k] + w[j, k] * flux_control[j]
            speed_l = w[j, k] * lj
            ud0 = gj * id_ + wd - speed_l * iq
            uq0 = gj * iq + base + wq + speed_l * id_
            iq, wq = pj * iq + (1.0 - pj) * r[j, k] + cj * (wq - x), aj * wq + (1.0 - aj) * x
            id_, wd = pj * id_ + cj * wd, aj * wd
            ud1 = gj * id_ + wd - speed_l * iq
            uq1 = gj * iq + base + wq + speed_l * id_
            i_q[j, k + 1], w_q[j, k + 1], i_d[j, k + 1], w_d[j, k + 1] = iq, wq, id_, wd
            u_d_start[j, k], u_q_start[j, k], u_d_end[j, k], u_q_end[j, k] = ud0, uq0, ud1, uq1
            flag = ud0 * ud0 + uq0 * uq0 > bound or ud1 * ud1 + uq1 * uq1 > bound
            over[j, k] = flag
            any_over |= flag
        flagged[j] = any_over
        ends[0, j] = complex(id_, iq)
        ends[1, j] = complex(wd + resistance[j] * id_, wq + resistance[j] * iq)
