"""Policies named on the command line: a baseline by name, or (later) a trained-policy file.

``resolve_policy("fixed_interval", env)`` gives the baseline with its default parameter;
``NAME:VALUE`` sets the parameter (``fixed_interval:100``, ``rms_threshold:1.5``,
``oracle:0.8``).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the baselines (and the simulator) load only when a policy is resolved
    import gymnasium as gym

    from agents.baselines import Policy

DEFAULT_FIXED_INTERVAL_STEPS = 150
DEFAULT_RMS_THRESHOLD = 1.5  # ratio to the joint's own reference level
DEFAULT_ORACLE_THRESHOLD = 0.9  # wear in [0, 1]
BASELINE_NAMES: tuple[str, ...] = (
    "run_to_failure",
    "always_slow",
    "fixed_interval",
    "rms_threshold",
    "oracle",
)


def _baselines(env: gym.Env) -> dict[str, tuple[Callable[..., Policy], Any, type]]:
    """Per name: how to build it from its parameter (to act in ``env``), the default parameter
    (None: none), its type."""
    from agents.baselines import ConstantAction, CurrentRMSThreshold, FixedInterval, Oracle
    from scara_gym.envs.maintenance import ACTION_NOMINAL, ACTION_SLOW  # not at --help: see top

    return {
        "run_to_failure": (lambda: ConstantAction(ACTION_NOMINAL), None, int),
        "always_slow": (lambda: ConstantAction(ACTION_SLOW), None, int),
        "fixed_interval": (FixedInterval, DEFAULT_FIXED_INTERVAL_STEPS, int),
        "rms_threshold": (CurrentRMSThreshold, DEFAULT_RMS_THRESHOLD, float),
        "oracle": (lambda t: Oracle.for_env(t, env), DEFAULT_ORACLE_THRESHOLD, float),
    }


def resolve_policy(spec: str, env: gym.Env) -> Policy:
    """The policy ``spec`` names: ``NAME``, ``NAME:VALUE`` or the path of a trained-policy file.

    ``env`` is the environment the policy will act in (a trained policy is checked against it).
    """
    if not isinstance(spec, str) or not spec:
        raise ValueError(f"policy must be one of {BASELINE_NAMES} or a file path, got {spec!r}")
    name, sep, value = spec.partition(":")
    if name in BASELINE_NAMES:
        build, default, kind = _baselines(env)[name]
        if not sep:
            return build() if default is None else build(default)
        if default is None:
            raise ValueError(f"policy {name!r} takes no parameter, got {spec!r}")
        try:
            parameter = kind(value)
        except ValueError:
            raise ValueError(
                f"policy {spec!r}: the parameter of {name!r} must be {'an integer' if kind is int else 'a number'}, got {value!r}"
            ) from None
        return build(parameter)
    path = Path(spec)
    if not path.is_file():
        raise ValueError(
            f"policy {spec!r} is not a known policy name ({', '.join(BASELINE_NAMES)}, "
            f"optionally NAME:VALUE), and no trained-policy file at {spec}"
        )
    from agents.agent_io import load_policy  # SB3 and torch load only for a trained policy

    return load_policy(path, env)
