"""The bank of current sensors of the four joints, in one of three modes.

* ``"rms"``: a true-RMS transducer on phase a of each joint, 4 channels ``J1_rms`` … (the
  study's four input columns);
* ``"abc"``: instantaneous phase currents, 12 channels ``J1_a, J1_b, J1_c, J2_a, …``;
* ``"dq"``: what a drive would report if it were open, 8 channels ``J1_d, J1_q, …``: the
  sampled phases rotated by the encoder's electrical angle. The drive samples its phases with
  its own current ADC at the PWM rate, far above the electrical frequency, so its report has
  no PLC anti-alias filter in front.

Every channel goes through its Hall transducer (gain error, offset, nonlinearity, bandwidth),
the analog anti-alias low-pass (:mod:`scara_gym.sensors.anti_alias`) and the PLC's ADC (white
noise, EMI spikes, quantisation, clipping at full scale). ``ideal=True`` switches every error
off and leaves the exact currents; the RMS converter's averaging and the anti-alias filter stay
(they are the instrument's physics, not errors; ``AntiAliasParams(enabled=False)`` removes the
filter).

Each joint has its own full scale (:func:`full_scales`): by default matched to its motor,
:data:`MATCHED_RANGE_FACTOR` = 1.25 x the motor's peak current, so that the 12-bit ADC spends
its codes on currents the motor can carry (J1 ±10.3 A, J2–J4 ±5.1 A: 2.5 mA per code on J4
instead of 9.4 mA on the transducer's ±19.2 A) while the peak current and a 25 % overshoot
still read unclipped.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from scara_gym._compiled import compiled
from scara_gym.motor.pmsm import JointDrive, MotorOutput
from scara_gym.sensors.anti_alias import AntiAliasParams, inverse_response_at
from scara_gym.sensors.hall import ADCParams, HallSensorParams, RMSTransducerParams

SENSOR_MODES = ("rms", "abc", "dq")
PHASES = ("a", "b", "c")
#: Named choices of the channels' full scales: ``"matched"`` to each motor (the default),
#: ``"transducer"`` the Hall class's own ±measuring_range_a on every channel.
SENSOR_RANGES = ("matched", "transducer")
#: A matched channel's full scale as a multiple of its motor's peak current: between 1 x
#: (every code used, but a current at the limit clips) and 1.5 x; 1.25 x leaves room for the
#: current loop's overshoot and the transducer's offset before the ADC clips.
MATCHED_RANGE_FACTOR = 1.25
#: The largest dq magnitude of clipped phases is 2/√3 x full scale; the space allows 2 x.
DQ_BOUND_FACTOR = 2.0
SQRT3 = math.sqrt(3.0)
HALF_SQRT3 = 0.5 * SQRT3
#: an empty (3, 0) draw of EMI spikes, for a period without any
_NO_SPIKES = np.empty((3, 0))
#: no noise draws, for ideal sensors
_NO_NOISE = np.empty((0, 0, 0))
#: an empty negative sequence, for a healthy motor
_NO_SEQUENCE = np.empty((0, 0), dtype=complex)


def full_scales(
    sensor_range: str | Sequence[float],
    hall: HallSensorParams,
    drives: Sequence[JointDrive],
) -> np.ndarray:
    """Each joint's ± full scale [A], (joints,): ``"matched"`` gives
    :data:`MATCHED_RANGE_FACTOR` x the motor's peak current (``drive.motor.peak_current_a``),
    ``"transducer"`` the Hall class's ``measuring_range_a`` everywhere, and a sequence gives one
    full scale per joint (checked by the environment's arguments)."""
    if isinstance(sensor_range, str):
        if sensor_range not in SENSOR_RANGES:
            raise ValueError(
                f"sensor_range must be one of {SENSOR_RANGES} or a sequence of one full scale "
                f"[A] per joint, got {sensor_range!r}"
            )
        if sensor_range == "transducer":
            return np.full(len(drives), hall.measuring_range_a)
        return MATCHED_RANGE_FACTOR * np.array([d.motor.peak_current_a for d in drives])
    scales = np.asarray(sensor_range, dtype=float)
    if scales.shape != (len(drives),) or not np.all(np.isfinite(scales) & (scales > 0.0)):
        raise ValueError(
            f"sensor_range must hold {len(drives)} finite full scales > 0 A (one per joint), "
            f"got {sensor_range!r}"
        )
    return scales


@dataclass
class SensorFaultState:
    """Faults of the measuring chain, per (joint, phase): an added drifting offset and dropouts."""

    drift_a: np.ndarray = field(default_factory=lambda: np.zeros((4, 3)))
    dropout: np.ndarray = field(default_factory=lambda: np.zeros((4, 3), dtype=bool))
    active: bool = False  # set by whoever writes a fault, so the hot path need not scan

    def clear(self) -> None:
        self.drift_a[:] = 0.0
        self.dropout[:] = False
        self.active = False


class CurrentSensorBank:
    """Samples the motor currents of one decision period like the PLC would.

    :param full_scale_a: each joint's ± full scale [A], (joints,) or one number (default: the
        transducer's ``measuring_range_a`` everywhere; the environment passes
        :func:`full_scales`). It sets each joint's ADC step, clipping and EMI spike heights,
        and scales the transducer's offset and noise bounds by full scale / measuring range.
    :param anti_alias: the filter in front of the ADC (default: ``AntiAliasParams()``, on).
        In ``"abc"`` mode it multiplies each joint's current vector i_d + j·i_q by H(j·ω_e) at
        the electrical speed (phase currents are Re{(i_d + j·i_q)·e^{jθ}}), and a winding
        fault's negative sequence (which turns at -ω_e) by H(-j·ω_e): exact for constant
        sequences at constant speed, and close while they and the speed change slowly against
        the filter's response time (about 1 / cut-off). ``"dq"`` is the drive's own report,
        without the PLC's filter. In ``"rms"``
        mode it filters the converter's output: the slow RMS level passes at the DC gain 1
        (the converter's output bandwidth 1/(2π·tau) = 3.2 Hz lies 30 x below the default
        96 Hz cut-off at 240 Hz; the filter's group delay there, about 2 ms, is not
        modelled), and the converter's ripple at 2·f_e, the one component that can alias, is
        multiplied by H(j·2ω_e) (linearised in the ripple).

    Each stage is one compiled pass over the period's samples (:mod:`scara_gym._compiled`);
    the random draws stay on the caller's generator, in the order the stages take them.
    """

    def __init__(
        self,
        mode: str,
        hall: HallSensorParams,
        adc: ADCParams,
        rms: RMSTransducerParams,
        n_joints: int,
        sample_period_s: float,
        ideal: bool = False,
        *,
        full_scale_a: np.ndarray | float | None = None,
        anti_alias: AntiAliasParams | None = None,
    ) -> None:
        if mode not in SENSOR_MODES:
            raise ValueError(f"sensor_mode must be one of {SENSOR_MODES}, got {mode!r}")
        self.mode = mode
        self.hall = hall
        self.adc = adc
        self.rms = rms
        self.n_joints = n_joints
        self.sample_period_s = sample_period_s
        self.ideal = ideal
        self.n_phases = 1 if mode == "rms" else 3
        if full_scale_a is None:
            full_scale_a = hall.measuring_range_a
        scales = np.broadcast_to(np.asarray(full_scale_a, dtype=float), (n_joints,)).copy()
        if not np.all(np.isfinite(scales) & (scales > 0.0)):
            raise ValueError(f"full_scale_a must be finite and > 0 A, got {full_scale_a!r}")
        self.full_scale_a = scales  # (joints,)
        self.lsb_a = 2.0 * scales / 2**adc.bits  # (joints,)
        # Offset and noise are fractions of the nominal current: they scale with the range.
        self.range_scale = scales / hall.measuring_range_a
        self.anti_alias = anti_alias if anti_alias is not None else AntiAliasParams()
        self.adc_rate_hz = 1.0 / sample_period_s
        self._rms_pole = float(np.exp(-sample_period_s / rms.averaging_time_constant_s))
        self._hall_delay_s = 0.0 if ideal else 1.0 / (2.0 * np.pi * hall.bandwidth_hz)
        self._emi_probability = adc.emi_rate_per_s * sample_period_s
        if self._emi_probability > 1.0:
            raise ValueError(
                f"ADCParams.emi_rate_per_s must be at most the ADC rate ({1.0 / sample_period_s:g} "
                f"per second: one spike per sample), got {adc.emi_rate_per_s:g}"
            )
        # the stages' constants as the compiled passes take them: the filter (enabled, 1/ω_c,
        # D_re, D_im), the converter (Hall delay, pole, tau) and the ADC (noise rms, EMI
        # heights, full scale, step); the transducer's (:meth:`reset`)
        self._filter = (self.anti_alias.enabled, *self.anti_alias.response_terms(self.adc_rate_hz))
        self._converter = (self._hall_delay_s, self._rms_pole, rms.averaging_time_constant_s)
        self._adc = (
            hall.noise_rms_a * self.range_scale,
            adc.emi_min_fraction,
            adc.emi_max_fraction,
            self.full_scale_a,
            self.lsb_a,
        )
        self._no_faults = SensorFaultState()
        self.reset(np.random.default_rng(0), error_scale=0.0)

    @property
    def channel_names(self) -> tuple[str, ...]:
        joints = [f"J{j + 1}" for j in range(self.n_joints)]
        if self.mode == "rms":
            return tuple(f"{j}_rms" for j in joints)
        if self.mode == "abc":
            return tuple(f"{j}_{p}" for j in joints for p in PHASES)
        return tuple(f"{j}_{axis}" for j in joints for axis in ("d", "q"))

    @property
    def n_channels(self) -> int:
        return len(self.channel_names)

    @property
    def bound_a(self) -> np.ndarray:
        """Largest magnitude each channel can report [A], (channels,) in ``channel_names``
        order (dq vectors of clipped phases reach 2/√3 · FS)."""
        per_joint = self.full_scale_a * (DQ_BOUND_FACTOR if self.mode == "dq" else 1.0)
        width = {"rms": 1, "abc": len(PHASES), "dq": 2}[self.mode]
        return np.repeat(per_joint, width)

    def reset(self, rng: np.random.Generator, error_scale: float = 1.0) -> None:
        """Draw this episode's per-channel gain and offset errors within the class bounds."""
        shape = (self.n_joints, self.n_phases)
        if self.ideal:
            self.gain = np.zeros(shape)
            self.offset_a = np.zeros(shape)
        else:
            self.gain = rng.uniform(-1.0, 1.0, shape) * self.hall.gain_error * error_scale
            offset_bound = (self.hall.offset_a * self.range_scale)[:, None]
            self.offset_a = rng.uniform(-1.0, 1.0, shape) * offset_bound * error_scale
        self._rms_state = np.zeros(self.n_joints)
        cubic = self.hall.linearity_error / self.full_scale_a**2
        self._transducer = (self.ideal, 1.0 + self.gain, cubic, self.offset_a.copy())

    def measure(
        self, motor: MotorOutput, rng: np.random.Generator, faults: SensorFaultState | None = None
    ) -> np.ndarray:
        """Sensor samples (samples, channels) float32 from the motor currents at the sample instants.

        The anti-alias filter is applied to the true currents, ahead of the transducer's
        errors: they commute with it (gain) or pass at its DC gain 1 (offset, drift), except
        the small cubic nonlinearity, whose harmonics it would attenuate a little more.
        """
        if faults is None or not faults.active:
            faults = self._no_faults
        noise, spikes = self._draws(motor.i_d_a.shape + (self.n_phases,), rng)
        fault = (faults.active, faults.drift_a, faults.dropout)
        currents = (motor.i_d_a, motor.i_q_a, motor.theta_e_rad, motor.omega_e_rad_s)
        if self.mode == "rms":
            return _rms_samples(
                *currents,
                self._rms_state,
                self._converter,
                self._filter,
                fault,
                self._transducer,
                self._adc,
                noise,
                spikes,
            )
        negative = motor.negative_sequence_a
        return _phase_samples(
            *currents,
            _NO_SEQUENCE if negative is None else negative,
            negative is not None,
            self._hall_delay_s,
            self._filter,
            self.mode == "dq",
            fault,
            self._transducer,
            self._adc,
            noise,
            spikes,
        )

    def _draws(
        self, shape: tuple[int, ...], rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """The ADC's random draws for signals of ``shape``, in this order on ``rng``: white
        noise (standard normals, scaled per joint by the compiled pass), the number of EMI
        spikes and their (where, height, sign) in [0, 1); none for ideal sensors."""
        if self.ideal:
            return _NO_NOISE, _NO_SPIKES
        noise = rng.standard_normal(shape)
        n_spikes = int(rng.binomial(noise.size, self._emi_probability))
        return noise, rng.random((3, n_spikes)) if n_spikes else _NO_SPIKES


@compiled
def _rms_samples(
    i_d, i_q, theta_e, omega_e, state, converter, anti_alias, faults, transducer, adc, noise,
    spikes,
):  # fmt: skip
    """``"rms"`` mode's samples (samples, joints) float32: the true-RMS converter (faults act
    on its phase line), the transducer's errors, the ADC (none for an ideal transducer)."""
    rms = _true_rms(i_d, i_q, theta_e, omega_e, state, converter, anti_alias, faults)
    x = rms.reshape((rms.shape[0], rms.shape[1], 1))
    _hall_output(x, transducer, (False, faults[1], faults[2]))
    if not transducer[0]:
        _adc_codes(rms, noise.reshape(rms.shape), spikes, adc)
    return _channels(x)


@compiled
def _phase_samples(
    i_d, i_q, theta_e, omega_e, negative, with_negative, delay_s, anti_alias, report, faults,
    transducer, adc, noise, spikes,
):  # fmt: skip
    """``"abc"`` (``report`` False) or ``"dq"`` mode's samples (samples, channels) float32:
    the phase currents (through the anti-alias filter in ``"abc"``), the transducer with its
    faults, the ADC (none for an ideal transducer), and in ``"dq"`` the drive's report."""
    filtered = anti_alias[0] and not report
    phases, rotor = _phase_currents(
        i_d, i_q, theta_e, omega_e, negative, with_negative, delay_s, anti_alias, filtered,
        report,
    )  # fmt: skip
    _hall_output(phases, transducer, faults)
    if not transducer[0]:
        joints = phases.shape[0]
        _adc_codes(phases.reshape((joints, -1)), noise.reshape((joints, -1)), spikes, adc)
    if report:
        return _dq_report(phases, rotor)
    return _channels(phases)


@compiled
def _through(re, im, omega, tau, sin, cos, filtered, response, even, odd):
    """Re{(re + j·im)·G·e^{j·angle}} (``sin``, ``cos`` of the angle): a component at the
    frequency ``omega`` [rad/s] with the phasor re + j·im, through the converter's
    G_c = 1 / (1 + j·omega·tau) and the anti-alias filter's H(j·omega) when ``filtered``."""
    # G = 1 / E with E = (1/H)·(1 + j·x): turned = e^{j·angle} / E, in real arithmetic
    x = tau * omega
    d_re, d_im = 1.0, 0.0
    if filtered:
        d_re, d_im = inverse_response_at(omega * response, even, odd)
    e_re, e_im = d_re - d_im * x, d_im + d_re * x
    scale = 1.0 / (e_re * e_re + e_im * e_im)
    turned_re = (e_re * cos + e_im * sin) * scale
    turned_im = (e_re * sin - e_im * cos) * scale
    return re * turned_re - im * turned_im


@compiled
def _true_rms(i_d, i_q, theta_e, omega_e, state, converter, anti_alias, faults):
    """True-RMS of phase a (joints, samples): a first-order mean-square converter whose
    output state ``state`` (joints,) carries over from period to period.

    The phase current is a sinusoid of slowly varying amplitude, so the converter's output
    is its slow part (filtered at the sample rate) plus the residue of its 2·f_e ripple
    through the converter's response at 2·omega_e: exact at standstill, where the phase
    carries DC, and at constant speed. The anti-alias filter after the converter passes
    the slow part (DC gain 1) and multiplies the ripple by H(j·2·omega_e) (and a drift's
    cross term at f_e by H(j·omega_e)): linear in the ripple, which the converter has
    already made small against the level. Sensor faults act on the phase line (a drift
    adds DC, a dropout reads zero).
    """
    delay_s, pole, tau = converter
    filtered, response, even, odd = anti_alias
    faulty, drift, dropout = faults
    joints, n = i_d.shape
    out = np.empty((joints, n))
    drifting = False
    for j in range(joints):
        drifting = drifting or (faulty and drift[j, 0] != 0.0)
    gain = 1.0 - pole
    for j in range(joints):
        slow = state[j]
        for k in range(n):
            d, q, omega = i_d[j, k], i_q[j, k], omega_e[j, k]
            theta = theta_e[j, k] - omega * delay_s
            sin, cos = math.sin(theta), math.cos(theta)
            slow = gain * (0.5 * (d * d + q * q)) + pole * slow
            # The ripple Re{(i_d + j·i_q)²/2 · e^{j2θ}} = (i_d² - i_q²)/2·cos 2θ - i_d·i_q·sin
            # 2θ through the converter, 1 / (1 + j·2ω·tau), and the anti-alias filter at 2ω.
            ripple = _through(
                0.5 * (d * d - q * q), d * q, 2.0 * omega, tau, 2.0 * sin * cos,
                (cos - sin) * (cos + sin), filtered, response, even, odd,
            )  # fmt: skip
            mean_square = slow + ripple
            if drifting:
                c = drift[j, 0]
                mean = _through(d, q, omega, tau, sin, cos, filtered, response, even, odd)
                mean_square = mean_square + 2.0 * c * mean + c * c
            if faulty and dropout[j, 0]:
                mean_square = 0.0
            out[j, k] = math.sqrt(0.0 if mean_square < 0.0 else mean_square)
        state[j] = slow
    return out


@compiled
def _phase_currents(
    i_d, i_q, theta_e, omega_e, negative, with_negative, delay_s, anti_alias, filtered, report,
):  # fmt: skip
    """Phase currents (joints, samples, 3) at the Hall's delayed angle: the inverse of the
    study's Eq. 1 (amplitude-invariant Park and Clarke). ``filtered``: the current
    i_d + j·i_q goes through H(j·ω_e) first and a winding fault's ``negative`` sequence (the
    coefficient of e^(-jθ) in i_alpha + j·i_beta) through H(-j·ω_e). With ``report`` also the
    rotor's (cos θ_e, sin θ_e), rows (2, joints, samples), for the drive's report: the Hall's angle θ_e - ω_e·delay turns from θ_e by the
    small angle ω_e·delay, so one sine and cosine of a large angle per sample serves both."""
    _, response, even, odd = anti_alias
    joints, n = i_d.shape
    out = np.empty((joints, n, 3))
    rotor = np.empty((2, joints, n) if report else (2, 0, 0))
    for j in range(joints):
        for k in range(n):
            d, q, theta, omega = i_d[j, k], i_q[j, k], theta_e[j, k], omega_e[j, k]
            if filtered:
                h_re, h_im = _reciprocal(*inverse_response_at(omega * response, even, odd))
                d, q = h_re * d - h_im * q, h_re * q + h_im * d
                if with_negative:
                    # the sequence seen in dq, negative·e^{-j2θ}, through H(-jω) - H(jω); a
                    # real filter's H(-jω) is the conjugate of H(jω)
                    turn_cos, turn_sin = math.cos(-2.0 * theta), math.sin(-2.0 * theta)
                    seq = negative[j, k]
                    t_re = seq.real * turn_cos - seq.imag * turn_sin
                    t_im = seq.real * turn_sin + seq.imag * turn_cos
                    c_re, c_im = h_re - h_re, -h_im - h_im
                    d, q = d + (c_re * t_re - c_im * t_im), q + (c_re * t_im + c_im * t_re)
            if report:
                rotor_cos, rotor_sin = math.cos(theta), math.sin(theta)
                rotor[0, j, k], rotor[1, j, k] = rotor_cos, rotor_sin
                lag_cos, lag_sin = math.cos(omega * delay_s), math.sin(omega * delay_s)
                cos = rotor_cos * lag_cos + rotor_sin * lag_sin
                sin = rotor_sin * lag_cos - rotor_cos * lag_sin
            else:
                angle = theta - omega * delay_s
                cos, sin = math.cos(angle), math.sin(angle)
            alpha, beta = d * cos - q * sin, d * sin + q * cos
            half_sqrt3_beta = HALF_SQRT3 * beta
            out[j, k, 0] = alpha
            out[j, k, 1] = -0.5 * alpha + half_sqrt3_beta
            out[j, k, 2] = -0.5 * alpha - half_sqrt3_beta
    return out, rotor


@compiled
def _reciprocal(re, im):
    """1/(re + j·im) as (re, im), by Smith's method (as numpy divides complex numbers)."""
    if abs(re) >= abs(im):
        ratio = im / re
        scale = 1.0 / (re + im * ratio)
        return scale, -(ratio * scale)
    ratio = re / im
    scale = 1.0 / (im + re * ratio)
    return ratio * scale, -scale


@compiled
def _hall_output(current, transducer, faults):
    """The transducer's output for true currents (joints, samples, phases), in place:
    gain, cubic nonlinearity and offset (``transducer``: ideal, 1 + gain, cubic per joint,
    offset) unless ideal, then with active ``faults`` their drift added and dropouts read as
    zero."""
    ideal, gain_factor, cubic, offset = transducer
    faulty, drift, dropout = faults
    if ideal and not faulty:
        return
    joints, n, phases = current.shape
    for j in range(joints):
        for p in range(phases):
            g, o = gain_factor[j, p], offset[j, p]
            for k in range(n):
                x = current[j, k, p]
                if not ideal:
                    x = x * (g + cubic[j] * (x * x)) + o
                if faulty:
                    x = 0.0 if dropout[j, p] else x + drift[j, p]
                current[j, k, p] = x


@compiled
def _adc_codes(x, noise, spikes, adc):
    """The PLC's input on the signals ``x`` (joints, values), in place: standard-normal
    ``noise`` times each joint's rms, the EMI ``spikes`` (rows where, height, sign in [0, 1)),
    clipping at full scale and quantisation to the joint's step (``adc``: noise rms, EMI
    height bounds as fractions of full scale, full scale, step, per joint)."""
    noise_rms, emi_min, emi_max, full_scale, lsb = adc
    joints, m = x.shape
    for j in range(joints):
        for k in range(m):
            x[j, k] += noise[j, k] * noise_rms[j]
    # A spike adds to the value before it (two on one value: the later one's stands)
    size = joints * m
    n_spikes = spikes.shape[1]
    where = np.empty(n_spikes, dtype=np.intp)
    spiked = np.empty(n_spikes)
    for s in range(n_spikes):
        flat = int(spikes[0, s] * size)
        j = flat // m
        sign = -1.0 if spikes[2, s] < 0.5 else 1.0
        height = (emi_min + (emi_max - emi_min) * spikes[1, s]) * full_scale[j] * sign
        where[s] = flat
        spiked[s] = x[j, flat - j * m] + height
    for s in range(n_spikes):
        x[where[s] // m, where[s] % m] = spiked[s]
    for j in range(joints):
        low, high, per_code = -full_scale[j], full_scale[j] - lsb[j], 1.0 / lsb[j]
        for k in range(m):
            v = x[j, k]
            if v < low:
                v = low
            elif v > high:
                v = high
            x[j, k] = np.rint(v * per_code) * lsb[j]


@compiled
def _dq_report(abc, rotor):
    """The drive's report (samples, joints·2) float32 of sampled phases ``abc`` (joints,
    samples, 3): Clarke and Park at the encoder's angle θ_e (``rotor``: its cosine and sine,
    rows (2, joints, samples)), the study's Eq. 1."""
    joints, n, _ = abc.shape
    out = np.empty((n, 2 * joints), dtype=np.float32)
    for j in range(joints):
        for k in range(n):
            a, b, c = abc[j, k, 0], abc[j, k, 1], abc[j, k, 2]
            alpha = (2.0 / 3.0) * (a - 0.5 * b - 0.5 * c)
            beta = (b - c) / SQRT3
            cos, sin = rotor[0, j, k], rotor[1, j, k]
            out[k, 2 * j] = alpha * cos + beta * sin
            out[k, 2 * j + 1] = -alpha * sin + beta * cos
    return out


@compiled
def _channels(x):
    """Samples (samples, channels) float32 of the signals ``x`` (joints, samples, width): a
    joint's ``width`` channels side by side, in joint order."""
    joints, n, width = x.shape
    out = np.empty((n, joints * width), dtype=np.float32)
    for j in range(joints):
        for k in range(n):
            for p in range(width):
                out[k, j * width + p] = x[j, k, p]
    return out
