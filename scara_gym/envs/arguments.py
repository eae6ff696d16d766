"""The constructor arguments of ScaraCurrent-v0, checked before anything is built.

A wrong kind, a non-finite number or one out of range raises a one-line ``ValueError`` (a
``TypeError`` too for a wrong kind) that names the argument and its valid range, instead of a
traceback from deep inside the chain or a silently wrong episode.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scara_gym._validation import (
    ParameterTypeError,
    check_bool,
    check_choice,
    check_instance,
    check_real,
)
from scara_gym.envs.maintenance import MaintenanceConfig, RewardWeights
from scara_gym.envs.randomization import RandomizationRanges
from scara_gym.faults.config import FaultConfig
from scara_gym.mechanics.robot import PAYLOAD_RANGE_KG, RobotParams
from scara_gym.program.cycle import ProgramParams
from scara_gym.sensors.current_sensor import SENSOR_MODES
from scara_gym.sensors.hall import HALL_PRESETS, ADCParams, HallSensorParams
from scara_gym.servo.drive_loops import ServoParams

#: The longest decision period [s]: an hour between the agent's decisions.
MAX_DECISION_PERIOD_S = 3600.0
#: The fastest current sampling [Hz]: a PLC's fast analog input or a drive's current ADC.
MAX_ADC_RATE_HZ = 100e3
#: The fastest physics (drive loop) rate [Hz]: twice the fastest ADC, the least decimation.
MAX_PHYSICS_RATE_HZ = 2 * MAX_ADC_RATE_HZ
#: The most physics steps one decision period may take (``decision_period * physics_rate``):
#: an hour at the default 960 Hz fits (one step then takes about a minute and 2.5 GB).
MAX_PHYSICS_STEPS_PER_PERIOD = 4_000_000


def check_arguments(
    *,
    sensor_mode: Any,
    adc_rate: Any,
    physics_rate: Any,
    decision_period: Any,
    payload_kg: Any,
    randomize: Any,
    ideal_sensor: Any,
    sensor: Any,
    faults: Any,
    maintenance: Any,
    reward: Any,
    program: Any,
    robot: Any,
    servo: Any,
    adc: Any,
    randomization: Any,
    command_observation: Any,
    render_mode: Any,
    render_modes: tuple[str, ...],
) -> tuple[HallSensorParams, FaultConfig | bool | None]:
    """Check every argument (the image size and camera need the model: the environment checks
    those); returns the sensor's parameters (a preset name resolved) and ``faults`` as a bool,
    None or a :class:`FaultConfig`."""
    check_choice("sensor_mode", sensor_mode, SENSOR_MODES)
    for name, value, high, unit in (
        ("adc_rate", adc_rate, MAX_ADC_RATE_HZ, "Hz"),
        ("physics_rate", physics_rate, MAX_PHYSICS_RATE_HZ, "Hz"),
        ("decision_period", decision_period, MAX_DECISION_PERIOD_S, "s"),
    ):
        check_real(name, value, 0.0, high, low_open=True, unit=unit)
    decimation = physics_rate / adc_rate
    if (
        not np.isfinite(decimation)
        or abs(decimation - round(decimation)) > 1e-9
        or round(decimation) < 2
    ):
        raise ValueError(
            f"physics_rate must be an integer multiple (>= 2) of adc_rate, got {physics_rate} / {adc_rate}"
        )
    samples = decision_period * adc_rate
    if abs(samples - round(samples)) > 1e-9 or round(samples) < 1:
        raise ValueError(
            f"decision_period * adc_rate must be a whole number of samples (>= 1), got {samples}"
        )
    physics_steps = round(samples) * round(decimation)
    if physics_steps > MAX_PHYSICS_STEPS_PER_PERIOD:
        raise ValueError(
            f"decision_period * physics_rate must be at most {MAX_PHYSICS_STEPS_PER_PERIOD:,} "
            f"physics steps per decision period, got {decision_period} s x {physics_rate} Hz = "
            f"{physics_steps:,}"
        )
    check_real("payload_kg", payload_kg, *PAYLOAD_RANGE_KG, unit="kg")
    for name, value in (
        ("randomize", randomize),
        ("ideal_sensor", ideal_sensor),
        ("command_observation", command_observation),
    ):
        check_bool(name, value)
    if render_mode is not None and (
        not isinstance(render_mode, str) or render_mode not in render_modes
    ):
        raise ValueError(f"render_mode must be one of {render_modes} or None, got {render_mode!r}")
    if isinstance(sensor, str) and sensor in HALL_PRESETS:
        sensor = HALL_PRESETS[sensor]()
    elif not isinstance(sensor, HallSensorParams):
        raise ValueError(
            f"sensor must be one of {tuple(HALL_PRESETS)} or a HallSensorParams, got {sensor!r}"
        )
    if isinstance(faults, bool | np.bool_):
        faults = bool(faults)
    elif faults is not None and not isinstance(faults, FaultConfig):
        raise ParameterTypeError(
            f"faults must be True (the default FaultConfig), False or None (no faults) or a "
            f"FaultConfig, got {type(faults).__name__} {faults!r}"
        )
    for name, value, kind in (
        ("maintenance", maintenance, MaintenanceConfig),
        ("reward", reward, RewardWeights),
        ("program", program, ProgramParams),
        ("robot", robot, RobotParams),
        ("servo", servo, ServoParams),
        ("adc", adc, ADCParams),
        ("randomization", randomization, RandomizationRanges),
    ):
        check_instance(name, value, kind, optional=True)
    return sensor, faults
