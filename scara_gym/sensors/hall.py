"""Hall-effect current transducers and the PLC's analogue input (stage 5 of the signal chain).

Figures of the two transducer classes the study compared (per phase line, 6 A nominal):

* Closed-loop (zero-flux) Hall, the default — LEM LTS 6-NP / LTSR 6-NP datasheet class:
  accuracy ±0.2 % of I_PN at 25 °C, linearity error < 0.1 %, bandwidth DC–200 kHz, measuring
  range about ±3.2 I_PN (±19.2 A); residual offset after the PLC's zero calibration about
  0.2 % of I_PN.
* Open-loop Hall — LEM HX / HO datasheet class: accuracy ±1 % of I_PN, linearity error ±0.5 %,
  bandwidth DC–50 kHz, offset about ±1 % of I_PN, output noise several times higher.

The PLC input is of the 12-bit class (e.g. a ±10 V analogue input module: 4096 codes over the
transducer's full range, one code ≈ 9.4 mA at ±19.2 A). Electromagnetic interference from the
drives' switching couples into the analogue lines as rare, large, one-sample spikes (by default
two per second per channel, 25–100 % of full scale): the pulses that the study's anti-pulse
filter removes.

The figures above are the transducer's own range. A channel whose full scale is matched to its
motor (the sensor bank's default, see :func:`~scara_gym.sensors.current_sensor.full_scales`)
is the same class wound for a smaller nominal current (an LTS 6-NP takes 1–3 primary turns for
I_PN = 6, 3 or 2 A): datasheets give offset and noise as fractions of I_PN, so a range k times
smaller has k times smaller absolute offset and noise; gain and linearity errors are relative
and stay.

:data:`ADC_RATE_PRESETS` names the sampling rates of the inputs the environment models.
"""

from __future__ import annotations

from dataclasses import dataclass

from scara_gym._validation import check_instance, check_int, check_real

#: Resolutions a PLC analogue input can have [bits] (12 and 16 are usual).
ADC_BITS_RANGE = (1, 32)


@dataclass(frozen=True)
class HallSensorParams:
    """One transducer class; errors are bounds from which each channel's error is drawn."""

    name: str = "closed_loop"
    nominal_current_rms_a: float = 6.0  # I_PN
    measuring_range_a: float = 19.2  # ± full scale mapped onto the ADC
    gain_error: float = 0.002  # |relative gain error| bound (accuracy)
    offset_a: float = 0.012  # |offset| bound
    linearity_error: float = 0.001  # cubic deviation at full scale, fraction of full scale
    noise_rms_a: float = 0.005  # white noise at the sampled output
    bandwidth_hz: float = 200e3  # -3 dB, first order

    def __post_init__(self) -> None:
        check_instance("HallSensorParams.name", self.name, str)
        for name in ("nominal_current_rms_a", "measuring_range_a", "bandwidth_hz"):
            check_real(f"HallSensorParams.{name}", getattr(self, name), 0.0, low_open=True)
        # a relative gain error of 1 or more would read zero or flip the sign
        check_real("HallSensorParams.gain_error", self.gain_error, 0.0, 1.0, high_open=True)
        for name in ("offset_a", "linearity_error", "noise_rms_a"):
            check_real(f"HallSensorParams.{name}", getattr(self, name), 0.0)


def closed_loop_hall() -> HallSensorParams:
    """Closed-loop (zero-flux) Hall transducer: the default and the study's choice."""
    return HallSensorParams()


def open_loop_hall() -> HallSensorParams:
    """Open-loop Hall transducer: cheaper, less accurate, less linear, lower bandwidth."""
    return HallSensorParams(
        name="open_loop",
        gain_error=0.01,
        offset_a=0.06,
        linearity_error=0.005,
        noise_rms_a=0.02,
        bandwidth_hz=50e3,
    )


HALL_PRESETS = {"closed_loop": closed_loop_hall, "open_loop": open_loop_hall}


@dataclass(frozen=True)
class ADCParams:
    """The PLC's analogue input: resolution and electromagnetic-interference impulses."""

    bits: int = 12
    emi_rate_per_s: float = 2.0  # spikes per channel per second
    emi_min_fraction: float = 0.25  # spike height bounds, fraction of full scale
    emi_max_fraction: float = 1.0

    def __post_init__(self) -> None:
        check_int("ADCParams.bits", self.bits, *ADC_BITS_RANGE)
        check_real("ADCParams.emi_rate_per_s", self.emi_rate_per_s, 0.0)
        check_real("ADCParams.emi_min_fraction", self.emi_min_fraction, 0.0)
        check_real("ADCParams.emi_max_fraction", self.emi_max_fraction, self.emi_min_fraction)


#: Sampling rates [Hz] by name (the environment's ``adc_rate`` takes a name too). Each needs a
#: ``physics_rate`` that is an integer multiple >= 2 of it:
#:
#: * ``"plc"``: 240 Hz, the study's PLC sampling (the default; physics 960 Hz, 4 x);
#: * ``"plc_fast"``: 1 kHz, a fast PLC analog input module (1 ms per conversion; physics
#:   e.g. 4 kHz);
#: * ``"drive"``: 16 kHz, a servo drive's current sampling, once per PWM period of a 16 kHz
#:   inverter (physics 32 kHz, 2 x, or more).
ADC_RATE_PRESETS = {"plc": 240.0, "plc_fast": 1000.0, "drive": 16000.0}


@dataclass(frozen=True)
class RMSTransducerParams:
    """A true-RMS converter on one phase line per joint (the ``"rms"`` sensor mode)."""

    averaging_time_constant_s: float = 0.05

    def __post_init__(self) -> None:
        check_real(
            "RMSTransducerParams.averaging_time_constant_s",
            self.averaging_time_constant_s,
            0.0,
            low_open=True,
            unit="s",
        )
