"""The constructor arguments of ScaraCurrent-v0, checked before anything is built.

A wrong kind, a non-finite number or one out of range raises a one-line ``ValueError`` (a
``TypeError`` too for a wrong kind) that names the argument and its valid range, instead of a
traceback from deep inside the chain or a silently wrong episode.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

import numpy as np

from scara_gym._validation import (
    ParameterTypeError,
    check_bool,
    check_choice,
    check_instance,
    check_real,
    check_sequence,
)
from scara_gym.envs.maintenance import MaintenanceConfig, RewardWeights
from scara_gym.envs.randomization import RandomizationRanges
from scara_gym.faults.config import FaultConfig
from scara_gym.mechanics.robot import PAYLOAD_RANGE_KG, RobotParams
from scara_gym.program.cycle import ProgramParams
from scara_gym.sensors.anti_alias import AntiAliasParams
from scara_gym.sensors.current_sensor import SENSOR_MODES, SENSOR_RANGES
from scara_gym.sensors.hall import ADC_RATE_PRESETS, HALL_PRESETS, ADCParams, HallSensorParams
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
#: Joints whose sensors ``sensor_range`` sets, one full scale each.
N_SENSOR_RANGES = 4


def resolve_adc_rate(adc_rate: Any) -> Any:
    """``adc_rate`` with a preset name of :data:`~scara_gym.sensors.hall.ADC_RATE_PRESETS`
    replaced by its rate [Hz]; a number is returned as given (:func:`check_arguments` checks
    it), any other string raises a ``ValueError`` naming the presets."""
    if isinstance(adc_rate, str):
        if adc_rate not in ADC_RATE_PRESETS:
            rates = ", ".join(f"{k}: {v:g} Hz" for k, v in ADC_RATE_PRESETS.items())
            raise ValueError(
                f"adc_rate must be a rate in (0, {MAX_ADC_RATE_HZ:g}] Hz or one of the presets "
                f"{tuple(ADC_RATE_PRESETS)} ({rates}), got {adc_rate!r}"
            )
        return ADC_RATE_PRESETS[adc_rate]
    return adc_rate


def check_sensor_range(sensor_range: Any) -> str | tuple[float, ...]:
    """``sensor_range``: one of :data:`~scara_gym.sensors.current_sensor.SENSOR_RANGES` or one
    finite full scale > 0 A per joint (a tuple, list or 1-D array)."""
    if isinstance(sensor_range, str):
        if sensor_range not in SENSOR_RANGES:
            raise ValueError(
                f"sensor_range must be one of {SENSOR_RANGES} or a sequence of "
                f"{N_SENSOR_RANGES} full scales > 0 A (one per joint), got {sensor_range!r}"
            )
        return sensor_range
    if isinstance(sensor_range, np.ndarray) and sensor_range.ndim == 1:
        sensor_range = sensor_range.tolist()
    return check_sequence(
        "sensor_range",
        sensor_range,
        N_SENSOR_RANGES,
        0.0,
        low_open=True,
        what=f"full scales in A, one per joint; or one of {SENSOR_RANGES}",
    )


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
    sensor_range: Any = "matched",
    anti_alias: Any = None,
) -> tuple[HallSensorParams, FaultConfig | bool | None, MaintenanceConfig | None]:
    """Check every argument (the image size and camera need the model: the environment checks
    those); returns the sensor's parameters (a preset name resolved), ``faults`` as a bool,
    None or a :class:`FaultConfig`, and ``maintenance`` as a :class:`MaintenanceConfig` or None. ``adc_rate`` may be a preset name (see
    :func:`resolve_adc_rate`, which the environment applies first)."""
    check_choice("sensor_mode", sensor_mode, SENSOR_MODES)
    adc_rate = resolve_adc_rate(adc_rate)
    check_sensor_range(sensor_range)
    check_instance("anti_alias", anti_alias, AntiAliasParams, optional=True)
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
        ("reward", reward, RewardWeights),
        ("program", program, ProgramParams),
        ("robot", robot, RobotParams),
        ("servo", servo, ServoParams),
        ("adc", adc, ADCParams),
        ("randomization", randomization, RandomizationRanges),
    ):
        check_instance(name, value, kind, optional=True)
    return sensor, faults, maintenance_config(maintenance)


def maintenance_config(value: Any) -> MaintenanceConfig | None:
    """The ``maintenance`` argument as a :class:`MaintenanceConfig` (None stays None): a
    mapping of its fields (from a TOML or JSON config: ``{"lead_time_s": 0}``) is accepted."""
    if value is None or isinstance(value, MaintenanceConfig):
        return value
    if isinstance(value, dict):
        names = {f.name for f in fields(MaintenanceConfig)}
        unknown = sorted(set(value) - names)
        if unknown:
            raise ValueError(
                f"maintenance has no field {', '.join(map(repr, unknown))}; its fields are "
                f"{', '.join(sorted(names))}"
            )
        return MaintenanceConfig(**value)
    raise ParameterTypeError(
        f"maintenance must be a MaintenanceConfig, a dict of its fields or None, got "
        f"{type(value).__name__} {value!r}"
    )
