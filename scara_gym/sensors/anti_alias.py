"""The analog anti-alias low-pass in front of the PLC's ADC (stage 5 of the signal chain).

A sampled channel folds every component above the Nyquist frequency f_s/2 down into the band
a model reads: at the study's 240 Hz, J1's phase current at full speed (about 405 Hz) shows as
a 75 Hz tone. A PLC's analog input therefore low-passes the signal before it converts. This
module describes that filter, a Butterworth low-pass (maximally flat, |H| <= 1 everywhere),
and gives its complex frequency response H(j·2πf).

The default, order 2 with its -3 dB cut-off at 0.4·f_s, passes the band a model uses
(-0.26 dB at 0.2·f_s) and attenuates a tone at Nyquist by 5.4 dB, one at f_s (which aliases
onto DC) by 16.0 dB, and J1's full-speed 405 Hz at 240 Hz by 25 dB
(:func:`attenuation_db` gives the figure for any tone).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from scara_gym._compiled import compiled
from scara_gym._validation import check_bool, check_int, check_real

#: Butterworth orders an analog input module's filter has (1 = RC, 2 = Sallen–Key, ...).
ORDER_RANGE = (1, 8)
#: The widest cut-off as a fraction of the ADC rate: ten times the rate is a wideband input
#: (a 2nd-order filter there changes a tone at Nyquist by < 0.001 dB); to model an input with
#: no filter, switch it off (``enabled=False``).
MAX_CUTOFF_FRACTION = 10.0
TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class AntiAliasParams:
    """A Butterworth low-pass between the Hall transducer and the ADC.

    :param order: the filter's order (poles), in [1, 8]; the roll-off is 20·order dB/decade.
    :param cutoff_fraction: the -3 dB cut-off as a fraction of the ADC rate f_s, in (0, 10];
        the default 0.4·f_s attenuates a tone at Nyquist (0.5·f_s) by 5.4 dB at order 2.
    :param enabled: ``False`` takes the filter out (the samples are those of an unfiltered
        input). ``ideal_sensor=True`` keeps the filter: like the RMS converter's averaging it
        is the instrument's physics, not an error.
    """

    order: int = 2
    cutoff_fraction: float = 0.4
    enabled: bool = True

    def __post_init__(self) -> None:
        check_int("AntiAliasParams.order", self.order, *ORDER_RANGE)
        check_real(
            "AntiAliasParams.cutoff_fraction",
            self.cutoff_fraction,
            0.0,
            MAX_CUTOFF_FRACTION,
            low_open=True,
        )
        check_bool("AntiAliasParams.enabled", self.enabled)

    def cutoff_hz(self, adc_rate_hz: float) -> float:
        """The -3 dB cut-off [Hz] at the ADC rate ``adc_rate_hz``."""
        return self.cutoff_fraction * adc_rate_hz

    def poles(self) -> np.ndarray:
        """The normalised poles p_k = exp(j·π·(2k + n - 1) / 2n), k = 1 … n (left half-plane,
        for a cut-off of 1 rad/s)."""
        n = self.order
        k = np.arange(1, n + 1)
        return np.exp(1j * np.pi * (2 * k + n - 1) / (2 * n))

    @cached_property
    def _denominator(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """1/H(j·u) = D_re(u²) + j·u·D_im(u²) (u the frequency over the cut-off): the real
        polynomials' coefficients, highest power first (Horner's order). Tuples: a compiled
        loop reads them without the reference counting that an array passed to a function
        costs on every sample."""
        poles = self.poles()
        coefficients = (np.poly(poles) / np.prod(-poles)).real[::-1]  # c_0 … c_n
        signs = (-1.0) ** (np.arange(self.order + 1) // 2)
        terms = coefficients * signs
        return tuple(terms[0::2][::-1].tolist()), tuple(terms[1::2][::-1].tolist())

    def response_terms(
        self, adc_rate_hz: float
    ) -> tuple[float, tuple[float, ...], tuple[float, ...]]:
        """What a compiled loop takes to evaluate 1/H per sample with
        :func:`inverse_response_at`: (1/ω_c [s/rad], D_re's and D_im's coefficients)."""
        return (1.0 / (TWO_PI * self.cutoff_hz(adc_rate_hz)), *self._denominator)


@compiled
def inverse_response_at(
    u: float, even: tuple[float, ...], odd: tuple[float, ...]
) -> tuple[float, float]:
    """1/H(j·u) = D_re(u²) + j·u·D_im(u²) at u = ω/ω_c, as (re, im), by Horner's rule: the
    filter's response at one sample, for the sensor bank's compiled loops."""
    u2 = u * u
    re = 0.0
    for c in even:
        re = re * u2 + c
    im = 0.0
    for c in odd:
        im = im * u2 + c
    return re, u * im


@compiled
def _inverse_responses(
    u: np.ndarray,
    even: tuple[float, ...],
    odd: tuple[float, ...],
    re: np.ndarray,
    im: np.ndarray,
) -> None:
    """:func:`inverse_response_at` over the flat arrays ``u`` into ``re`` and ``im``."""
    for i in range(u.size):
        re[i], im[i] = inverse_response_at(u[i], even, odd)


def inverse_response(
    params: AntiAliasParams, omega_rad_s: np.ndarray, adc_rate_hz: float
) -> tuple[np.ndarray, np.ndarray]:
    """Real and imaginary parts of 1/H(j·ω) at angular frequencies ``omega_rad_s`` [rad/s]
    (signed, any shape); (1, 0) with the filter off."""
    omega = np.asarray(omega_rad_s, dtype=float)
    if not params.enabled:
        return np.ones(omega.shape), np.zeros(omega.shape)
    scale, even, odd = params.response_terms(adc_rate_hz)
    re, im = np.empty(omega.shape), np.empty(omega.shape)
    _inverse_responses((omega * scale).reshape(-1), even, odd, re.reshape(-1), im.reshape(-1))
    return re, im


def frequency_response(
    params: AntiAliasParams, frequency_hz: np.ndarray | float, adc_rate_hz: float
) -> np.ndarray:
    """H(j·2πf) of the filter at ``frequency_hz`` (any shape; negative frequencies give the
    conjugate, as for any real filter); 1 where the filter is switched off.

    H(s) = Π_k (-p_k) / (s/ω_c - p_k) with ω_c = 2π·cutoff, so H(0) = 1 and
    |H(j·2πf)|² = 1 / (1 + (f / cutoff)^(2·order)).
    """
    re, im = inverse_response(params, TWO_PI * np.asarray(frequency_hz, dtype=float), adc_rate_hz)
    return 1.0 / (re + 1j * im)


def electrical_response(
    params: AntiAliasParams, omega_rad_s: np.ndarray, adc_rate_hz: float
) -> np.ndarray:
    """H(j·ω) for angular frequencies ``omega_rad_s`` [rad/s] (signed; the sensor bank's
    electrical speed)."""
    return frequency_response(params, np.asarray(omega_rad_s) / TWO_PI, adc_rate_hz)


def attenuation_db(params: AntiAliasParams, frequency_hz: float, adc_rate_hz: float) -> float:
    """The design attenuation [dB, >= 0] of a tone at ``frequency_hz``: -20·log10 |H|."""
    gain = abs(complex(frequency_response(params, frequency_hz, adc_rate_hz)))
    return float(-20.0 * np.log10(gain))
