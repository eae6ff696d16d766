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

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import lfilter

from scara_gym.motor.pmsm import JointDrive, MotorOutput
from scara_gym.motor.transforms import abc_to_dq, dq_to_abc, fast_sin_cos
from scara_gym.sensors.anti_alias import AntiAliasParams, electrical_response, inverse_response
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
        self._fs = self._per_joint(self.full_scale_a)
        self._lsb = self._per_joint(self.lsb_a)
        self._noise = self._per_joint(hall.noise_rms_a * self.range_scale)
        self._rms_pole = float(np.exp(-sample_period_s / rms.averaging_time_constant_s))
        self._hall_delay_s = 0.0 if ideal else 1.0 / (2.0 * np.pi * hall.bandwidth_hz)
        self._emi_probability = adc.emi_rate_per_s * sample_period_s
        if self._emi_probability > 1.0:
            raise ValueError(
                f"ADCParams.emi_rate_per_s must be at most the ADC rate ({1.0 / sample_period_s:g} "
                f"per second: one spike per sample), got {adc.emi_rate_per_s:g}"
            )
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
        self._rms_state = np.zeros((self.n_joints, 1))
        self._gain_factor = self._per_sample(1.0 + self.gain)
        self._offset = self._per_sample(self.offset_a)
        cubic = self.hall.linearity_error / self.full_scale_a**2
        self._cubic = 0.0 if self.ideal else self._per_joint(cubic)

    def _per_joint(self, per_joint: np.ndarray) -> np.ndarray:
        """(joints,) constants shaped to broadcast over the signals: (joints, 1) in ``"rms"``
        mode, (joints, 1, 1) otherwise."""
        return per_joint.reshape((-1,) + (1,) * (1 if self.mode == "rms" else 2))

    def _per_sample(self, per_channel: np.ndarray) -> np.ndarray:
        """(joints, phases) constants shaped to broadcast over the sample axis of the signals:
        (joints, 1) in ``"rms"`` mode, (joints, 1, phases) otherwise."""
        return per_channel[:, 0:1] if self.mode == "rms" else per_channel[:, None, :]

    def _transduce(self, current: np.ndarray, faults: SensorFaultState | None) -> np.ndarray:
        """Hall output for true currents: (joints, samples, phases), or (joints, samples) in
        ``"rms"`` mode where the RMS value is what the transducer reports."""
        if self.ideal:
            out = current
        else:
            out = current * (self._gain_factor + self._cubic * (current * current)) + self._offset
        if faults is not None and faults.active:
            out = out + self._per_sample(faults.drift_a)
            out = np.where(self._per_sample(faults.dropout), 0.0, out)
        return out

    def _digitise(self, x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """PLC input: noise, EMI spikes, clipping at full scale, quantisation (in place)."""
        if self.ideal:
            return x
        # the same draws as rng.normal(0, noise, shape), without its per-element broadcast
        x += rng.standard_normal(x.shape) * self._noise
        n_spikes = int(rng.binomial(x.size, self._emi_probability))
        if n_spikes:
            where, height, sign = rng.random((3, n_spikes))
            lo, hi = self.adc.emi_min_fraction, self.adc.emi_max_fraction
            flat = (where * x.size).astype(np.intp)
            fs = self.full_scale_a[flat // (x.size // self.n_joints)]  # x is (joints, ...)
            x.reshape(-1)[flat] += (lo + (hi - lo) * height) * fs * np.where(sign < 0.5, -1.0, 1.0)
        np.clip(x, -self._fs, self._fs - self._lsb, out=x)
        np.rint(x * (1.0 / self._lsb), out=x)
        x *= self._lsb
        return x

    def measure(
        self, motor: MotorOutput, rng: np.random.Generator, faults: SensorFaultState | None = None
    ) -> np.ndarray:
        """Sensor samples (samples, channels) float32 from the motor currents at the sample instants.

        The anti-alias filter is applied to the true currents, ahead of the transducer's
        errors: they commute with it (gain) or pass at its DC gain 1 (offset, drift), except
        the small cubic nonlinearity, whose harmonics it would attenuate a little more.
        """
        if self.mode == "rms":
            rms = self._transduce(self._true_rms(motor, faults), None)
            return np.ascontiguousarray(self._digitise(rms, rng).T, dtype=np.float32)
        delayed = motor.theta_e_rad - motor.omega_e_rad_s * self._hall_delay_s
        i_d, i_q = motor.i_d_a, motor.i_q_a
        if self.anti_alias.enabled and self.mode == "abc":
            i_d, i_q = self._filtered(motor)
        dq = np.stack((i_d, i_q), axis=-1)
        samples = self._digitise(self._transduce(dq_to_abc(dq, delayed), faults), rng)
        if self.mode == "dq":
            samples = abc_to_dq(samples, motor.theta_e_rad)
        n = samples.shape[1]
        return np.ascontiguousarray(samples.transpose(1, 0, 2).reshape(n, -1), dtype=np.float32)

    def _filtered(self, motor: MotorOutput) -> tuple[np.ndarray, np.ndarray]:
        """The dq current (i_d, i_q) of the filtered phases: the positive sequence through
        H(j·ω_e), a negative one (``motor.negative_sequence_a``) through H(-j·ω_e)."""
        omega = motor.omega_e_rad_s
        current = motor.i_d_a + 1j * motor.i_q_a
        filtered = electrical_response(self.anti_alias, omega, self.adc_rate_hz) * current
        negative = motor.negative_sequence_a
        if negative is not None:
            turned = negative * np.exp(-2j * motor.theta_e_rad)  # the sequence seen in dq
            change = electrical_response(self.anti_alias, -omega, self.adc_rate_hz)
            change = change - electrical_response(self.anti_alias, omega, self.adc_rate_hz)
            filtered = filtered + change * turned
        return filtered.real, filtered.imag

    def _true_rms(self, motor: MotorOutput, faults: SensorFaultState | None) -> np.ndarray:
        """True-RMS of phase a (joints, samples): a first-order mean-square converter.

        The phase current is a sinusoid of slowly varying amplitude, so the converter's output
        is its slow part (filtered at the sample rate) plus the residue of its 2·f_e ripple
        through the converter's response at 2·omega_e: exact at standstill, where the phase
        carries DC, and at constant speed. The anti-alias filter after the converter passes
        the slow part (DC gain 1) and multiplies the ripple by H(j·2·omega_e) (and a drift's
        cross term at f_e by H(j·omega_e)): linear in the ripple, which the converter has
        already made small against the level. Sensor faults act on the phase line (a drift
        adds DC, a dropout reads zero).
        """
        tau = self.rms.averaging_time_constant_s
        theta = motor.theta_e_rad - motor.omega_e_rad_s * self._hall_delay_s
        i_d, i_q = motor.i_d_a, motor.i_q_a
        a = self._rms_pole
        slow, _ = lfilter(
            [1.0 - a], [1.0, -a], 0.5 * (i_d * i_d + i_q * i_q), axis=1, zi=a * self._rms_state
        )
        self._rms_state = slow[:, -1:].copy()
        # The ripple Re{(i_d + j·i_q)²/2 · e^{j2θ}} = (i_d² - i_q²)/2·cos 2θ - i_d·i_q·sin 2θ
        # through the converter, 1 / (1 + j·2ω·tau), and the anti-alias filter at 2ω.
        omega = motor.omega_e_rad_s
        mean_square = slow + self._through(
            0.5 * (i_d * i_d - i_q * i_q), i_d * i_q, 2.0 * omega, tau, 2.0 * theta
        )
        if faults is not None and faults.active:
            drift = faults.drift_a[:, 0:1]
            if np.any(drift != 0.0):
                mean = self._through(i_d, i_q, omega, tau, theta)
                mean_square = mean_square + 2.0 * drift * mean + drift * drift
            mean_square = np.where(faults.dropout[:, 0:1], 0.0, mean_square)
        return np.sqrt(np.maximum(mean_square, 0.0))

    def _through(
        self, re: np.ndarray, im: np.ndarray, omega: np.ndarray, tau: float, angle: np.ndarray
    ) -> np.ndarray:
        """Re{(re + j·im)·G·e^{j·angle}}: a component at the frequency ``omega`` [rad/s] with
        the phasor re + j·im, through the converter's G_c = 1 / (1 + j·omega·tau) and the
        anti-alias filter's H(j·omega) when it is on."""
        # G = 1 / E with E = (1/H)·(1 + j·x): turned = e^{j·angle} / E, in real arithmetic
        x = tau * omega
        d_re, d_im = inverse_response(self.anti_alias, omega, self.adc_rate_hz)
        e_re, e_im = d_re - d_im * x, d_im + d_re * x
        scale = 1.0 / (e_re * e_re + e_im * e_im)
        sin, cos = fast_sin_cos(angle)
        turned_re = (e_re * cos + e_im * sin) * scale
        turned_im = (e_re * sin - e_im * cos) * scale
        return re * turned_re - im * turned_im
