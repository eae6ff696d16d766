"""The electrical machine and drive of each joint: dq voltage equations, current loops, inverter.

Per motor (L_d = L_q = L), with the plant's Psi_f (demagnetisation scales it):

    u_d = R i_d + L di_d/dt - w_e L i_q,    u_q = R i_q + L di_q/dt + w_e (L i_d + Psi_f),

driven by the PI current loops of :mod:`scara_gym.motor.current_loop` (i_d reference 0, i_q
reference the torque demand limited to the peak current) through the inverter's voltage limit
(:mod:`scara_gym.motor.inverter`). References and w_e are held over each physics sub-step.

Where the limit does not bind, the loop has an exact solution: in complex form (i = i_d + j i_q)
with w = z - R i (integrator minus resistive drop) and x = j w_e (Psi_plant - Psi_control),

    w' = x + a (w - x),  i' = p i + (1 - p) r + c (w - x),
    a = exp(-R/L dt),  p = exp(-w_c dt),  c = (a - p) / (L (w_c - R/L)),

two first-order recursions over a whole period, all joints at once (:func:`first_order_scan`).
Steps where the voltage command leaves the circle (checked at each step's start and end) and
the steps after, until the limit lets go, run through the sequential integrator. Without decoupling the whole
period runs sequentially.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scara_gym._validation import check_instance, check_real
from scara_gym.motor.current_loop import (
    CurrentLoopParams,
    LoopConstants,
    integrate_sequential,
)
from scara_gym.motor.inverter import InverterParams
from scara_gym.motor.pmsm import TWO_PI, JointDrive
from scara_gym.motor.transforms import dq_to_abc

# relative slack on the voltage circle, so rounding at the limit does not count as saturation
_LIMIT_SLACK = 1e-12
# a term scaled by less than this is below double precision against the sum it joins
_SCAN_NEGLIGIBLE = 1e-17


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
        self.constants = tuple(
            LoopConstants(
                resistance=float(self.resistance[j]),
                inductance=float(self.inductance[j]),
                flux_control=float(self.flux_linkage[j]),
                bandwidth=float(self.bandwidth[j]),
                voltage_limit=self.voltage_limit,
                decoupling=self.loop.decoupling,
                anti_windup=self.loop.anti_windup == "back_calculation",
            )
            for j in range(len(drives))
        )
        dt = self.physics_dt
        alpha = self.resistance / self.inductance
        self._a = np.exp(-alpha * dt)
        self._p = np.exp(-self.bandwidth * dt)
        gap = self.bandwidth - alpha
        near = np.abs(gap * dt) < 1e-9  # w_c = R/L: the limit (a - p) / gap -> dt p
        safe_gap = np.where(near, 1.0, gap)
        self._c = np.where(near, dt * self._p, (self._a - self._p) / safe_gap) / self.inductance
        self.reset()

    def reset(self) -> None:
        """Currents and integrators to zero (a drive at rest, enabled)."""
        joints = len(self.drives)
        self.current = np.zeros(joints, dtype=complex)  # i_d + j i_q [A]
        self.integrator = np.zeros(joints, dtype=complex)  # z_d + j z_q [V]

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
        ref = np.clip(
            np.asarray(i_q_reference_a, dtype=float),
            -self.peak_current[:, None],
            self.peak_current[:, None],
        )
        omega = np.asarray(omega_e_rad_s, dtype=float)
        if ref.shape != omega.shape or ref.ndim != 2 or ref.shape[0] != len(self.drives):
            raise ValueError(
                f"i_q_reference_a and omega_e_rad_s must both have shape (joints={len(self.drives)},"
                f" steps), got {ref.shape} and {omega.shape}"
            )
        scale = np.ones(len(self.drives)) if flux_scale is None else np.asarray(flux_scale, float)
        flux_plant = self.flux_linkage * scale.reshape(-1)
        joints, steps = ref.shape
        i_d, i_q, u_d, u_q = (np.empty((joints, steps)) for _ in range(4))
        saturated = np.zeros((joints, steps), dtype=bool)
        out = (i_d, i_q, u_d, u_q, saturated)
        stops = np.zeros(joints, dtype=int)
        if self.loop.decoupling:
            stops = self._closed_form(np.arange(joints), 0, ref, omega, flux_plant, out)
        for j in np.flatnonzero(stops < steps):
            self._finish_joint(j, int(stops[j]), ref, omega, flux_plant, out)
        return ElectricalOutput(i_d, i_q, u_d, u_q, ref, saturated)

    def _finish_joint(
        self, j: int, k: int, ref: np.ndarray, omega: np.ndarray, flux_plant: np.ndarray, out
    ) -> None:
        """Steps ``k`` onwards of joint ``j``: sequential where the limit binds, closed form
        again once it lets go."""
        c = self.constants[j]
        steps = ref.shape[1]
        rows = tuple(o[j] for o in out)
        while k < steps:
            i, z = self.current[j], self.integrator[j]
            state = [i.real, i.imag, z.real, z.imag]
            k = integrate_sequential(
                c,
                state,
                ref[j],
                omega[j],
                float(flux_plant[j]),
                self.physics_dt,
                k,
                rows,
                c.decoupling,
            )
            self.current[j] = complex(state[0], state[1])
            self.integrator[j] = complex(state[2], state[3])
            if k < steps:
                k = int(self._closed_form(np.array([j]), k, ref, omega, flux_plant, out)[0])

    def _closed_form(
        self,
        rows: np.ndarray,
        k0: int,
        ref: np.ndarray,
        omega: np.ndarray,
        flux_plant: np.ndarray,
        out: tuple,
    ) -> np.ndarray:
        """Steps from ``k0`` of the joints ``rows`` by the exact unsaturated solution, each up to
        its first step where the voltage command leaves the circle; returns those steps
        (``steps`` where none), with the state advanced to them.

        Real arithmetic per axis; x (the back-EMF mismatch) lies on the q axis alone. An axis
        whose state and drive are zero stays zero and is not computed.
        """
        col = (rows, slice(k0, None))
        r_s, ind = self.resistance[rows, None], self.inductance[rows, None]
        psi_c = self.flux_linkage[rows, None]
        kp = self.bandwidth[rows, None] * ind
        a, p, c = self._a[rows, None], self._p[rows, None], self._c[rows, None]
        i0 = self.current[rows]
        w0 = self.integrator[rows] - self.resistance[rows] * i0
        r = ref[col]
        w_e = omega[col]
        mismatch = flux_plant[rows] - self.flux_linkage[rows]

        def before(y0: np.ndarray, after: np.ndarray) -> np.ndarray:
            """The values at each step's start, from the initial one and those at the ends."""
            return np.concatenate((y0[:, None], after[:, :-1]), axis=1)

        n = r.shape[1]
        q_moving = np.any(mismatch != 0.0) or np.any(w0.imag != 0.0)
        d_moving = np.any(w0.real != 0.0) or np.any(i0.real != 0.0)
        drive = (1.0 - p) * r
        if q_moving:
            x = w_e * mismatch[:, None]
            wq_next = first_order_scan(a, (1.0 - a) * x, w0.imag)
            wq = before(w0.imag, wq_next)
            drive += c * (wq - x)
        iq_next = first_order_scan(p, drive, i0.imag)
        i_q = before(i0.imag, iq_next)
        # u_d = (R - K_p) i_d + w_d - w_e L i_q;  u_q = K_p r + (R - K_p) i_q + w_q + w_e (L i_d + Psi)
        gain = r_s - kp
        base = kp * r + w_e * psi_c
        uq_end = gain * iq_next
        uq_start = before(gain[:, 0] * i0.imag, uq_end) + base
        uq_end += base
        speed_l = w_e * ind
        ud_end = -speed_l * iq_next
        ud_start = -speed_l * i_q
        if q_moving:
            uq_end += wq_next
            uq_start += wq
        if d_moving:
            wd = w0.real[:, None] * a ** np.arange(n)
            wd_next = wd * a
            id_next = first_order_scan(p, c * wd, i0.real)
            i_d = before(i0.real, id_next)
            ud_end += gain * id_next + wd_next
            ud_start += gain * i_d + wd
            uq_end += speed_l * id_next
            uq_start += speed_l * i_d
        else:
            wd_next = wd = id_next = i_d = np.zeros_like(r)
        if not q_moving:
            wq_next = wq = np.zeros_like(r)
        bound = (self.voltage_limit * (1.0 + _LIMIT_SLACK)) ** 2
        over = (ud_start**2 + uq_start**2 > bound) | (ud_end**2 + uq_end**2 > bound)
        n = r.shape[1]
        stop = np.where(over.any(axis=1), np.argmax(over, axis=1), n)
        for row, joint in enumerate(rows):
            m = stop[row]
            span = slice(k0, k0 + m)
            for target, values in zip(out[:4], (id_next, iq_next, ud_end, uq_end), strict=False):
                target[joint, span] = values[row, :m]
            # the state at the stop: the start of the first saturated step, or the period's end
            if m == n:
                current = complex(id_next[row, -1], iq_next[row, -1])
                deviation = complex(wd_next[row, -1], wq_next[row, -1])
            else:
                current = complex(i_d[row, m], i_q[row, m])
                deviation = complex(wd[row, m], wq[row, m])
            self.current[joint] = current
            self.integrator[joint] = deviation + self.resistance[joint] * current
        return k0 + stop


def first_order_scan(coef: np.ndarray, drive: np.ndarray, y0: np.ndarray) -> np.ndarray:
    """y[:, k] = coef * y[:, k - 1] + drive[:, k] with y[:, -1] = y0, rows at once.

    ``coef`` (rows, 1) in [0, 1). A doubling scan: after the pass of span s each y sums the
    last 2 s terms; it stops once coef**s is below double precision, so a fast loop (small
    coef) takes a few passes.
    """
    y = np.array(drive, dtype=float)
    y[:, 0] += coef[:, 0] * y0
    gain = np.array(coef, dtype=float)
    span, n = 1, y.shape[1]
    while span < n and gain.max() > _SCAN_NEGLIGIBLE:
        y[:, span:] += gain * y[:, :-span]
        gain = gain * gain
        span *= 2
    return y
