"""Newton sweeps over a period: the flagged sub-steps of an ElectricalBank through the limit.

The joints' solution is the free (unsaturated) one of :mod:`scara_gym.motor.electrical` plus a
deviation that each flagged step injects and the steps after carry on (as p per free step):
each flagged step's end, from :func:`~scara_gym.motor.saturated_steps.solve_sub_steps`, is
linearised in its start and one scan carries the deviation on. Sweeps repeat, over the steps
that moved, until the starts settle and no new step leaves the circle; saturated stretches
start from a guess (the saturated flow, then the moving envelope), so one or two sweeps do.
The doubling scans that carry a deviation on (:func:`scan`, :func:`varying_scan`; the free
solution's scans too) live here. Apart from the bank (the drives' constants, state and free
solution) because the iteration is an idea of its own; it reads the bank and writes its state.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.signal import lfilter

from scara_gym.motor.saturated_steps import SubSteps, saturated_flow, solve_sub_steps

if TYPE_CHECKING:
    from scara_gym.motor.electrical import ElectricalBank, _Free

# a term scaled by less than this is below double precision against the sum it joins
_SCAN_NEGLIGIBLE = 1e-17
_UNIT = (1.0,)  # lfilter's numerator: the recursion adds each input as it is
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


def sweep(
    bank: ElectricalBank,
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
    every = rows.size == len(bank.drives)  # then rows are all joints in order: no copies

    def mine(y: np.ndarray) -> np.ndarray:
        return y if every else y[rows]

    iq = mine(free.i_q)
    joints, n = iq.shape[0], iq.shape[1] - 1
    steps = _StepInputs(bank, rows, mine(ref), mine(omega), flux_plant, free.w_q, mine)
    p, gain, speed_l = bank._p[rows, None], bank._gain[rows, None], steps.speed_l
    voltages = tuple(mine(v) for v in (free.u_d_start, free.u_q_start, free.u_d_end, free.u_q_end))
    flags = free.over[rows]
    delta = np.zeros_like(iq)  # the solution less the free one, at the steps' starts
    chained = flags[:, 1:] & flags[:, :-1]
    varying = bool(chained.any())  # else p may stand for the slopes in the first sweep
    if varying:
        _guess(bank, steps, flags, chained, iq, delta, voltages[1])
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
            result = solve_sub_steps(table, bank.physics_dt, bank.voltage_limit)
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
            moved = np.max(np.abs(new[:, :-1] - delta[:, span]), where=flags[:, span], initial=0.0)
            delta[:, window.start + 1 : window.stop + 1] = new[:, 1:]
            leaves = _leaves(bank, span, delta, voltages, speed_l, gain) & ~flags[:, span]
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
        rest = np.sqrt(np.maximum(bank.voltage_limit**2 - (sl[jb, kb] * i_b) ** 2, 0.0))
        out[3][targets[jb], kb] = kept(sign)[jb, kb] * rest
    out[4][targets] = kept(saturated) & kept(flags)
    for k, j in enumerate(targets):
        current = complex(0.0, out[1][j, -1])
        deviation = 0.0 if steps.w_q is None else steps.w_q[k if live is None else live[k], -1]
        bank.current[j] = current
        bank.integrator[j] = 1j * deviation + bank.resistance[j] * current
    return list(rows[~alive])


def _leaves(bank: ElectricalBank, span, delta, voltages, speed_l, gain) -> np.ndarray:
    """Where the steps ``span`` of the solution leave the circle at their start or end."""
    before, after = delta[:, span], delta[:, span.start + 1 : span.stop + 1]
    ud_start, uq_start, ud_end, uq_end = (v[:, span] for v in voltages)
    sl = speed_l[:, span]
    ud, uq = ud_start - sl * before, uq_start + gain * before
    leaves = ud * ud + uq * uq > bank._bound
    ud, uq = ud_end - sl * after, uq_end + gain * after
    leaves |= ud * ud + uq * uq > bank._bound
    return leaves


def _guess(bank: ElectricalBank, steps: _StepInputs, flags, chained, iq, delta, uq_start) -> None:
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
    r_s = bank.resistance[steps.rows, None]
    b2 = steps.speed_l * steps.speed_l
    emf = steps.omega * steps.flux[steps.rows, None]
    z2 = r_s * r_s + b2
    disc = z2 * bank.voltage_limit**2 - b2 * emf * emf
    root = np.sqrt(np.maximum(disc, 0.0))
    den = side * b2 * emf + r_s * root
    has = (disc > 0.0) & (den > 0.0)
    at = (side * root - r_s * emf) / z2
    decay = np.exp(-z2 * root * bank.physics_dt / (bank.inductance[steps.rows, None]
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
            r_s=bank.resistance[joint], ind=bank.inductance[joint], kp=zeros, wc=zeros,
            rate=zeros,
        )  # fmt: skip
        flow = saturated_flow(table, side[jj, kk], (kk - k0) * bank.physics_dt,
                              bank.voltage_limit)  # fmt: skip
        known = np.isfinite(flow)
        guess[jj[known], kk[known] - 1] = flow[known]
        coef[jj[known], kk[known] - 1] = 0.0
    starts = np.empty((joints, n))
    starts[:, 0] = iq[:, 0]
    starts[:, 1:] = guess
    varying_scan(coef, starts)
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
        varying_scan(np.where(flags[:, span], slope[:, span], p), new)
    else:
        scan(p, new)
    return new


def scan(coef: np.ndarray, y: np.ndarray) -> None:
    """In place, y[:, k] = coef * y[:, k - 1] + y[:, k] for k >= 1, rows at once.

    ``coef`` (rows, 1) in [0, 1). A first-order recursive filter (``scipy.signal.lfilter``,
    compiled) over the rows that share a coefficient, with y[:, 0] as its initial state.
    """
    values = coef[:, 0]
    first = values[0]
    groups = [slice(None)] if np.all(values == first) else [values == c for c in np.unique(values)]
    for rows in groups:
        c = float(values[rows][0]) if isinstance(rows, np.ndarray) else float(first)
        y[rows, 1:] = lfilter(_UNIT, (1.0, -c), y[rows, 1:], axis=1, zi=c * y[rows, :1])[0]


def varying_scan(coef: np.ndarray, y: np.ndarray) -> None:
    """In place, y[:, k + 1] = coef[:, k] * y[:, k] + y[:, k + 1], ``coef`` (rows, steps) >= 0
    and ``y`` (rows, steps + 1): the doubling scan of :func:`scan` with products of spans."""
    gain = coef
    span, n = 1, y.shape[1]
    while span < n and gain.max() > _SCAN_NEGLIGIBLE:
        y[:, span:] += gain * y[:, :-span]
        gain = gain[:, span:] * gain[:, :-span]
        span *= 2
