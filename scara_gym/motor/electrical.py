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

so a period is first a few vectorised first-order scans (the "free" solution, all joints at
once), checked against the circle at each step's start and end. The flagged steps then go
through the limit together (:func:`~scara_gym.motor.current_loop.solve_sub_steps`), and the
solution is the free one plus a deviation that each flagged step injects and the steps after
carry on (as p per free step): a Newton sweep over the period, each flagged step's end
linearised in its start, one more scan. Sweeps repeat, over the steps that moved, until the
starts settle and no new step leaves the circle; saturated stretches start from a guess (the
saturated flow, then the moving envelope), so one or two sweeps do. Where that path does not
hold (no decoupling, no anti-windup, the d axis not at rest) the joint goes through the
reference integrator, :func:`~scara_gym.motor.current_loop.integrate_sequential`, where the
limit binds; :meth:`ElectricalBank.run_reference` takes a whole period through it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scara_gym._validation import check_instance, check_real
from scara_gym.motor.current_loop import (
    REFERENCE_STEP_RATE,
    CurrentLoopParams,
    LoopConstants,
    SubSteps,
    integrate_sequential,
    saturated_flow,
    solve_sub_steps,
)
from scara_gym.motor.inverter import InverterParams
from scara_gym.motor.pmsm import TWO_PI, JointDrive
from scara_gym.motor.transforms import dq_to_abc

