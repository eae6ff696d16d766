"""The voltage limit's saturated sub-steps, many at once: the fast path through the limit.

For a decoupled, back-calculating current loop (:mod:`scara_gym.motor.current_loop`) whose d
axis is at rest, :func:`solve_sub_steps` integrates the sub-steps :mod:`scara_gym.motor.electrical`
flags, vectorised. Saturated, the q current obeys the autonomous scalar ODE
L di/dt = g(i) = s sqrt(U^2 - (w_e L i)^2) - R i - w_e Psi (s the sign of u_q*); its flow time
between two currents is an integral, taken by Gauss-Legendre quadrature after the poles at g's
zeros (the envelope currents) are taken out in closed form, and inverted by Halley's method.
Where the command comes back inside the circle (a quadratic in i) the step goes on by the exact
unsaturated solution; near the stable zero one Riccati step (g quadratic, fitted at the zero
and the step's midpoint) replaces the quadrature. Deviation from the exact flow: <= 1e-6 A.
A module of its own: a solver in its own right, apart from the loop's law and its reference
integrator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Gauss-Legendre nodes on the flow-time integral: its integrand, less its poles, is analytic
# out to the sqrt's branch points (|w_e L i| = U), which bounds the error far below 1e-9 s
_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(6)
_GAUSS_X = _GAUSS_X[:, None]
# |i - i*| * |w_e L| / U at most this: one Riccati step (its error ~1e-8 A there)
_NEAR_FRACTION = 0.03
# Newton (Halley) steps at most: the flow inverted at a step's end (from the Riccati guess), the exit
# where the command drifts with w_q (from the undrifted exit), the entry time where the limit
# starts to bind inside a step (from the secant guess)
_INVERSION_NEWTON = 6
_EXIT_NEWTON = 4
# the exit's Newton stops once a step moves it less than this: the rest is ~its square [A]
_EXIT_DONE_A = 1e-7
_ENTRY_NEWTON = 4
# the end of a saturated step must still be outside the circle by this relative margin
_END_SLACK = 1e-9
# keeps 0/0 out of the Riccati fit at the zero itself (the fit's term is 0 there)
_TINY = 1e-300
# where an absent zero's pole goes: so far that its terms vanish exactly [A]
_FAR_A = 1e300
# |g| below this counts as g's zero (its rounding is ~1e-13 V) [V]
_AT_ZERO_V = 1e-9
# Halley on the flow time stops once no step moves the current by more than this: the error
# left is ~ the step cubed over (1 A)^2 [A]; a start guess needs less
_HALLEY_DONE_A = 1e-5
_GUESS_DONE_A = 1e-3


class SubSteps:
    """Sub-steps to integrate, each held at its own reference and speed: the rows of ``table``
    (11, m), named as in :attr:`ROWS` (a sub-batch is one fancy index).

    i0 the q current at the start [A], ref the reference r [A], then c_inf and dw [V]: the
    q-axis command is u_q* = c_inf + dw e^{-R/L t} + (R - K_p) i at time t into the step, with
    c_inf = K_p r + w_e Psi_control + x and dw = w_q - x at the start (w_q = z_q - R i_q relaxes
    to x = w_e (Psi_plant - Psi_control) at rate R/L); b2 = (w_e L)^2 [ohm^2], emf = w_e Psi_plant
    [V]; the joint's R [ohm], L [H], K_p [ohm], w_c [rad/s] and R/L [1/s].
    """

    ROWS = ("i0", "ref", "c_inf", "dw", "b2", "emf", "r_s", "ind", "kp", "wc", "rate")

    def __init__(self, table: np.ndarray) -> None:
        self.table = table
        (self.i0, self.ref, self.c_inf, self.dw, self.b2, self.emf) = table[:6]
        (self.r_s, self.ind, self.kp, self.wc, self.rate) = table[6:]
        self.gain = self.r_s - self.kp  # u_q* = ... + (R - K_p) i

    @classmethod
    def of(cls, **rows: np.ndarray) -> SubSteps:
        """From the rows by name."""
        return cls(np.array([rows[name] for name in cls.ROWS], dtype=float))

    def take(self, idx: np.ndarray | None) -> SubSteps:
        return self if idx is None else SubSteps(self.table[:, idx])


@dataclass
class SubStepResult:
    """What :func:`solve_sub_steps` found, arrays (m,)."""

    i_end: np.ndarray  # q current at the end [A]
    derivative: np.ndarray  # d i_end / d i0 (for the period's Newton sweep)
    saturated: np.ndarray  # bool: the limit bound during the step
    end_sign: np.ndarray  # sign of u_q at the end where the limit still binds there, else 0
    ok: np.ndarray  # bool: False where this path does not hold (the caller integrates those)


def _part(mask: np.ndarray) -> np.ndarray | None:
    """Where ``mask`` holds: None if everywhere (no gather), else the indices."""
    return None if mask.all() else np.flatnonzero(mask)


def _pick(x, idx: np.ndarray | None):
    return x if idx is None or np.ndim(x) == 0 else x[idx]


def _unsat_flow(b: SubSteps, i, t0, tau) -> np.ndarray:
    """q current ``tau`` after time ``t0`` into the step, unsaturated from current ``i``."""
    ew = np.exp(-b.wc * tau)
    flow = b.ref + (i - b.ref) * ew
    if b.dw.any():
        dw = b.dw * np.exp(-b.rate * t0)
        flow += (np.exp(-b.rate * tau) - ew) / (b.ind * (b.wc - b.rate)) * dw
    return flow


def _command(b: SubSteps, i, t) -> np.ndarray:
    """u_q* [V] at current ``i`` and time ``t`` into the step."""
    drift = b.dw * np.exp(-b.rate * t) if b.dw.any() else 0.0
    return b.c_inf + drift + b.gain * i


def _net_voltage(b: SubSteps, s, i, u2: float) -> np.ndarray:
    """g(i) = L di/dt in saturation on the side ``s`` [V]."""
    return s * np.sqrt(np.maximum(u2 - b.b2 * i * i, 0.0)) - b.r_s * i - b.emf


def _still_saturated(b: SubSteps, s, i, t, u2) -> np.ndarray:
    u = _command(b, i, t)
    return (u * u + b.b2 * i * i > u2 * (1.0 - _END_SLACK)) & (u * s > 0.0)


def solve_sub_steps(b: SubSteps, dt: float, limit: float) -> SubStepResult:
    """Integrate each sub-step of ``b`` over ``dt`` through the voltage limit ``limit`` [V].

    Per step: unsaturated at the start and the end, the exact solution; unsaturated at the
    start only, the entry time by Newton on |u*|^2 - U^2, then saturated; saturated, the exit
    (if it comes before the end: the exact solution after it) or the saturated flow to the end.
    Lanes that meet a pole of the flow time (a zero of g) on the way go NaN and are dropped.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        return _solve(b, dt, limit)


