"""The ``events`` log: episode start and end, obstructions, maintenance, sensor faults, failure.

:func:`period_events` compares what a decision period reports with what the episode
remembers and returns the entries for what changed, each at the period's start (a failure at
its end) with a Rerun text-log level.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple


class Event(NamedTuple):
    """One entry of the event log: when [s of sim time], what, and its level (``INFO`` ... ``CRITICAL``)."""

    t_s: float
    text: str
    level: str


@dataclass
class Episode:
    """What the recorder remembers between the periods of one episode (times in s of sim time)."""

    number: int
    offset_s: float
    state: str | None = None
    obstruction: bool = False
    sensor_fault: bool = False
    episode_return: float = 0.0
    end_s: float = 0.0
    ended: bool = False


def contact_active(info: dict[str, Any]) -> bool:
    """Whether a contact obstruction (the workspace obstacle) is in place this period."""
    obstruction = info.get("obstruction") or {}
    return bool(obstruction.get("active", False)) and obstruction.get("kind") == "contact"


def start_text(number: int, seed: int | None, sensor_mode: str, info: dict, options: Any) -> str:
    """The entry of an episode's start."""
    return (
        f"episode {number} starts: seed {seed}, sensor mode {sensor_mode!r}, "
        f"payload {info.get('payload_kg', float('nan')):.2f} kg"
        + (f", options {options}" if options else "")
    )


def end_text(ep: Episode, steps: int, why: str) -> str:
    """The entry of an episode's end, ``steps`` steps into the recording."""
    return f"episode {ep.number} ends after {steps} steps: {why}, return {ep.episode_return:.4g}"


def period_events(
    ep: Episode, info: dict[str, Any], t0: float, t1: float, state: str, downtime_s: float
) -> list[Event]:
    """The entries of the period from ``t0`` to ``t1`` [s]; updates what ``ep`` remembers.

    ``state``: the true state of the period; ``downtime_s``: how long a maintenance stops the robot.
    """
    events = []
    obstruction = info.get("obstruction") or {}
    active = bool(obstruction.get("active", False))
    if active and not ep.obstruction:
        if obstruction.get("kind") == "contact":
            text = "obstruction on: contact with the obstacle on the transfer path"
        else:
            unit = "N" if obstruction.get("joint") == "J3" else "N·m"
            text = (
                f"obstruction on: {obstruction.get('kind')} on {obstruction.get('joint')}, "
                f"{obstruction.get('magnitude', 0.0):.3g} {unit}"
            )
        events.append(Event(t0, text, "WARN"))
    elif ep.obstruction and not active:
        events.append(Event(t0, "obstruction cleared", "INFO"))
    ep.obstruction = active

    fault = info.get("sensor_fault")
    if fault and not ep.sensor_fault:
        events.append(
            Event(
                t0,
                f"sensor fault: {fault.get('kind')} on {fault.get('joint')} phase {fault.get('phase')}",
                "WARN",
            )
        )
    elif ep.sensor_fault and not fault:
        events.append(Event(t0, "sensor fault cleared", "INFO"))
    ep.sensor_fault = bool(fault)

    event = info.get("event")
    if event == "maintenance":
        events.append(
            Event(t0, f"maintenance started: the robot stops for {downtime_s:g} s", "WARN")
        )
    elif event == "false_alarm":
        events.append(Event(t0, "false alarm: maintenance of a healthy robot", "ERROR"))
    elif event == "maintenance_called":
        lead = info.get("maintenance_call_s", 0.0)
        events.append(
            Event(t0, f"maintenance called: the technician arrives in {lead:g} s", "WARN")
        )
    if state != ep.state:
        if ep.state is not None:
            events.append(Event(t0, f"state: {ep.state} -> {state}", "INFO"))
        ep.state = state
    if info.get("failure_reason"):
        events.append(Event(t1, f"failure: {info['failure_reason']}", "CRITICAL"))
    return events
