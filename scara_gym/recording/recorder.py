"""RerunRecorder: a gymnasium wrapper that records ScaraCurrent-v0 episodes for the Rerun viewer.

It composes the parts of this package: the robot geometry and poses (:mod:`.geometry`), the
joints' current series (:mod:`.currents`), the estimator's beliefs (:mod:`.beliefs`), the
event log (:mod:`.events`), the batched rows (:mod:`.series`), the layout
(:mod:`.blueprint`) and the output file or viewer (:mod:`.sinks`); the truth and agent series
are filled here.
"""

from __future__ import annotations

import os
import uuid
import warnings
import weakref
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from scara_gym.envs.maintenance import ACTION_MEANINGS
from scara_gym.envs.scara_current import SCENARIOS, STATE_LABELS, ScaraCurrentEnv
from scara_gym.faults.obstruction import JOINT_NAMES
from scara_gym.recording.beliefs import EstimatorBeliefs
from scara_gym.recording.blueprint import build_blueprint
from scara_gym.recording.config import RecorderConfig
from scara_gym.recording.currents import JointCurrents
from scara_gym.recording.entities import (
    ACTION,
    APPLICATION_ID,
    CYCLES,
    DOWNTIME,
    EVENTS,
    HEALTH,
    RETURN,
    REWARD_TERM_NAMES,
    REWARD_TERMS,
    SIM_TIME,
    SPEED,
    STEP,
    TRUE_STATE,
    WORLD,
)
from scara_gym.recording.events import (
    Episode,
    contact_active,
    end_text,
    period_events,
    start_text,
)
from scara_gym.recording.geometry import RobotGeometry
from scara_gym.recording.sdk import import_rerun
from scara_gym.recording.series import SeriesRows, ns
from scara_gym.recording.sinks import OutputFile, check_viewer_url

# Fixed namespace of the recording ids derived from a seed (uuid5: same seed, same id).
_RECORDING_NAMESPACE = uuid.UUID("5c0a7a9e-3d1b-4f0e-9a54-7d2f4c1b9e60")
REWARD_TERM_COLORS = [(90, 185, 90), (225, 150, 40), (230, 60, 60)]
STATE_LINE_WIDTH = 2.0
HEALTH_LINE_WIDTH = 2.0


