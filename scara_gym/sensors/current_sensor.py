"""The bank of current sensors of the four joints, in one of three modes.

* ``"rms"``: a true-RMS transducer on phase a of each joint, 4 channels ``J1_rms`` … (the
  study's four input columns);
* ``"abc"``: instantaneous phase currents, 12 channels ``J1_a, J1_b, J1_c, J2_a, …``;
* ``"dq"``: what a drive would report if it were open, 8 channels ``J1_d, J1_q, …``: the
  sampled phases rotated by the encoder's electrical angle.

Every channel goes through its Hall transducer (gain error, offset, nonlinearity, bandwidth)
and the PLC's ADC (white noise, EMI spikes, quantisation, clipping at full scale).
``ideal=True`` switches every error off and leaves the exact currents (the RMS converter's
averaging stays: it is the instrument's physics, not an error).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.signal import lfilter

from scara_gym.motor.pmsm import MotorOutput
from scara_gym.motor.transforms import abc_to_dq, dq_to_abc
from scara_gym.sensors.hall import ADCParams, HallSensorParams, RMSTransducerParams

SENSOR_MODES = ("rms", "abc", "dq")
PHASES = ("a", "b", "c")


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
    """Samples the motor currents of one decision period like the PLC would."""

    def __init__(
        self,
        mode: str,
        hall: HallSensorParams,
        adc: ADCParams,
        rms: RMSTransducerParams,
        n_joints: int,
        sample_period_s: float,
        ideal: bool = False,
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
        self.full_scale_a = hall.measuring_range_a
        self.lsb_a = 2.0 * self.full_scale_a / 2**adc.bits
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
    def bound_a(self) -> float:
        """Largest magnitude a channel can report (dq vectors of clipped phases reach 2/√3 · FS)."""
        return self.full_scale_a * (2.0 if self.mode == "dq" else 1.0)

    def reset(self, rng: np.random.Generator, error_scale: float = 1.0) -> None:
        """Draw this episode's per-channel gain and offset errors within the class bounds."""
        shape = (self.n_joints, self.n_phases)
        if self.ideal:
            self.gain = np.zeros(shape)
            self.offset_a = np.zeros(shape)
        else:
            self.gain = rng.uniform(-1.0, 1.0, shape) * self.hall.gain_error * error_scale
            self.offset_a = rng.uniform(-1.0, 1.0, shape) * self.hall.offset_a * error_scale
        self._rms_state = np.zeros((self.n_joints, 1))
        self._gain_factor = self._per_sample(1.0 + self.gain)
        self._offset = self._per_sample(self.offset_a)
        self._cubic = 0.0 if self.ideal else self.hall.linearity_error / self.full_scale_a**2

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
        fs = self.full_scale_a
        x += rng.normal(0.0, self.hall.noise_rms_a, x.shape)
        n_spikes = int(rng.binomial(x.size, self._emi_probability))
        if n_spikes:
            where, height, sign = rng.random((3, n_spikes))
            lo, hi = self.adc.emi_min_fraction, self.adc.emi_max_fraction
            x.reshape(-1)[(where * x.size).astype(np.intp)] += (
                (lo + (hi - lo) * height) * fs * np.where(sign < 0.5, -1.0, 1.0)
            )
        np.clip(x, -fs, fs - self.lsb_a, out=x)
        np.rint(x * (1.0 / self.lsb_a), out=x)
        x *= self.lsb_a
        return x

    def measure(
        self, motor: MotorOutput, rng: np.random.Generator, faults: SensorFaultState | None = None
    ) -> np.ndarray:
        """Sensor samples (samples, channels) float32 from the motor currents at the sample instants."""
        if self.mode == "rms":
            rms = self._transduce(self._true_rms(motor, faults), None)
            return np.ascontiguousarray(self._digitise(rms, rng).T, dtype=np.float32)
        delayed = motor.theta_e_rad - motor.omega_e_rad_s * self._hall_delay_s
        dq = np.stack((motor.i_d_a, motor.i_q_a), axis=-1)
        samples = self._digitise(self._transduce(dq_to_abc(dq, delayed), faults), rng)
        if self.mode == "dq":
            samples = abc_to_dq(samples, motor.theta_e_rad)
        n = samples.shape[1]
        return np.ascontiguousarray(samples.transpose(1, 0, 2).reshape(n, -1), dtype=np.float32)

    def _true_rms(self, motor: MotorOutput, faults: SensorFaultState | None) -> np.ndarray:
        """True-RMS of phase a (joints, samples): a first-order mean-square converter.

        The phase current is a sinusoid of slowly varying amplitude, so the converter's output
        is its slow part (filtered at the sample rate) plus the residue of its 2·f_e ripple
        through the converter's response at 2·omega_e: exact at standstill, where the phase
        carries DC, and at constant speed. Sensor faults act on the phase line (a drift adds
        DC, a dropout reads zero).
        """
        tau = self.rms.averaging_time_constant_s
        theta = motor.theta_e_rad - motor.omega_e_rad_s * self._hall_delay_s
        i_d, i_q = motor.i_d_a, motor.i_q_a
        a = self._rms_pole
        slow, _ = lfilter(
            [1.0 - a], [1.0, -a], 0.5 * (i_d * i_d + i_q * i_q), axis=1, zi=a * self._rms_state
        )
        self._rms_state = slow[:, -1:].copy()
        # The ripple (i_d² - i_q²)/2·cos 2θ - i_d·i_q·sin 2θ through 1 / (1 + j·2ω·tau).
        x = 2.0 * tau * motor.omega_e_rad_s
        cos2, sin2 = np.cos(2.0 * theta), np.sin(2.0 * theta)
        lagged_cos, lagged_sin = cos2 + x * sin2, sin2 - x * cos2
        mean_square = slow + (
            0.5 * (i_d * i_d - i_q * i_q) * lagged_cos - i_d * i_q * lagged_sin
        ) / (1.0 + x * x)
        if faults is not None and faults.active:
            drift = faults.drift_a[:, 0:1]
            if np.any(drift != 0.0):
                x1 = tau * motor.omega_e_rad_s
                cos1, sin1 = np.cos(theta), np.sin(theta)
                mean = (i_d * (cos1 + x1 * sin1) - i_q * (sin1 - x1 * cos1)) / (1.0 + x1 * x1)
                mean_square = mean_square + 2.0 * drift * mean + drift * drift
            mean_square = np.where(faults.dropout[:, 0:1], 0.0, mean_square)
        return np.sqrt(np.maximum(mean_square, 0.0))