def _solve(b: SubSteps, dt: float, limit: float) -> SubStepResult:
    u2 = limit * limit
    u0 = b.c_inf + b.dw + b.gain * b.i0
    d2 = b.b2 * b.i0 * b.i0
    saturated = u0 * u0 + d2 > u2
    ok = d2 < u2  # else u_d itself is limited: the d axis leaves rest
    side = np.copysign(1.0, u0)
    if saturated.all():  # the common case: saturated from the start
        end, slope, sign, fine = _saturated_part(b, side, b.i0, 0.0, dt, u2)
        return SubStepResult(end, slope, saturated, sign, ok & fine)
    m = b.i0.size
    i_end, derivative, end_sign = np.empty(m), np.ones(m), np.zeros(m)
    start, t_start = b.i0.copy(), np.zeros(m)  # where the saturated part starts, and when
    inside = np.flatnonzero(~saturated)
    bi = b.take(inside)
    i1 = _unsat_flow(bi, bi.i0, 0.0, dt)
    u1 = _command(bi, i1, dt)
    enters = u1 * u1 + bi.b2 * i1 * i1 > u2
    plain = inside[~enters]
    i_end[plain] = i1[~enters]
    derivative[plain] = np.exp(-b.wc[plain] * dt)
    if enters.any():
        k = inside[enters]
        t, i_in, s = _entry(b.take(k), i1[enters], u1[enters], dt, u2)
        start[k], t_start[k], side[k], saturated[k] = i_in, t, s, True
        derivative[k] = np.exp(-b.wc[k] * t)
    rows = np.flatnonzero(saturated)
    if rows.size:
        end, slope, sign, fine = _saturated_part(
            b.take(rows), side[rows], start[rows], t_start[rows], dt, u2
        )
        i_end[rows], end_sign[rows] = end, sign
        derivative[rows] *= slope
        ok[rows] &= fine
    return SubStepResult(i_end, derivative, saturated, end_sign, ok)


