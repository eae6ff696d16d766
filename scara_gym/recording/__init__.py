"""Rerun recordings of ScaraCurrent-v0 episodes: the moving robot, its currents, truth and beliefs.

:class:`RerunRecorder` wraps the environment and logs every decision period to a Rerun
recording on two timelines, ``sim_time`` (simulated seconds, a duration) and ``step`` (a
sequence: the reset period is step 0 of the first episode; later episodes continue both
timelines where the previous one ended):

* ``world/robot/<body>``: the robot's geoms and poses, ``world/scene`` the floor and tables,
  ``world/obstacle`` the workspace obstacle during a contact obstruction (:mod:`.geometry`);
* ``joints/<J>/current/{raw,filtered,rms}`` and ``joints/<J>/torque`` (:mod:`.currents`);
* ``truth/state/<label>`` (1 while the true state is ``label``), ``truth/health`` (wear);
  ``estimator/state_probs/<label>``, ``estimator/anomaly_score`` (:mod:`.beliefs`);
* ``agent/action``, ``agent/speed``, ``agent/maintenance_left_s``, ``agent/reward_terms``,
  ``agent/return``, ``agent/cycles_done``;
* ``events``: episode start and end, obstructions, maintenance, faults, failure (:mod:`.events`).

Rows go out in batches (:mod:`.series`) with a viewer layout (:mod:`.blueprint`) to a
``.rrd`` file written under a partial name until it is complete, or a viewer (:mod:`.sinks`);
:func:`read_rrd` and :func:`describe_rrd` read a file back (:mod:`.reader`). Rerun is an
optional extra, imported only when a recorder is built or a file is read.
"""

from scara_gym.recording.config import RecorderConfig
from scara_gym.recording.entities import (
    ACTION,
    ANOMALY_SCORE,
    APPLICATION_ID,
    CYCLES,
    DOWNTIME,
    EVENTS,
    HEALTH,
    OBSTACLE,
    RETURN,
    REWARD_TERM_NAMES,
    REWARD_TERMS,
    ROBOT,
    SCENE,
    SIM_TIME,
    SPEED,
    STATE_PROBS,
    STEP,
    TRUE_STATE,
    WORLD,
    joint_entity,
)
from scara_gym.recording.reader import RrdContents, describe_rrd, read_rrd
from scara_gym.recording.recorder import RerunRecorder
from scara_gym.recording.sinks import (
    DEFAULT_VIEWER_URL,
    PARTIAL_SUFFIX,
    VIEWER_URL_SCHEMES,
    partial_path,
)

__all__ = [
    "ACTION",
    "ANOMALY_SCORE",
    "APPLICATION_ID",
    "CYCLES",
    "DEFAULT_VIEWER_URL",
    "DOWNTIME",
    "EVENTS",
    "HEALTH",
    "OBSTACLE",
    "PARTIAL_SUFFIX",
    "RETURN",
    "REWARD_TERMS",
    "REWARD_TERM_NAMES",
    "ROBOT",
    "SCENE",
    "SIM_TIME",
    "SPEED",
    "STATE_PROBS",
    "STEP",
    "TRUE_STATE",
    "VIEWER_URL_SCHEMES",
    "WORLD",
    "RecorderConfig",
    "RerunRecorder",
    "RrdContents",
    "describe_rrd",
    "joint_entity",
    "partial_path",
    "read_rrd",
]
