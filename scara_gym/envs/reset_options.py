"""The reset options of ScaraCurrent-v0, read and checked before the episode is touched.

Each reader turns one option into what the environment applies, or raises a one-line
``ValueError`` that names the option (and the key or joint) and what it takes, so a bad
option never half-resets an episode or runs one silently wrong.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from scara_gym._validation import ParameterTypeError, check_choice, check_real
from scara_gym.faults.obstruction import MAX_OBSTRUCTION_PEAK_MULTIPLE, Obstruction, joint_index
from scara_gym.faults.sensor_faults import FAULT_KINDS, PHASE_NAMES, SensorFault
from scara_gym.faults.winding import WindingFault
from scara_gym.mechanics.robot import JOINT_NAMES, PAYLOAD_RANGE_KG
from scara_gym.motor.winding_faults import WINDING_FAULT_KINDS

OPTION_KEYS = (
    "scenario",
    "payload_kg",
    "speed",
    "obstruction",
    "wear",
    "demag",
    "sensor_fault",
    "winding_fault",
)
OBSTRUCTION_KINDS = ("reaction", "contact")
OBSTRUCTION_KEYS = ("kind", "joint", "magnitude", "onset_s", "duration_s")
#: The keys a reaction obstruction must give (``kind``, ``onset_s`` and ``duration_s`` have
#: defaults: reaction, 0 s, inf).
OBSTRUCTION_REQUIRED_KEYS = ("joint", "magnitude")
SENSOR_FAULT_KEYS = ("kind", "joint", "phase", "onset_s", "drift_rate_a_per_s")
JOINT_UNITS = ("N·m", "N·m", "N", "N·m")  # of a reaction obstruction on J1..J4
DEFAULT_DRIFT_RATE_A_PER_S = 0.01
WINDING_FAULT_KEYS = (
    "kind",
    "joint",
    "phase",
    "shorted_fraction",
    "fault_resistance_ohm",
    "onset_s",
)
#: The keys each kind of winding fault must give; ``phase`` ("a"), ``onset_s`` (0 s) and an
#: inter-turn short's ``fault_resistance_ohm`` have defaults.
WINDING_FAULT_REQUIRED_KEYS = {
    "inter_turn": ("joint", "shorted_fraction"),
    "open_phase": ("joint",),
}
#: The keys that describe an inter-turn short only; an open phase refuses them.
INTER_TURN_ONLY_KEYS = ("shorted_fraction", "fault_resistance_ohm")
DEFAULT_FAULT_RESISTANCE_OHM = 0.5  # R_f of a low-resistance short (turn insulation broken down)


def check_seed(seed: Any) -> int | None:
    """``seed`` for ``reset``: None or an integer >= 0 (a NumPy integer too)."""
    if seed is None:
        return None
    if isinstance(seed, bool | np.bool_) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be None or an integer >= 0, got {seed!r}")
    return int(seed)


def check_options(options: Any) -> dict[str, Any]:
    """The options as a dict, after checking they are a mapping of known option names."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ParameterTypeError(
            f"options must be a dict of reset options {OPTION_KEYS} or None, got "
            f"{type(options).__name__} {options!r}"
        )
    unknown = [k for k in options if k not in OPTION_KEYS]
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown!r}; valid options are {OPTION_KEYS}")
    return dict(options)


def _mapping(option: str, value: Any, example: str) -> Mapping:
    if not isinstance(value, Mapping):
        raise ParameterTypeError(
            f"{option} option must be a dict such as {example}, got {type(value).__name__} "
            f"{value!r}"
        )
    return value


def _no_other_keys(option: str, spec: Mapping, valid: tuple[str, ...]) -> None:
    unknown = [k for k in spec if k not in valid]
    if unknown:
        raise ValueError(f"unknown {option} keys {unknown!r}; valid: {', '.join(valid)}")


def read_payload(value: Any) -> float:
    """The ``payload_kg`` option [kg]."""
    return check_real("payload_kg", value, *PAYLOAD_RANGE_KG, unit="kg")


def read_speed(value: Any) -> float:
    """The ``speed`` option: the nominal speed setting, a fraction of maximum speed."""
    return check_real("speed", value, 0.0, 1.0, low_open=True, unit="(fraction of maximum speed)")


def read_obstruction(value: Any, limits: np.ndarray) -> Obstruction:
    """The ``obstruction`` option; ``limits`` (4,) are the largest magnitudes per joint. A
    reaction obstruction must name its ``joint`` and ``magnitude``; a contact needs neither."""
    spec = _mapping("obstruction", value, "{'joint': 'J2', 'magnitude': 3.0}")
    _no_other_keys("obstruction", spec, OBSTRUCTION_KEYS)
    kind = spec.get("kind", "reaction")
    if not isinstance(kind, str) or kind not in OBSTRUCTION_KINDS:
        raise ValueError(f"obstruction kind must be 'reaction' or 'contact', got {kind!r}")
    if kind == "reaction":  # a contact strikes with J1 and its force comes from the contact
        missing = [k for k in OBSTRUCTION_REQUIRED_KEYS if k not in spec]
        if missing:
            raise ValueError(
                f"a reaction obstruction needs {' and '.join(map(repr, missing))} (the joint "
                "it opposes and its force, N·m or N): e.g. {'joint': 'J2', 'magnitude': 3.0}"
            )
    j = joint_index(spec.get("joint", "J1"), "obstruction joint")
    magnitude = check_real("obstruction magnitude", spec.get("magnitude", 0.0), allow_inf=True)
    if not 0.0 <= magnitude <= limits[j]:
        raise ValueError(
            f"obstruction magnitude must be >= 0 and at most {limits[j]:.4g} {JOINT_UNITS[j]} on "
            f"{JOINT_NAMES[j]} ({MAX_OBSTRUCTION_PEAK_MULTIPLE:g} x the drive's peak force), got "
            f"{magnitude!r}"
        )
    onset = check_real("obstruction onset_s", spec.get("onset_s", 0.0), 0.0, unit="s")
    duration = check_real(
        "obstruction duration_s", spec.get("duration_s", np.inf), 0.0, allow_inf=True, unit="s"
    )
    return Obstruction(kind, j, magnitude, onset, onset + duration)