# relative slack on the voltage circle, so rounding at the limit does not count as saturation
_LIMIT_SLACK = 1e-12
# a term scaled by less than this is below double precision against the sum it joins
_SCAN_NEGLIGIBLE = 1e-17
# the Newton sweep: done when the next move of the flagged steps' starts, predicted from the
# last, is below this (a tenth of the fast path's 1e-6 A) [A]; at most this many sweeps (1-3
# are typical); a sweep left moving by more than the last bound after them sends its joint
# through the reference integrator
_SWEEP_CONVERGED_A = 1e-7
# |d2 end / d start2| / |d end / d start| of a sub-step's map is about 1 / |i - i*| away from
# the stable zero, ~kappa / rate < 0.5 / A near it: the prediction's C before two moves tell
# it, the least it takes after, and its margin [1/A]
_NEWTON_CURVATURE = 1.0
_NEWTON_CURVATURE_MIN = 0.01
_NEWTON_SAFETY = 10.0
_MAX_SWEEPS = 12
_SWEEP_ACCEPTED_A = 1e-7
# a flagged step whose start moved less than this keeps its solution, moved to first order: its
# end is then off by ~|d2 end / d start2| / 2 * move^2, d2/d2 below ~1 / A, so <~1e-10 A [A]
_RESOLVE_A = 1e-5
# a sweep after the first updates the steps from its first re-solved one to this many past
# its last (a move decays by the slope, <~0.3, per flagged step and by p < 0.1 per free one;
# the update goes on to the period's end where the move is left at its window's edge)
_SWEEP_TAIL = 32
# the start guess follows the saturated flow for this many steps into a saturated stretch
_GUESS_STEPS = 8
_EDGE_A = 1e-13  # a move left at the window's edge below this counts as died out [A]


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
        return ref, omega, self.flux_linkage * scale.reshape(-1)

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
        at_rest = (self.current.real == 0.0) & (self.integrator.real == 0.0)
        free = self._free(slice(None), 0, ref, omega, flux_plant)
        i_q = free.i_q[:, 1:].copy()
        i_d = np.zeros((joints, steps)) if free.i_d is None else free.i_d[:, 1:].copy()
        out = (i_d, i_q, free.u_d_end, free.u_q_end, np.zeros((joints, steps), dtype=bool))
        flagged = free.over.any(axis=1)
        for j in np.flatnonzero(~flagged):
            self._set_state(j, free, j, steps)
        fast = flagged & at_rest if self.fast_saturation else np.zeros_like(flagged)
        rows = np.flatnonzero(fast)
        slow = set(np.flatnonzero(flagged & ~fast))
        if rows.size:
            slow.update(self._sweep(rows, free, ref, omega, flux_plant, out))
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

        Real arithmetic per axis; x (the back-EMF mismatch) lies on the q axis alone. An axis
        whose state and drive are zero stays zero and is not computed.
        """
        r, w = ref[rows, k0:], omega[rows, k0:]
        joints, n = r.shape
        p, a, c = self._p[rows, None], self._a[rows, None], self._c[rows, None]
        i0 = self.current[rows]
        w0 = self.integrator[rows] - self.resistance[rows] * i0
        mismatch = flux_plant[rows] - self.flux_linkage[rows]
        i_q = np.empty((joints, n + 1))
        i_q[:, 0] = i0.imag
        np.multiply(1.0 - p, r, out=i_q[:, 1:])
        w_q = None
        if mismatch.any() or w0.imag.any():
            x = w * mismatch[:, None]
            w_q = np.empty((joints, n + 1))
            w_q[:, 0] = w0.imag
            np.multiply(1.0 - a, x, out=w_q[:, 1:])
            _scan(a, w_q)
            i_q[:, 1:] += c * (w_q[:, :-1] - x)
        _scan(p, i_q)
        # u_d = (R - K_p) i_d + w_d - w_e L i_q;  u_q = K_p r + (R - K_p) i_q + w_q + w_e (L i_d + Psi)
        gain = self._gain[rows, None]
        base = self._kp[rows, None] * r + w * self.flux_linkage[rows, None]
        gi = gain * i_q
        uq_start, uq_end = gi[:, :-1] + base, gi[:, 1:] + base
        speed_l = w * self.inductance[rows, None]
        ud_start, ud_end = i_q[:, :-1] * -speed_l, i_q[:, 1:] * -speed_l
        if w_q is not None:
            uq_start += w_q[:, :-1]
            uq_end += w_q[:, 1:]
        i_d = w_d = None
        if w0.real.any() or i0.real.any():
            w_d = w0.real[:, None] * a ** np.arange(n + 1)
            i_d = np.empty((joints, n + 1))
            i_d[:, 0] = i0.real
            np.multiply(c, w_d[:, :-1], out=i_d[:, 1:])
            _scan(p, i_d)
            d_term = gain * i_d + w_d
            ud_start += d_term[:, :-1]
            ud_end += d_term[:, 1:]
            uq_start += speed_l * i_d[:, :-1]
            uq_end += speed_l * i_d[:, 1:]
        over = ud_start * ud_start + uq_start * uq_start > self._bound
        over |= ud_end * ud_end + uq_end * uq_end > self._bound
        return _Free(i_q, w_q, i_d, w_d, ud_start, uq_start, ud_end, uq_end, over)

    def _sweep(
        self,
        rows: np.ndarray,
        free: _Free,
        ref: np.ndarray,
        omega: np.ndarray,
        flux_plant: np.ndarray,
        out: tuple,
    ) -> list[int]:
        """Joints ``rows`` (d axis at rest) through the limit by Newton sweeps over the period;
        writes their outputs and state and returns those this path could not take.

        Dense bookkeeping, arrays (rows, steps): each sweep solves the flagged steps whose start
        moved, and the steps' new starts follow from one scan of their ends' linearisation.
        Newton converges quadratically: once the last move predicts the next to be below
        _SWEEP_CONVERGED_A, the starts are taken as they are (no sweep to confirm it).
        """
        every = rows.size == len(self.drives)  # then rows are all joints in order: no copies

        def mine(y: np.ndarray) -> np.ndarray:
            return y if every else y[rows]

        iq = mine(free.i_q)
        joints, n = iq.shape[0], iq.shape[1] - 1
        steps = _StepInputs(self, rows, mine(ref), mine(omega), flux_plant, free.w_q, mine)
        p, gain, speed_l = self._p[rows, None], self._gain[rows, None], steps.speed_l
        voltages = tuple(
            mine(v) for v in (free.u_d_start, free.u_q_start, free.u_d_end, free.u_q_end)
        )
        flags = free.over[rows]
        delta = np.zeros_like(iq)  # the solution less the free one, at the steps' starts
        chained = flags[:, 1:] & flags[:, :-1]
        varying = bool(chained.any())  # else p may stand for the slopes in the first sweep
        if varying:
            self._guess(steps, flags, chained, iq, delta, voltages[1])
        solved_at = np.full(flags.shape, np.nan)  # the start each step was solved from
        end, slope, sign = np.zeros(flags.shape), np.zeros(flags.shape), np.zeros(flags.shape)
        saturated = np.zeros(flags.shape, dtype=bool)
        alive = np.ones(joints, dtype=bool)
        converged, moved = False, np.inf
        low, high = 0, n  # the steps whose starts may have moved since they were solved
        for sweep in range(_MAX_SWEEPS):
            if sweep == 0:  # nothing solved yet: every flagged step
                start = iq[:, :-1] + delta[:, :-1] if varying else iq[:, :-1]
                todo = flags
            else:
                start = iq[:, low:high] + delta[:, low:high]
                moves = ~(np.abs(start - solved_at[:, low:high]) <= _RESOLVE_A)  # NaN: unsolved
                todo = moves & flags[:, low:high]
            first = last = low
            if todo.any():
                dense = sweep == 0 and todo.all()  # every step: no gathers
                jj, kk = (None, None) if dense else np.nonzero(todo)
                at = start if dense else start[jj, kk]
                table = steps.table_all(at) if dense else steps.table(jj, jj * n + kk + low, at)
                result = solve_sub_steps(table, self.physics_dt, self.voltage_limit)
                if not result.ok.all():
                    bad = np.unique((np.flatnonzero(~result.ok) // n) if dense else jj[~result.ok])
                    alive[bad], flags[bad], converged = False, False, False  # the reference way
                    if not alive.any():
                        break
                    continue
                if dense:
                    solved_at[:] = start
                    for target, value in zip((end, slope, sign, saturated), (result.i_end,
                            result.derivative, result.end_sign, result.saturated), strict=True):  # fmt: skip
                        target[:] = value.reshape(joints, n)
                else:
                    idx = jj * n + kk + low
                    np.put(solved_at, idx, at)
                    np.put(end, idx, result.i_end)
                    np.put(slope, idx, result.derivative)
                    np.put(sign, idx, result.end_sign)
                    np.put(saturated, idx, result.saturated)
                # the starts move from the first re-solved step on, the move decaying after
                # the last one: update steps first..last + _SWEEP_TAIL (all, the first sweep)
                first, last = (0, n) if sweep == 0 else (low + kk.min(), low + kk.max() + 1)
            window = slice(first, n if sweep == 0 else min(n, last + _SWEEP_TAIL))
            previous, moved, leaves = moved, 0.0, None
            while window.stop > window.start:
                new = _sweep_update(window, iq, delta, flags, p, end, slope, solved_at,
                                    varying or sweep > 0)  # fmt: skip
                edge = abs(new[:, -1] - delta[:, window.stop]).max()
                if window.stop == n or edge <= _EDGE_A:
                    break
                window = slice(window.start, n)  # the move had not died out: to the end
            if window.stop > window.start:
                span = slice(window.start, window.stop)
                moved = np.max(
                    np.abs(new[:, :-1] - delta[:, span]), where=flags[:, span], initial=0.0
                )
                delta[:, window.start + 1 : window.stop + 1] = new[:, 1:]
                leaves = self._leaves(span, delta, voltages, speed_l, gain) & ~flags[:, span]
                leaves &= alive[:, None]
            if leaves is None or not leaves.any():
                # Newton converges quadratically: the next move ~ C moved^2, C read off the
                # last two moves (at least _NEWTON_CURVATURE_MIN), else _NEWTON_CURVATURE;
                # taken _NEWTON_SAFETY times over
                curvature = _NEWTON_CURVATURE
                if sweep > 0 and previous > 0.0:
                    curvature = max(_NEWTON_CURVATURE_MIN, moved / (previous * previous))
                predicted = _NEWTON_SAFETY * curvature * moved * moved
                converged = moved <= _SWEEP_ACCEPTED_A or predicted <= _SWEEP_CONVERGED_A
                if predicted <= _SWEEP_CONVERGED_A:
                    break
            else:
                converged = False
                flags[:, span] |= leaves
            low, high = window.start, window.stop
        if not converged:
            alive[:] = False
        if not alive.any():
            return list(rows)
        live = None if alive.all() else np.flatnonzero(alive)

        def kept(y: np.ndarray) -> np.ndarray:
            return y if live is None else y[live]

        targets = rows if live is None else rows[live]
        after = kept(delta)[:, 1:]
        sl = kept(speed_l)
        # out holds the free solution (u_d, u_q are free's own arrays): add the deviation
        if every and live is None:
            i_q, u_d, u_q = out[1:4]
            i_q += after
            u_d -= sl * after
            u_q += gain * after
        else:
            out[1][targets] += after
            out[2][targets] -= sl * after
            out[3][targets] += kept(gain) * after
        bound_at_end = kept(sign) != 0.0
        bound_at_end &= kept(flags)
        jb, kb = np.nonzero(bound_at_end)
        if jb.size:
            i_b = out[1][targets[jb], kb]
            rest = np.sqrt(np.maximum(self.voltage_limit**2 - (sl[jb, kb] * i_b) ** 2, 0.0))
            out[3][targets[jb], kb] = kept(sign)[jb, kb] * rest
        out[4][targets] = kept(saturated) & kept(flags)
        for k, j in enumerate(targets):
            current = complex(0.0, out[1][j, -1])
            deviation = 0.0 if steps.w_q is None else steps.w_q[k if live is None else live[k], -1]
            self.current[j] = current
            self.integrator[j] = 1j * deviation + self.resistance[j] * current
        return list(rows[~alive])

    def _leaves(self, span, delta, voltages, speed_l, gain) -> np.ndarray:
        """Where the steps ``span`` of the solution leave the circle at their start or end."""
        before, after = delta[:, span], delta[:, span.start + 1 : span.stop + 1]
        ud_start, uq_start, ud_end, uq_end = (v[:, span] for v in voltages)
        sl = speed_l[:, span]
        ud, uq = ud_start - sl * before, uq_start + gain * before
        leaves = ud * ud + uq * uq > self._bound
        ud, uq = ud_end - sl * after, uq_end + gain * after
        leaves |= ud * ud + uq * uq > self._bound
        return leaves

    def _guess(self, steps: _StepInputs, flags, chained, iq, delta, uq_start) -> None:
        """Starts for the flagged steps that follow flagged steps (a saturated stretch), so the
        sweeps start close: for the stretch's first _GUESS_STEPS steps the saturated flow from
        its first start (at each step's own speed, as if that had held throughout); after
        them the flow linearised at each step's stable zero, i' = i* + e^{rate dt} (i - i*),
        which follows the envelope as the speed changes."""
        joints, n = flags.shape
        cols = np.arange(n)
        first = flags.copy()  # the stretches' first steps, and where each step's began
        first[:, 1:] &= ~flags[:, :-1]
        began = np.maximum.accumulate(np.where(first, cols, -1), axis=1)
        side = np.copysign(1.0, np.take_along_axis(uq_start, np.maximum(began, 0), axis=1))
        r_s = self.resistance[steps.rows, None]
        b2 = steps.speed_l * steps.speed_l
        emf = steps.omega * steps.flux[steps.rows, None]
        z2 = r_s * r_s + b2
        disc = z2 * self.voltage_limit**2 - b2 * emf * emf
        root = np.sqrt(np.maximum(disc, 0.0))
        den = side * b2 * emf + r_s * root
        has = (disc > 0.0) & (den > 0.0)
        at = (side * root - r_s * emf) / z2
        decay = np.exp(-z2 * root * self.physics_dt / (self.inductance[steps.rows, None]
                                                         * np.where(has, den, 1.0)))  # fmt: skip
        # the linear recursion along each stretch, restarted from the free start at its first
        # step and from the saturated flow over its first steps: a scan over the starts
        guess = np.where(chained & has[:, :-1], (1.0 - decay[:, :-1]) * at[:, :-1], iq[:, 1:-1])
        coef = np.where(chained & has[:, :-1], decay[:, :-1], 0.0)
        jj, kk = np.nonzero(flags & (cols - began <= _GUESS_STEPS) & ~first)
        if jj.size:
            k0 = began[jj, kk]
            joint = steps.rows[jj]
            zeros = np.zeros(jj.size)
            table = SubSteps.of(
                i0=iq[jj, k0], ref=zeros, c_inf=zeros, dw=zeros, b2=b2[jj, kk], emf=emf[jj, kk],
                r_s=self.resistance[joint], ind=self.inductance[joint], kp=zeros, wc=zeros,
                rate=zeros,
            )  # fmt: skip
            flow = saturated_flow(table, side[jj, kk], (kk - k0) * self.physics_dt,
                                  self.voltage_limit)  # fmt: skip
            known = np.isfinite(flow)
            guess[jj[known], kk[known] - 1] = flow[known]
            coef[jj[known], kk[known] - 1] = 0.0
        starts = np.empty((joints, n))
        starts[:, 0] = iq[:, 0]
        starts[:, 1:] = guess
        _varying_scan(coef, starts)
        np.copyto(delta[:, :-1], starts - iq[:, :-1], where=np.pad(chained, ((0, 0), (1, 0))))


class _StepInputs:
    """The sweep's joints' per-step inputs, and the table of :class:`SubSteps` at some steps."""

    def __init__(self, bank: ElectricalBank, rows, ref, omega, flux_plant, w_q, mine) -> None:
        self.bank, self.rows, self.ref, self.omega = bank, rows, ref, omega
        self.flux = flux_plant
        self.mismatch = flux_plant - bank.flux_linkage
        self.speed_l = omega * bank.inductance[rows, None]
        self.w_q = None if w_q is None else mine(w_q)
        self.per_joint = np.array(
            [bank.resistance, bank.inductance, bank._kp, bank.bandwidth, bank._rate]
        )

    def table_all(self, start: np.ndarray) -> SubSteps:
        """The sub-steps at every step (rows, steps), from currents ``start``."""
        bank, rows = self.bank, self.rows
        table = np.empty((11,) + start.shape)
        table[0] = start
        table[1] = self.ref
        x = self.omega * self.mismatch[rows, None]
        table[2] = bank._kp[rows, None] * self.ref + self.omega * bank.flux_linkage[rows, None]
        table[2] += x
        table[3] = 0.0 if self.w_q is None else self.w_q[:, :-1] - x
        np.multiply(self.speed_l, self.speed_l, out=table[4])
        np.multiply(self.omega, self.flux[rows, None], out=table[5])
        table[6:] = self.per_joint[:, rows, None]
        return SubSteps(table.reshape(11, -1))

    def table(self, jj: np.ndarray, idx: np.ndarray, start: np.ndarray) -> SubSteps:
        """The sub-steps at rows ``jj`` and flat step indices ``idx``, from currents ``start``."""
        joint = self.rows[jj]
        r, w = self.ref.ravel()[idx], self.omega.ravel()[idx]
        x = w * self.mismatch[joint]
        bank = self.bank
        c_inf = bank._kp[joint] * r + w * bank.flux_linkage[joint] + x
        dw = np.zeros_like(r) if self.w_q is None else self.w_q[:, :-1].ravel()[idx] - x
        sl = self.speed_l.ravel()[idx]
        head = np.array([start, r, c_inf, dw, sl * sl, w * self.flux[joint]])
        return SubSteps(np.concatenate((head, self.per_joint[:, joint])))


def _sweep_update(window, iq, delta, flags, p, end, slope, solved_at, varying) -> np.ndarray:
    """The starts' Newton update over the steps ``window``: delta at columns
    window.start .. window.stop, the first (a boundary, unchanged) included.

    A flagged step's end, linearised in its start (cached ends moved to first order), less
    the free end: end + slope (start - solved_at) - i_free; the scan carries it on at the
    slope (flagged) or p (free steps). ``varying`` False (the first sweep where no flagged
    step follows another: the starts are the free ones): p throughout, no slopes needed.
    """
    span = slice(window.start, window.stop)
    inject = end[:, span] - iq[:, window.start + 1 : window.stop + 1]
    if varying:  # end + slope (start - solved_at) - slope delta, start = i_free + delta
        inject += slope[:, span] * (iq[:, span] - solved_at[:, span])
    new = np.zeros((iq.shape[0], window.stop - window.start + 1))
    new[:, 0] = delta[:, window.start]
    np.copyto(new[:, 1:], inject, where=flags[:, span])
    if varying:
        _varying_scan(np.where(flags[:, span], slope[:, span], p), new)
    else:
        _scan(p, new)
    return new


def _scan(coef: np.ndarray, y: np.ndarray) -> None:
    """In place, y[:, k] = coef * y[:, k - 1] + y[:, k] for k >= 1, rows at once.

    ``coef`` (rows, 1) in [0, 1). A doubling scan: after the pass of span s each y sums the
    last 2 s terms; it stops once coef**s is below double precision, so a fast loop (small
    coef) takes a few passes.
    """
    gain = coef
    span, n = 1, y.shape[1]
    while span < n and gain.max() > _SCAN_NEGLIGIBLE:
        y[:, span:] += gain * y[:, :-span]
        gain = gain * gain
        span *= 2


def _varying_scan(coef: np.ndarray, y: np.ndarray) -> None:
    """In place, y[:, k + 1] = coef[:, k] * y[:, k] + y[:, k + 1], ``coef`` (rows, steps) >= 0
    and ``y`` (rows, steps + 1): the doubling scan of :func:`_scan` with products of spans."""
    gain = coef
    span, n = 1, y.shape[1]
    while span < n and gain.max() > _SCAN_NEGLIGIBLE:
        y[:, span:] += gain * y[:, :-span]
        gain = gain[:, span:] * gain[:, :-span]
        span *= 2