def _entry(b: SubSteps, i1, u1, dt, u2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps unsaturated at the start and not at the end: (entry time, current, side)."""
    u0 = b.c_inf + b.dw + b.gain * b.i0
    low = u0 * u0 + b.b2 * b.i0 * b.i0 - u2
    high = u1 * u1 + b.b2 * i1 * i1 - u2
    t = dt * low / (low - high)
    for _ in range(_ENTRY_NEWTON):
        i = _unsat_flow(b, b.i0, 0.0, t)
        dw = b.dw * np.exp(-b.rate * t)
        di = b.wc * (b.ref - i) + dw / b.ind
        u = _command(b, i, t)
        excess = u * u + b.b2 * i * i - u2
        slope = 2.0 * (u * (b.gain * di - b.rate * dw) + b.b2 * i * di)
        t = np.clip(t - excess / slope, 0.0, dt)
    i = _unsat_flow(b, b.i0, 0.0, t)
    return t, i, np.copysign(1.0, _command(b, i, t))


def _stable_zero(b: SubSteps, s, u2) -> tuple[np.ndarray, ...]:
    """g's zeros on side s: both sides square to (R^2 + w_e^2 L^2) i^2 + 2 R w_e Psi i +
    (w_e Psi)^2 - U^2 = 0; a root belongs to side s where s (R i + w_e Psi) > 0; the one at
    (s sqrt(.) - R w_e Psi) / (R^2 + w_e^2 L^2) is the stable one. Returns (present, current,
    rate g'/L) of that one, and (R^2 + w_e^2 L^2, sqrt(.), the discriminant) for the other."""
    z2 = b.r_s * b.r_s + b.b2
    disc = z2 * u2 - b.b2 * b.emf * b.emf
    sq = np.sqrt(np.maximum(disc, 0.0))
    den = s * b.b2 * b.emf + b.r_s * sq
    has = (disc > 0.0) & (den > 0.0)
    at = (s * sq - b.r_s * b.emf) / z2
    rate = np.where(has, -z2 * sq / (b.ind * np.where(has, den, 1.0)), -1.0)  # safe if absent
    return has, at, rate, z2, sq, disc


def _saturated_part(b: SubSteps, s, i_s, t_s, dt, u2):
    """From ``i_s`` at ``t_s`` to the step's end: (end current, d end / d i_s, end sign, ok)."""
    span = dt - t_s
    zeros = _stable_zero(b, s, u2)
    has, at, rate = zeros[:3]
    y0 = i_s - at
    g_s = _net_voltage(b, s, i_s, u2)
    near = has & (y0 * y0 * b.b2 <= (_NEAR_FRACTION * _NEAR_FRACTION) * u2)
    count = np.count_nonzero(near)
    n = i_s.size
    if count:
        # near the stable zero: one Riccati step; on the whole batch where most are near
        k = None if 2 * count >= n else np.flatnonzero(near)
        bk, sk, hk = b.take(k), _pick(s, k), _pick(span, k)
        i1, e = _riccati(bk, sk, _pick(y0, k), _pick(at, k), _pick(rate, k), hk, u2)
        held = _still_saturated(bk, sk, i1, dt, u2)
        g_start = _pick(g_s, k)
        at_zero = np.abs(g_start) <= _AT_ZERO_V
        # d end / d start of an autonomous scalar flow: g(end) / g(start); at the zero, e^{rate t}
        ratio = _net_voltage(bk, sk, i1, u2) / np.where(at_zero, 1.0, g_start)
        slope_k = np.where(at_zero, e, ratio)
        if k is None:
            held &= near
            end, slope, sign = i1, slope_k, np.where(held, s, 0.0)
        else:
            end, slope, sign = np.empty(n), np.empty(n), np.zeros(n)
            end[k], slope[k], sign[k] = i1, slope_k, np.where(held, sk, 0.0)
            held = np.isin(np.arange(n), k[held], assume_unique=True)
        pending = ~held
    else:
        end, slope, sign, pending = np.empty(n), np.empty(n), np.zeros(n), ~near
    ok = np.ones(n, dtype=bool)
    if pending.any():
        k = _part(pending)
        e, sl, sg, fine = _exit_or_hold(b.take(k), _pick(s, k), _pick(i_s, k), _pick(t_s, k),
                                        _pick(span, k), _pick(g_s, k), dt, u2,
                                        tuple(_pick(z, k) for z in zeros))  # fmt: skip
        if k is None:
            return e, sl, sg, fine
        end[k], slope[k], sign[k], ok[k] = e, sl, sg, fine
    return end, slope, sign, ok


def saturated_flow(b: SubSteps, side: np.ndarray, span, limit: float) -> np.ndarray:
    """The q current after ``span`` [s] of saturated flow on ``side`` (+-1) from ``b.i0``, as if
    the limit bound throughout (no exit; a guess for a saturated stretch); NaN without a stable
    zero. Only i0, b2, emf, r_s and ind of ``b`` are used."""
    u2 = limit * limit
    has, at, rate, z2, sq, disc = _stable_zero(b, side, u2)
    poles = _poles(b, side, (has, at, rate, z2, sq, disc))
    with np.errstate(divide="ignore", invalid="ignore"):
        i, fine = _saturated_flow(b, side, b.i0, span, u2, has, at, rate, poles, _GUESS_DONE_A)
    return np.where(fine, i, np.nan)


def _poles(b: SubSteps, side, zeros) -> tuple[np.ndarray, ...]:
    """Both zeros of the saturated flow on ``side`` as poles of L / g: 1 / rate (0 where
    absent) and current (far where absent), the stable zero's then the unstable one's."""
    has, at, rate, z2, sq, disc = zeros
    den_u = side * b.b2 * b.emf - b.r_s * sq
    has_u = (disc > 0.0) & (den_u > 0.0)
    rate_u = np.where(has_u, z2 * sq / (b.ind * np.where(has_u, den_u, 1.0)), 1.0)
    return (
        np.where(has, 1.0 / rate, 0.0),
        np.where(has, at, _FAR_A),
        np.where(has_u, 1.0 / rate_u, 0.0),
        np.where(has_u, (-side * sq - b.r_s * b.emf) / z2, _FAR_A),
    )


def _riccati(b: SubSteps, s, y0, at, rate, span, u2, passes=2) -> tuple[np.ndarray, np.ndarray]:
    """(current after ``span``, e^{rate span}) from i* + ``y0``, for g ~ L (rate y + kappa y^2)
    fitted at the zero and at the step's midpoint (``passes``: the predictor, then correctors):
    the exact Bernoulli solution."""
    e = np.exp(rate * span)
    y1 = y0 * e
    for _ in range(passes):
        ym = 0.5 * (y0 + y1)
        kappa = (_net_voltage(b, s, at + ym, u2) / b.ind - rate * ym) / (ym * ym + _TINY)
        y1 = y0 * e / (1.0 + (kappa / rate) * y0 * (1.0 - e))
    return at + y1, e


def _exit_or_hold(b: SubSteps, s, i_s, t_s, span, g_s, dt, u2, zeros):
    """Saturated steps away from the stable zero, or leaving the circle near it: the exit, if
    it comes before the end, then the unsaturated solution; else the saturated flow held."""
    has, at, rate, z2, sq, disc = zeros
    poles = _poles(b, s, zeros)
    direction = np.copysign(1.0, g_s)
    # where c + (R - K_p) i comes back onto the circle: (c + (R - K_p) i)^2 + (w_e L i)^2 - U^2
    # is an upward parabola in i, positive at i_s, so the first root ahead is the exit
    c = _command(b, 0.0, t_s)
    qa = b.gain * b.gain + b.b2
    qb = c * b.gain
    disc_x = qb * qb - qa * (c * c - u2)
    i_x = (-qb - direction * np.sqrt(np.maximum(disc_x, 0.0))) / qa
    # ... ahead of i_s, and before the stable zero, which the flow never passes
    found = (disc_x >= 0.0) & ((i_x - i_s) * direction > 0.0)
    found &= ~has | ((at - i_x) * direction > 0.0)
    i_x = np.where(found, i_x, i_s)
    t_x = _saturated_time(b, s, i_s, i_x, u2, poles) if found.any() else np.zeros_like(i_s)
    drifts = b.dw != 0.0
    if (found & drifts).any():
        k = np.flatnonzero(found & drifts)
        low = np.minimum(i_s[k], np.where(has[k], at[k], -np.inf))
        high = np.maximum(i_s[k], np.where(has[k], at[k], np.inf))
        i_x[k], t_x[k] = _drifting_exit(
            b.take(k), s[k], i_s[k], _pick(t_s, k), i_x[k], u2, low, high,
            tuple(p[k] for p in poles),
        )  # fmt: skip
    exits = found & (t_x < span)
    n = i_s.size
    end, slope, sign, ok = np.empty(n), np.empty(n), np.zeros(n), np.ones(n, dtype=bool)
    if not exits.all():
        k = np.flatnonzero(~exits)
        bt, st = b.take(k), s[k]
        i1, fine = _saturated_flow(bt, st, i_s[k], _pick(span, k), u2, has[k], at[k], rate[k],
                                   tuple(p[k] for p in poles))  # fmt: skip
        still = _still_saturated(bt, st, i1, dt, u2)
        # the drift can bring the command back inside before the end with no undrifted exit:
        # then the exit lies between the start and the held end
        missed = ~still & fine & drifts[k]
        if missed.any():
            x = k[missed]
            guess = 0.5 * (i_s[x] + i1[missed])
            low, high = np.minimum(i_s[x], i1[missed]), np.maximum(i_s[x], i1[missed])
            i_x[x], t_x[x] = _drifting_exit(
                b.take(x), s[x], i_s[x], _pick(t_s, x), guess, u2, low, high,
                tuple(p[x] for p in poles),
            )  # fmt: skip
            exits[x] = True
        held = ~missed
        end[k[held]], sign[k[held]] = i1[held], st[held]
        slope[k[held]] = (_net_voltage(bt, st, i1, u2) / g_s[k])[held]
        ok[k] = fine & (still | missed)
    if exits.any():
        k = _part(exits)
        bx, left, ix = b.take(k), _pick(span - t_x, k), _pick(i_x, k)
        e = _unsat_flow(bx, ix, _pick(t_s + t_x, k), left)
        sl = np.exp(-bx.wc * left) * _net_voltage(bx, _pick(s, k), ix, u2) / _pick(g_s, k)
        if k is None:
            return e, sl, sign, ok
        end[k], slope[k] = e, sl
    return end, slope, sign, ok


def _saturated_time(b: SubSteps, s, ia, ib, u2, poles) -> np.ndarray:
    """Time to go from ``ia`` to ``ib`` saturated: the integral of L / g, its poles in closed
    form (log terms) and the rest by Gauss-Legendre quadrature. ``poles``: (1 / rate, current)
    of the stable and of the unstable zero (0 and far where absent)."""
    inv_s, at_s, inv_u, at_u = poles
    half = 0.5 * (ib - ia)
    nodes = _GAUSS_X * half + 0.5 * (ia + ib)  # (nodes, m): the steps along the fast axis
    integrand = b.ind / _net_voltage(b, s, nodes, u2)
    integrand -= inv_s / (nodes - at_s)
    integrand -= inv_u / (nodes - at_u)
    logs = inv_s * np.log((ib - at_s) / (ia - at_s)) + inv_u * np.log((ib - at_u) / (ia - at_u))
    return logs + half * (_GAUSS_W @ integrand)


def _drifting_exit(b: SubSteps, s, i_s, t_s, i_x, u2, low, high, poles):
    """The exit where the command drifts (dw != 0): Newton on the exit condition along the
    saturated flow, phi(i) = u*(i, t_s + T(i))^2 + (w_e L i)^2 - U^2, from ``i_x``, kept in
    [low, high], until a step is below _EXIT_DONE_A; (exit current, time to it)."""
    t_x = _saturated_time(b, s, i_s, i_x, u2, poles)
    for _ in range(_EXIT_NEWTON):
        dw = b.dw * np.exp(-b.rate * (t_s + t_x))
        u = b.c_inf + dw + b.gain * i_x
        phi = u * u + b.b2 * i_x * i_x - u2
        dt_di = b.ind / _net_voltage(b, s, i_x, u2)
        dphi = 2.0 * u * (b.gain - b.rate * dw * dt_di) + 2.0 * b.b2 * i_x
        moved = np.clip(i_x - phi / dphi, low, high) - i_x
        i_x = i_x + moved
        t_x = t_x + moved * dt_di  # to first order; exact below
        if not np.nanmax(np.abs(moved), initial=0.0) > _EXIT_DONE_A:  # NaN: at a pole, dropped
            break
        t_x = _saturated_time(b, s, i_s, i_x, u2, poles)
    return i_x, t_x


def _saturated_flow(b: SubSteps, s, i_s, span, u2, has, at, rate, poles, done=_HALLEY_DONE_A):
    """The saturated flow from ``i_s`` over ``span``: Halley's method on T(i) = span (T' = L / g,
    T'' = -L g' / g^2) from a Riccati guess, kept between i_s and the stable zero, until a step
    is below ``done`` (the error left is then ~its cube); (current, ok). Without a stable
    zero: not ok."""
    y0 = np.where(has, i_s - at, 0.0)
    low, high = np.minimum(y0, 0.0), np.maximum(y0, 0.0)
    y = np.clip(_riccati(b, s, y0, at, rate, span, u2, passes=1)[0] - at, low, high)
    for _ in range(_INVERSION_NEWTON):
        i = at + y
        rest = np.sqrt(np.maximum(u2 - b.b2 * i * i, _TINY))
        g = s * rest - b.r_s * i - b.emf
        dg = -s * b.b2 * i / rest - b.r_s
        miss = _saturated_time(b, s, i_s, i, u2, poles) - span
        step = miss * g / (b.ind + 0.5 * miss * dg)
        y = np.clip(y - step, low, high)
        if not np.nanmax(np.abs(step), initial=0.0) > done:
            break
    i = np.where(has, at + y, i_s)
    return i, has & np.isfinite(i)