class RerunRecorder(gym.Wrapper):
    """Records the wrapped ScaraCurrent-v0 episodes to a ``.rrd`` file and/or a running viewer.

    Every decision period goes out on two timelines, ``sim_time`` (simulated seconds) and
    ``step`` (the reset period is step 0; later episodes continue both timelines). What the
    agent chose and what was true during a period is logged at its start, what it produced
    (health, reward, estimator output, a failure) at its end. Rerun is imported here, when a
    recorder is built.

    ``path``: the ``.rrd`` file. It is written as ``FILE.partial.rrd`` next to it
    (:attr:`partial_path`) and renamed onto ``path`` by :meth:`close`, so an existing complete
    recording is never replaced by a partial one; an unwritable path fails here, before any
    episode runs. Leaving a ``with`` block by an exception (Ctrl-C included) or
    ``close(complete=False)`` ends the recording but keeps its partial name; a killed process
    (``kill -9``) leaves the partial name too. ``connect``: a viewer URL to stream to, e.g.
    :data:`DEFAULT_VIEWER_URL`; nothing listens on a port. ``recording_id``: by default derived
    from ``recording_name`` and the first ``reset`` seed, so the same seed writes the same data.
    ``current_filter(samples, n)``: the filter of the ``current/filtered`` series (none: no
    such series). Put estimator wrappers inside the recorder so their ``state_probs`` reach it.
    """

    def __init__(
        self,
        env: gym.Env,
        path: str | os.PathLike | None = None,
        *,
        connect: str | None = None,
        config: RecorderConfig | None = None,
        recording_id: str | None = None,
        recording_name: str | None = None,
        current_filter: Callable[[np.ndarray, int], np.ndarray] | None = None,
    ) -> None:
        super().__init__(env)
        if not isinstance(env.unwrapped, ScaraCurrentEnv):
            raise ValueError(
                f"env must wrap ScaraCurrent-v0 (a ScaraCurrentEnv), got {type(env.unwrapped).__name__}"
            )
        if path is None and connect is None:
            raise ValueError("give path (a .rrd file), connect (a viewer URL) or both")
        self.config = config or RecorderConfig()
        if not isinstance(self.config, RecorderConfig):
            raise ValueError(f"config must be a RecorderConfig, got {type(self.config).__name__}")
        base: ScaraCurrentEnv = env.unwrapped
        if self.config.pose_rate_hz > base.adc_rate:
            raise ValueError(
                f"config.pose_rate_hz must be <= the ADC rate {base.adc_rate} Hz, got {self.config.pose_rate_hz}"
            )
        self._currents = JointCurrents(
            base.channel_names, self.config.block_samples, current_filter
        )
        self._rr, self._rrb = import_rerun()
        self.url = check_viewer_url(connect) if connect is not None else None
        self._out: OutputFile | None = None
        if path is not None:
            self._out = OutputFile(path)
            # A recorder dropped before it recorded anything leaves no file behind.
            self._cleanup = weakref.finalize(self, self._out.abandon)
        self.recording_id = recording_id
        self.recording_name = recording_name
        self._rec: Any = None
        self._rows: SeriesRows | None = None
        self._closed = False
        self._episode: Episode | None = None
        self._step = -1

        self._base = base
        self._period = base.decision_period
        pose_stride = max(1, int(round(base.adc_rate / self.config.pose_rate_hz)))
        self._geometry = RobotGeometry(base.model, pose_stride)
        self._beliefs = EstimatorBeliefs(env)
        self._obstacle_shown = False

    @property
    def path(self) -> Path | None:
        """The ``.rrd`` file the recording is renamed onto when it is complete (None: viewer only)."""
        return self._out.path if self._out is not None else None

    @property
    def partial_path(self) -> Path | None:
        """The file's name while it is written, and after an interruption (``FILE.partial.rrd``)."""
        return self._out.partial if self._out is not None else None

    # ------------------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if self._closed:
            raise RuntimeError("the recorder is closed; build a new one to record more")
        obs, info = self.env.reset(seed=seed, options=options)
        if self._rec is None:
            self._start(seed)
        previous = self._episode
        if previous is not None and not previous.ended:
            self._end_episode("reset before the episode ended")
        number = 1 if previous is None else previous.number + 1
        offset = 0.0 if previous is None else previous.end_s
        self._episode = Episode(number, offset)
        self._step += 1
        t0 = offset + info["sim_time_s"] - self._period
        self._event(t0, start_text(number, seed, self._base.sensor_mode, info, options), "INFO")
        self._record_period(obs, info, action=None, reward=0.0)
        return obs, info

    def step(self, action):
        if self._rec is None or self._episode is None:
            raise RuntimeError("call reset() before step()")
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._step += 1
        self._record_period(obs, info, action=int(action), reward=float(reward))
        if (terminated or truncated) and not self._episode.ended:
            reason = info.get("failure_reason")
            self._end_episode(f"failure {reason}" if terminated and reason else "time limit")
        elif (self._step + 1) % self.config.flush_every_steps == 0:
            self._rows.send()
        return obs, reward, terminated, truncated, info

    def flush(self, timeout_s: float = 10.0) -> None:
        """Send the rows gathered so far and wait (at most ``timeout_s``) until the sinks have them."""
        if self._rec is not None:
            self._rows.send()
            self._rec.flush(timeout_sec=timeout_s)

    def close(self, *, complete: bool = True) -> None:
        """Send what is left and finish the file; then close the env.

        ``complete``: rename the file onto :attr:`path`; False (an interrupted run): end the
        recording but leave it at :attr:`partial_path`, and ``path`` as it was.
        """
        try:
            if not self._closed:
                self._closed = True
                self._finish(complete)
        finally:
            super().close()

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> bool:
        """Close; a block left by an exception keeps the recording under its partial name."""
        self.close(complete=exc_type is None)
        return False

    # ------------------------------------------------------------------------- set-up
    def _start(self, seed: int | None) -> None:
        rr = self._rr
        if self.recording_name is None:
            self.recording_name = f"ScaraCurrent-v0 seed {seed} ({self._base.sensor_mode})"
        if self.recording_id is None:  # same name and seed, same id; other policies get their own
            self.recording_id = (
                str(uuid.uuid5(_RECORDING_NAMESPACE, f"{self.recording_name}/seed={seed}"))
                if seed is not None
                else str(uuid.uuid4())
            )
        rec = rr.RecordingStream(
            APPLICATION_ID, recording_id=self.recording_id, send_properties=False
        )
        # Held at once, so that an interrupt from here on still closes the file properly.
        self._rec, self._rows = rec, SeriesRows(rec, rr)
        # No wall-clock time in the data: the same seed writes the same rows.
        rec.set_log_time_enabled(False)
        rec.set_log_tick_enabled(False)
        sinks = []
        if self._out is not None:
            self._out.started = True
            sinks.append(rr.FileSink(self._out.partial))
        if self.url is not None:
            sinks.append(rr.GrpcSink(self.url))
        rec.set_sinks(*sinks, default_blueprint=build_blueprint(self._rrb))
        rec.send_recording_name(self.recording_name)
        self._log_static()

    def _log_static(self) -> None:
        rr, rec, rows = self._rr, self._rec, self._rows
        rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._geometry.log_static(rec, rr, rows)
        self._currents.style(rows)
        rows.style(HEALTH, JOINT_NAMES, None, HEALTH_LINE_WIDTH)
        rows.style(REWARD_TERMS, REWARD_TERM_NAMES, REWARD_TERM_COLORS)
        for entity, name in (
            (ACTION, "action: " + ", ".join(f"{i} {m}" for i, m in enumerate(ACTION_MEANINGS))),
            (SPEED, "speed [fraction of max]"),
            (DOWNTIME, "maintenance left [s]"),
            (RETURN, "return"),
            (CYCLES, "cycles done"),
        ):
            rows.style(entity, [name], None)

    # ------------------------------------------------------------------------- per period
    def _record_period(self, obs: dict, info: dict, action: int | None, reward: float) -> None:
        ep, k, rows = self._episode, self._step, self._rows
        t1 = ep.offset_s + float(info["sim_time_s"])
        t0 = t1 - self._period
        ep.end_s = t1
        start, end = ns([t0]), ns([t1])
        times = ns(ep.offset_s + np.asarray(info["sample_times_s"]))
        self._currents.add(rows, times, k, obs["currents"], info["joint_torque"])
        self._geometry.add_poses(rows, times, k, np.asarray(info["joint_position"]))

        if action is not None:
            rows[ACTION].add(start, k, [action])
        rows[SPEED].add(start, k, np.array(obs["speed"], dtype=np.float64).reshape(1))
        rows[DOWNTIME].add(end, k, np.array(obs["maintenance"], dtype=np.float64).reshape(1))
        state = str(info["state"])
        labels = tuple(SCENARIOS) if state in SCENARIOS else STATE_LABELS
        for label in labels:
            entity = f"{TRUE_STATE}/{label}"
            if entity not in rows:
                rows.style(entity, [label], None, STATE_LINE_WIDTH)
            rows[entity].add(start, k, [float(state == label)])
        rows[HEALTH].add(end, k, np.array(info["health"], dtype=np.float64).reshape(1, -1))
        terms = info.get("reward_terms", {})
        rows[REWARD_TERMS].add(
            end, k, np.array([[terms.get(name, 0.0) for name in REWARD_TERM_NAMES]])
        )
        ep.episode_return += reward
        rows[RETURN].add(end, k, [ep.episode_return])
        rows[CYCLES].add(end, k, [float(info["cycles_done"])])
        self._beliefs.add(rows, obs, end, k)

        downtime_s = self._base.maintenance_config.downtime_s
        for event in period_events(ep, info, t0, t1, state, downtime_s):
            self._event(*event)
        contact = contact_active(info)
        if contact != self._obstacle_shown:
            self._set_time(t0)
            self._geometry.log_obstacle(self._rec, self._rr, self._base.data, contact)
            self._obstacle_shown = contact

    def _set_time(self, t_s: float) -> None:
        self._rec.set_time(SIM_TIME, duration=np.timedelta64(int(ns([t_s])[0]), "ns"))
        self._rec.set_time(STEP, sequence=self._step)

    def _event(self, t_s: float, text: str, level: str) -> None:
        self._set_time(t_s)
        self._rec.log(EVENTS, self._rr.TextLog(text, level=level))

    def _end_episode(self, why: str) -> None:
        ep = self._episode
        self._event(ep.end_s, end_text(ep, self._step, why), "INFO")
        ep.ended = True
        self._rows.send()

    # ------------------------------------------------------------------------- closing
    def _finish(self, complete: bool) -> None:
        if self._rec is None:  # nothing was recorded: no file
            if self._out is not None:
                self._out.abandon()
                self._cleanup.detach()
            return
        try:  # the file sink gets its footer even if this fails: a readable partial file
            if self._episode is not None and not self._episode.ended:
                self._end_episode("recorder closed" if complete else "recording interrupted")
            try:
                self.flush()
            except RuntimeError as err:  # the viewer went away; the file is still complete
                warnings.warn(
                    f"streaming to {self.url} failed: {err}", RuntimeWarning, stacklevel=4
                )
        finally:
            self._rec.disconnect()
        if self._out is not None:
            if complete:
                self._out.complete()
            self._cleanup.detach()