def read_joint_values(
    option: str, value: Any, high: float, high_open: bool, meaning: str = ""
) -> dict[int, float]:
    """A per-joint option such as ``wear`` (``{"J2": 0.5}``): joint index -> value in [0, high]."""
    spec = _mapping(option, value, "{'J2': 0.5} (joint name: value)")
    out = {}
    for name, v in spec.items():
        j = joint_index(name, f"{option} joint")
        out[j] = check_real(f"{option} of {name}", v, 0.0, high, high_open=high_open, unit=meaning)
    return out


def read_sensor_fault(value: Any, n_phases: int, sensor_mode: str) -> SensorFault:
    """The ``sensor_fault`` option, on a phase that ``sensor_mode`` (``n_phases``) observes."""
    spec = _mapping("sensor_fault", value, "{'kind': 'drift', 'joint': 'J1', 'phase': 'a'}")
    _no_other_keys("sensor_fault", spec, SENSOR_FAULT_KEYS)
    kind = spec.get("kind", "dropout")
    if not isinstance(kind, str) or kind not in FAULT_KINDS:
        raise ValueError(f"sensor_fault kind must be one of {FAULT_KINDS}, got {kind!r}")
    j = joint_index(spec.get("joint", "J1"), "sensor_fault joint")
    phases = PHASE_NAMES[:n_phases]
    phase = spec.get("phase", "a")
    if not isinstance(phase, str) or phase not in phases:
        raise ValueError(
            f"sensor_fault phase must be one of {phases} in sensor mode {sensor_mode!r}, got "
            f"{phase!r}"
        )
    onset = spec.get("onset_s", 0.0)
    rate = spec.get("drift_rate_a_per_s", DEFAULT_DRIFT_RATE_A_PER_S)
    for name, v in (("onset_s", onset), ("drift_rate_a_per_s", rate)):
        if check_real(f"sensor_fault {name}", v) < 0:
            raise ValueError(f"sensor_fault {name} must be finite and >= 0, got {v!r}")
    return SensorFault(kind, j, PHASE_NAMES.index(phase), float(onset), float(rate))


def read_winding_fault(value: Any) -> WindingFault:
    """The ``winding_fault`` option: ``{"kind": "inter_turn" | "open_phase", "joint": "J2",
    "phase": "a", "shorted_fraction": 0.05, "fault_resistance_ohm": 0.5, "onset_s": 0}``.

    ``kind`` and ``joint`` are required, ``phase`` defaults to "a" and ``onset_s`` to 0 s. An
    inter-turn short needs ``shorted_fraction`` in (0, 1); ``fault_resistance_ohm`` (>= 0,
    default :data:`DEFAULT_FAULT_RESISTANCE_OHM`) is optional. An open phase refuses both
    (rather than ignoring them, so a misspelt kind of fault never runs silently as another).
    """
    example = "{'kind': 'inter_turn', 'joint': 'J2', 'phase': 'a', 'shorted_fraction': 0.05}"
    spec = _mapping("winding_fault", value, example)
    _no_other_keys("winding_fault", spec, WINDING_FAULT_KEYS)
    kind = spec.get("kind")
    if not isinstance(kind, str) or kind not in WINDING_FAULT_KINDS:
        raise ValueError(f"winding_fault kind must be one of {WINDING_FAULT_KINDS}, got {kind!r}")
    if kind == "open_phase":
        given = [k for k in INTER_TURN_ONLY_KEYS if k in spec]
        if given:
            raise ValueError(
                f"winding_fault {' and '.join(given)} apply to an inter_turn fault only; an "
                "open_phase takes kind, joint, phase and onset_s"
            )
    missing = [k for k in WINDING_FAULT_REQUIRED_KEYS[kind] if k not in spec]
    if missing:
        raise ValueError(
            f"a winding_fault of kind {kind!r} needs {' and '.join(map(repr, missing))}: e.g. "
            f"{example}"
        )
    j = joint_index(spec["joint"], "winding_fault joint")
    phase = spec.get("phase", "a")
    if not isinstance(phase, str) or phase not in PHASE_NAMES:
        raise ValueError(f"winding_fault phase must be one of {PHASE_NAMES}, got {phase!r}")
    onset = check_real("winding_fault onset_s", spec.get("onset_s", 0.0), 0.0, unit="s")
    if kind == "open_phase":
        return WindingFault(kind, j, PHASE_NAMES.index(phase), start_s=onset)
    shorted = check_real(
        "winding_fault shorted_fraction",
        spec["shorted_fraction"],
        0.0,
        1.0,
        low_open=True,
        high_open=True,
        unit="(fraction of the phase's turns)",
    )
    resistance = check_real(
        "winding_fault fault_resistance_ohm",
        spec.get("fault_resistance_ohm", DEFAULT_FAULT_RESISTANCE_OHM),
        0.0,
        unit="ohm",
    )
    return WindingFault(kind, j, PHASE_NAMES.index(phase), shorted, resistance, onset)


def read_scenario(value: Any, scenarios: Mapping) -> str | None:
    """The ``scenario`` option: None or one of the study's state names."""
    return None if value is None else check_choice("scenario", value, tuple(scenarios))
