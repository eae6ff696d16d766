"""Names in a scara-pdm Rerun recording: its application id, timelines and entity paths.

The writer (:class:`~scara_gym.recording.RerunRecorder`) and the reader
(:func:`~scara_gym.recording.read_rrd`) share them, so a path is spelt in one place.
"""

from __future__ import annotations

APPLICATION_ID = "scara-pdm"
SIM_TIME = "sim_time"
STEP = "step"

WORLD = "world"
ROBOT = "world/robot"
SCENE = "world/scene"
OBSTACLE = "world/obstacle"
EVENTS = "events"
TRUE_STATE = "truth/state"
HEALTH = "truth/health"
STATE_PROBS = "estimator/state_probs"
ANOMALY_SCORE = "estimator/anomaly_score"
ACTION = "agent/action"
SPEED = "agent/speed"
DOWNTIME = "agent/maintenance_left_s"
REWARD_TERMS = "agent/reward_terms"
RETURN = "agent/return"
CYCLES = "agent/cycles_done"
REWARD_TERM_NAMES = ("throughput", "maintenance", "failure")


def joint_entity(joint: str, series: str) -> str:
    """Entity path of a joint's series: ``current/raw``, ``current/filtered``, ``current/rms``, ``torque``."""
    return f"joints/{joint}/{series}"


def joint_unit(joint: str) -> str:
    """What a joint's ``torque`` series holds: a force for the prismatic J3, else a torque."""
    return "force [N]" if joint == "J3" else "torque [N·m]"
