"""Rerun recordings of ScaraCurrent-v0 episodes: the moving robot, its currents, truth and beliefs.

:class:`RerunRecorder` wraps the environment and logs every decision period to a Rerun
recording on two timelines, ``sim_time`` (simulated seconds, a duration) and ``step`` (a
sequence: the reset period is step 0 of the first episode; later episodes continue both
timelines where the previous one ended):

* ``world/robot/<body>``: the MuJoCo geoms of each robot body as primitives (static, in the
  body frame) and the body poses at ``pose_rate_hz``, recomputed from the sampled joint
  positions, so the arm moves through its cycle; ``world/scene`` holds the floor and tables,
  ``world/obstacle`` the workspace obstacle while a contact obstruction is active.
* ``joints/<J>/current/raw``: the raw sensor samples of the joint's channels at their own
  sample times; ``current/filtered``: the samples through ``current_filter`` (e.g. the
  study's anti-pulse average, ``predictors.filters.anti_pulse_average``) in blocks of
  ``block_samples`` samples, when one is given (the simulator does not depend on the
  predictors); ``current/rms``: the phase-current RMS of the same blocks;
  ``joints/<J>/torque``: the true joint torque [N·m] (force [N] for J3).
* ``truth/state/<label>`` (1 while the true state is ``label``), ``truth/health`` (wear);
  ``estimator/state_probs/<label>`` and ``estimator/anomaly_score`` when an estimator wrapper
  inside adds them to the observation.
* ``agent/action``, ``agent/speed``, ``agent/maintenance_left_s``, ``agent/reward_terms``,
  ``agent/return``, ``agent/cycles_done``.
* ``events``: text entries for episode start and end, obstruction on and off, maintenance,
  false alarm, sensor fault on and off, state changes and failure.

What the agent chose and what was true during a period (action, speed, state, events) is
logged at the period's start; what the period produced (health, reward, estimator output, a
failure) at its end. Current samples go out in batches with ``send_columns``, every
``flush_every_steps`` steps. Rerun is imported only here, when a recorder is built.
"""

from __future__ import annotations

import os
import socket
import tempfile
import urllib.parse
import uuid
import warnings
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from scara_gym.envs.maintenance import ACTION_MEANINGS
from scara_gym.envs.scara_current import SCENARIOS, STATE_LABELS, ScaraCurrentEnv
from scara_gym.faults.obstruction import JOINT_NAMES

APPLICATION_ID = "scara-pdm"
SIM_TIME = "sim_time"
STEP = "step"
DEFAULT_VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"
VIEWER_URL_SCHEMES = ("rerun", "rerun+http", "rerun+https")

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

# Fixed namespace of the recording ids derived from a seed (uuid5: same seed, same id).
_RECORDING_NAMESPACE = uuid.UUID("5c0a7a9e-3d1b-4f0e-9a54-7d2f4c1b9e60")
_SERIES_COLORS = {
    "a": (230, 85, 65),
    "b": (90, 185, 90),
    "c": (70, 130, 235),
    "d": (225, 150, 40),
    "q": (70, 175, 225),
    "rms": (210, 210, 210),
}
_MUJOCO_GEOMS = {
    int(mujoco.mjtGeom.mjGEOM_BOX): "boxes",
    int(mujoco.mjtGeom.mjGEOM_PLANE): "boxes",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinders",
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsules",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "ellipsoids",
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoids",
}


def joint_entity(joint: str, series: str) -> str:
    """Entity path of a joint's series: ``current/raw``, ``current/filtered``, ``current/rms``, ``torque``."""
    return f"joints/{joint}/{series}"


@dataclass(frozen=True)
class RecorderConfig:
    """What a recording holds and how often it is sent.

    ``pose_rate_hz``: robot poses logged per simulated second [Hz] (at most the ADC rate);
    ``block_samples``: ADC samples per filtered and RMS value (12 at 240 Hz: the study's 20 Hz);
    ``flush_every_steps``: steps gathered before the batches go out (1 for a live viewer).
    """

    pose_rate_hz: float = 10.0
    block_samples: int = 12
    flush_every_steps: int = 20

    def __post_init__(self) -> None:
        if not (np.isfinite(self.pose_rate_hz) and self.pose_rate_hz > 0):
            raise ValueError(
                f"pose_rate_hz must be a positive number [Hz], got {self.pose_rate_hz}"
            )
        for name in ("block_samples", "flush_every_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")


def _import_rerun():
    try:
        import rerun as rr
        import rerun.blueprint as rrb
    except ImportError as err:
        raise ImportError(
            "recording needs the Rerun SDK: pip install 'scara-pdm[rerun]' (rerun-sdk 0.41)"
        ) from err
    return rr, rrb


def _ns(seconds: Any) -> np.ndarray:
    """Seconds as integer nanoseconds (rounded, so 2.0 s is exactly 2e9 ns)."""
    return np.round(np.asarray(seconds, dtype=np.float64) * 1e9).astype(np.int64)


def _xyzw(quat_wxyz: np.ndarray) -> np.ndarray:
    """MuJoCo's (w, x, y, z) quaternions as Rerun's (x, y, z, w)."""
    return np.asarray(quat_wxyz)[..., [1, 2, 3, 0]]


def _check_output_path(path: str | os.PathLike) -> tuple[Path, Path]:
    """The output path and a fresh temporary file next to it; raises ValueError if it can't be written."""
    out = Path(path)
    if out.suffix != ".rrd":
        raise ValueError(f"path must name a .rrd file, got {str(out)!r}")
    if out.is_dir():
        raise ValueError(f"path must name a .rrd file, not a folder: {str(out)!r}")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp")
    except (FileExistsError, NotADirectoryError) as err:
        raise ValueError(
            f"path {str(out)!r} is not writable (a part of its folder is a file): choose a .rrd file in a folder you can write to"
        ) from err
    except OSError as err:
        raise ValueError(
            f"path {str(out)!r} is not writable ({err.strerror or err}): choose a .rrd file in a folder you can write to"
        ) from err
    os.close(fd)
    return out, Path(tmp)


def _check_viewer_url(url: str) -> str:
    """``url`` if it names a Rerun viewer that accepts connections; raises ValueError otherwise."""
    parts = urllib.parse.urlsplit(url)
    if parts.scheme not in VIEWER_URL_SCHEMES or parts.path != "/proxy" or not parts.hostname:
        raise ValueError(
            f"connect must be a Rerun viewer URL with scheme {VIEWER_URL_SCHEMES} and path /proxy "
            f"(e.g. {DEFAULT_VIEWER_URL!r}), got {url!r}"
        )
    port = parts.port or 9876
    try:
        socket.create_connection((parts.hostname, port), timeout=1.0).close()
    except OSError as err:
        raise ValueError(
            f"connect: no Rerun viewer accepts connections at {url!r} ({err.strerror or err}); start one with `rerun`"
        ) from err
    return url


class _Rows:
    """One entity's rows gathered over several steps and sent in one ``send_columns`` call."""

    def __init__(self, entity: str, kind: str) -> None:
        self.entity, self.kind = entity, kind  # kind: "scalars" or "poses"
        self._times: list[np.ndarray] = []
        self._steps: list[int] = []
        self._values: list[tuple[np.ndarray, ...]] = []

    def add(self, times_ns: np.ndarray, step: int, *values: np.ndarray) -> None:
        """Rows at ``times_ns`` of ``step``; ``values`` must not change afterwards (no copy is made)."""
        self._times.append(times_ns)
        self._steps.append(step)
        self._values.append(tuple(np.asarray(v, dtype=np.float64) for v in values))

    def send(self, rec: Any, rr: Any) -> None:
        if not self._times:
            return
        counts = [t.size for t in self._times]
        times = np.concatenate(self._times).astype("timedelta64[ns]")
        steps = np.repeat(np.array(self._steps, dtype=np.int64), counts)
        values = [np.concatenate(v) for v in zip(*self._values, strict=True)]
        if self.kind == "scalars":
            columns = rr.Scalars.columns(scalars=values[0].reshape(times.size, -1))
        else:
            columns = rr.Transform3D.columns(translation=values[0], quaternion=values[1])
        rec.send_columns(
            self.entity,
            indexes=[rr.TimeColumn(SIM_TIME, duration=times), rr.TimeColumn(STEP, sequence=steps)],
            columns=columns,
        )
        self._times, self._steps, self._values = [], [], []


@dataclass
class _Episode:
    """What the recorder remembers between the periods of one episode."""

    number: int
    offset_s: float
    state: str | None = None
    obstruction: bool = False
    sensor_fault: bool = False
    episode_return: float = 0.0
    end_s: float = 0.0
    ended: bool = False


class RerunRecorder(gym.Wrapper):
    """Records the wrapped ScaraCurrent-v0 episodes to a ``.rrd`` file and/or a running viewer.

    ``path``: the ``.rrd`` file; it is written to a temporary file next to it and renamed onto
    ``path`` on :meth:`close`, so no half-written recording is ever there (an unwritable path
    fails here, before any episode runs). ``connect``: a viewer URL to stream to, e.g.
    :data:`DEFAULT_VIEWER_URL`; nothing listens on a port. ``recording_id``: by default derived
    from ``recording_name`` and the first ``reset`` seed, so the same seed writes the same data.
    ``current_filter(samples, n)``: the filter of the ``current/filtered`` series (none: no
    such series).
    The file appears on :meth:`close` (or at the end of a ``with`` block). Put estimator
    wrappers inside the recorder so their ``state_probs`` reach it; their label names are read
    from a ``label_names`` attribute in the wrapper chain where there is one.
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
        self._filter = current_filter
        self._rr, self._rrb = _import_rerun()
        self.url = _check_viewer_url(connect) if connect is not None else None
        self.path: Path | None = None
        self._tmp: Path | None = None
        if path is not None:
            self.path, self._tmp = _check_output_path(path)
            # A recorder dropped without close() leaves no temporary file behind.
            self._cleanup = weakref.finalize(self, Path.unlink, self._tmp, missing_ok=True)
        self.recording_id = recording_id
        self.recording_name = recording_name
        self._rec: Any = None
        self._closed = False
        self._episode: _Episode | None = None
        self._step = -1

        self._base = base
        self._period = base.decision_period
        self._joints = self._group_channels(base.channel_names)
        self._pose_stride = max(1, int(round(base.adc_rate / self.config.pose_rate_hz)))
        self._kin = mujoco.MjData(base.model)
        model = base.model
        self._moving_bodies = [
            b
            for b in range(1, model.nbody)
            if model.body_mocapid[b] < 0 and model.body_weldid[b] != 0
        ]
        self._rows: dict[str, _Rows] = {}
        self._estimator_labels: tuple[str, ...] | None = None
        self._obstacle_geoms = [
            g for g in range(model.ngeom) if model.body_mocapid[model.geom_bodyid[g]] >= 0
        ]
        self._obstacle_shown = False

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
        self._episode = _Episode(number, offset)
        self._step += 1
        t0 = offset + info["sim_time_s"] - self._period
        self._event(
            t0,
            f"episode {number} starts: seed {seed}, sensor mode {self._base.sensor_mode!r}, "
            f"payload {info.get('payload_kg', float('nan')):.2f} kg"
            + (f", options {options}" if options else ""),
            "INFO",
        )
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
            self._send_rows()
        return obs, reward, terminated, truncated, info

    def flush(self, timeout_s: float = 10.0) -> None:
        """Send the rows gathered so far and wait (at most ``timeout_s``) until the sinks have them."""
        if self._rec is not None:
            self._send_rows()
            self._rec.flush(timeout_sec=timeout_s)

    def close(self) -> None:
        """Send what is left, finish the file and rename it onto ``path``; then close the env."""
        try:
            if not self._closed:
                self._closed = True
                self._finish()
        finally:
            super().close()

    # ------------------------------------------------------------------------- set-up
    @staticmethod
    def _group_channels(channel_names: tuple[str, ...]) -> dict[str, tuple[slice, tuple[str, ...]]]:
        """Per joint: its channels' columns in ``obs["currents"]`` and their series names."""
        joints: dict[str, tuple[slice, tuple[str, ...]]] = {}
        for joint in JOINT_NAMES:
            cols = [i for i, n in enumerate(channel_names) if n.split("_", 1)[0] == joint]
            if not cols or cols != list(range(cols[0], cols[-1] + 1)):
                raise ValueError(
                    f"channel_names must hold contiguous channels per joint (J1_*, ..., J4_*), got {channel_names}"
                )
            names = tuple(channel_names[i].split("_", 1)[1] for i in cols)
            joints[joint] = (slice(cols[0], cols[-1] + 1), names)
        return joints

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
        # No wall-clock time in the data: the same seed writes the same rows.
        rec.set_log_time_enabled(False)
        rec.set_log_tick_enabled(False)
        blueprint = self._blueprint()
        sinks = []
        if self._tmp is not None:
            sinks.append(rr.FileSink(self._tmp))
        if self.url is not None:
            sinks.append(rr.GrpcSink(self.url))
        rec.set_sinks(*sinks, default_blueprint=blueprint)
        rec.send_recording_name(self.recording_name)
        self._rec = rec
        self._log_static()

    def _log_static(self) -> None:
        rr, rec = self._rr, self._rec
        rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._log_geometry()
        for joint, (_, names) in self._joints.items():
            colors = [_SERIES_COLORS.get(n, (200, 200, 200)) for n in names]
            self._series(joint_entity(joint, "current/raw"), names, colors, width=1.0)
            if self._filter is not None:
                self._series(
                    joint_entity(joint, "current/filtered"),
                    [f"{n} filtered" for n in names],
                    colors,
                    width=2.5,
                )
            self._series(joint_entity(joint, "current/rms"), ["rms"], [(240, 240, 240)], 2.0)
            unit = "force [N]" if joint == "J3" else "torque [N·m]"
            self._series(joint_entity(joint, "torque"), [unit], [(190, 120, 230)], 1.5)
        self._series(HEALTH, JOINT_NAMES, None, 2.0)
        self._series(
            REWARD_TERMS, REWARD_TERM_NAMES, [(90, 185, 90), (225, 150, 40), (230, 60, 60)]
        )
        for entity, name in (
            (ACTION, "action: " + ", ".join(f"{i} {m}" for i, m in enumerate(ACTION_MEANINGS))),
            (SPEED, "speed [fraction of max]"),
            (DOWNTIME, "maintenance left [s]"),
            (RETURN, "return"),
            (CYCLES, "cycles done"),
        ):
            self._series(entity, [name], None)

    def _series(self, entity: str, names, colors, width: float = 1.5) -> None:
        """Style an entity's lines (static) and open its row buffer."""
        self._rec.log(
            entity,
            self._rr.SeriesLines(names=list(names), colors=colors, widths=[width] * len(names)),
            static=True,
        )
        self._rows[entity] = _Rows(entity, "scalars")

    def _log_geometry(self) -> None:
        """The geoms of every body as primitives, static, in the body's frame."""
        rr, rec, model = self._rr, self._rec, self._base.model
        for b in range(model.nbody):
            if model.body_mocapid[b] >= 0:
                continue
            geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == b]
            if not geoms:
                continue
            name = model.body(b).name
            if b == 0:
                entity = SCENE
            else:
                entity = f"{ROBOT}/{name}"
                if b not in self._moving_bodies:  # welded to the world: one static pose
                    xpos, xquat = self._kin_pose(None)
                    rec.log(
                        entity,
                        rr.Transform3D(translation=xpos[b], quaternion=_xyzw(xquat[b])),
                        static=True,
                    )
                else:
                    self._rows[entity] = _Rows(entity, "poses")
            for kind, archetype in _primitives(rr, model, geoms).items():
                rec.log(f"{entity}/{kind}", archetype, static=True)

    def _kin_pose(self, q: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """World positions and (w, x, y, z) orientations of all bodies at joint positions ``q``."""
        if q is not None:
            self._kin.qpos[: q.size] = q
        mujoco.mj_kinematics(self._base.model, self._kin)
        return self._kin.xpos, self._kin.xquat

    def _blueprint(self):
        """3D view and events on the left; per-joint currents and torque, estimator vs truth on the right."""
        rrb = self._rrb
        joint_panels = []
        for joint in JOINT_NAMES:
            unit = "force [N]" if joint == "J3" else "torque [N·m]"
            joint_panels.append(
                rrb.Vertical(
                    rrb.TimeSeriesView(
                        origin=f"joints/{joint}/current", name=f"{joint} current [A]"
                    ),
                    rrb.TimeSeriesView(
                        origin=joint_entity(joint, "torque"), name=f"{joint} {unit}"
                    ),
                    row_shares=[2, 1],
                    name=joint,
                )
            )
        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Vertical(
                    rrb.Spatial3DView(
                        origin=WORLD,
                        name="Robot",
                        eye_controls=rrb.EyeControls3D(
                            position=[0.95, -0.95, 0.95], look_target=[0.2, 0.0, 0.3]
                        ),
                    ),
                    rrb.TextLogView(origin=EVENTS, name="Events"),
                    row_shares=[3, 2],
                ),
                rrb.Vertical(
                    rrb.Grid(*joint_panels, grid_columns=2),
                    rrb.Horizontal(
                        rrb.TimeSeriesView(
                            name="Estimator vs truth",
                            contents=["estimator/**", f"{TRUE_STATE}/**"],
                        ),
                        rrb.TimeSeriesView(origin=HEALTH, name="Health (wear)"),
                        rrb.TimeSeriesView(origin="agent", name="Agent"),
                    ),
                    row_shares=[3, 1],
                ),
                column_shares=[2, 3],
            ),
            rrb.BlueprintPanel(state="collapsed"),
            rrb.SelectionPanel(state="collapsed"),
            rrb.TimePanel(timeline=SIM_TIME, state="expanded"),
        )

    # ------------------------------------------------------------------------- per period
    def _record_period(self, obs: dict, info: dict, action: int | None, reward: float) -> None:
        ep, k = self._episode, self._step
        t1 = ep.offset_s + float(info["sim_time_s"])
        t0 = t1 - self._period
        ep.end_s = t1
        start, end = _ns([t0]), _ns([t1])
        times = _ns(ep.offset_s + np.asarray(info["sample_times_s"]))
        currents = np.array(obs["currents"], dtype=np.float64)
        n = self.config.block_samples
        n_blocks = currents.shape[0] // n
        block_times = times[n - 1 :: n][:n_blocks]
        filtered = self._filter(currents, n) if self._filter is not None and n_blocks else None
        # Copies: rows are sent steps later, and the env may reuse its arrays.
        torque = np.array(info["joint_torque"], dtype=np.float64)
        for j, (joint, (cols, _)) in enumerate(self._joints.items()):
            x = currents[:, cols]
            self._rows[joint_entity(joint, "current/raw")].add(times, k, x)
            if filtered is not None:
                self._rows[joint_entity(joint, "current/filtered")].add(
                    block_times, k, filtered[:, cols]
                )
            if n_blocks:
                rms = np.sqrt(np.mean(x[: n_blocks * n].reshape(n_blocks, -1) ** 2, axis=1))
                self._rows[joint_entity(joint, "current/rms")].add(block_times, k, rms)
            self._rows[joint_entity(joint, "torque")].add(times, k, torque[:, j])
        self._record_poses(times, k, np.asarray(info["joint_position"]))

        rows = self._rows
        if action is not None:
            rows[ACTION].add(start, k, [action])
        rows[SPEED].add(start, k, np.array(obs["speed"], dtype=np.float64).reshape(1))
        rows[DOWNTIME].add(end, k, np.array(obs["maintenance"], dtype=np.float64).reshape(1))
        state = str(info["state"])
        labels = tuple(SCENARIOS) if state in SCENARIOS else STATE_LABELS
        for label in labels:
            entity = f"{TRUE_STATE}/{label}"
            if entity not in rows:
                self._series(entity, [label], None, 2.0)
            rows[entity].add(start, k, [float(state == label)])
        rows[HEALTH].add(end, k, np.array(info["health"], dtype=np.float64).reshape(1, -1))
        terms = info.get("reward_terms", {})
        rows[REWARD_TERMS].add(
            end, k, np.array([[terms.get(name, 0.0) for name in REWARD_TERM_NAMES]])
        )
        ep.episode_return += reward
        rows[RETURN].add(end, k, [ep.episode_return])
        rows[CYCLES].add(end, k, [float(info["cycles_done"])])
        self._record_estimator(obs, end, k)
        self._record_events(info, action, t0, t1, state)

    def _record_poses(self, times: np.ndarray, k: int, q: np.ndarray) -> None:
        stride = self._pose_stride
        picks = np.arange(stride - 1, q.shape[0], stride)
        bodies = self._moving_bodies
        pos = np.empty((picks.size, len(bodies), 3))
        quat = np.empty((picks.size, len(bodies), 4))
        for i, s in enumerate(picks):
            xpos, xquat = self._kin_pose(q[s])
            pos[i], quat[i] = xpos[bodies], xquat[bodies]
        model = self._base.model
        for b_i, b in enumerate(bodies):
            self._rows[f"{ROBOT}/{model.body(b).name}"].add(
                times[picks], k, pos[:, b_i], _xyzw(quat[:, b_i])
            )

    def _record_estimator(self, obs: dict, end: np.ndarray, k: int) -> None:
        if "state_probs" in obs:
            probs = np.asarray(obs["state_probs"], dtype=np.float64).reshape(-1)
            if self._estimator_labels is None:
                try:
                    names = tuple(str(n) for n in self.env.get_wrapper_attr("label_names"))
                except AttributeError:
                    names = ()
                if len(names) != probs.size:
                    names = tuple(f"state_{i}" for i in range(probs.size))
                self._estimator_labels = names
                for label in names:
                    self._series(f"{STATE_PROBS}/{label}", [f"p({label})"], None, 2.0)
            for label, p in zip(self._estimator_labels, probs, strict=True):
                self._rows[f"{STATE_PROBS}/{label}"].add(end, k, [p])
        if "anomaly_score" in obs:
            if ANOMALY_SCORE not in self._rows:
                self._series(ANOMALY_SCORE, ["anomaly score"], None, 2.0)
            score = np.array(obs["anomaly_score"], dtype=np.float64).reshape(-1)[:1]
            self._rows[ANOMALY_SCORE].add(end, k, score)

    def _record_events(
        self, info: dict, action: int | None, t0: float, t1: float, state: str
    ) -> None:
        ep = self._episode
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
            self._event(t0, text, "WARN")
        elif ep.obstruction and not active:
            self._event(t0, "obstruction cleared", "INFO")
        contact = active and obstruction.get("kind") == "contact"
        if contact != self._obstacle_shown:
            self._show_obstacle(t0, contact)
        ep.obstruction = active

        fault = info.get("sensor_fault")
        if fault and not ep.sensor_fault:
            self._event(
                t0,
                f"sensor fault: {fault.get('kind')} on {fault.get('joint')} phase {fault.get('phase')}",
                "WARN",
            )
        elif ep.sensor_fault and not fault:
            self._event(t0, "sensor fault cleared", "INFO")
        ep.sensor_fault = bool(fault)

        event = info.get("event")
        if event == "maintenance":
            downtime = self._base.maintenance_config.downtime_s
            self._event(t0, f"maintenance started: the robot stops for {downtime:g} s", "WARN")
        elif event == "false_alarm":
            self._event(t0, "false alarm: maintenance of a healthy robot", "ERROR")
        if state != ep.state:
            if ep.state is not None:
                self._event(t0, f"state: {ep.state} -> {state}", "INFO")
            ep.state = state
        if info.get("failure_reason"):
            self._event(t1, f"failure: {info['failure_reason']}", "CRITICAL")

    def _show_obstacle(self, t0: float, show: bool) -> None:
        """Draw the workspace obstacle where the simulation placed it, or clear it."""
        rr, rec, model, data = self._rr, self._rec, self._base.model, self._base.data
        self._set_time(t0)
        if show and self._obstacle_geoms:
            g = self._obstacle_geoms[0]
            mocap = model.body_mocapid[model.geom_bodyid[g]]
            rec.log(
                OBSTACLE,
                rr.Transform3D(
                    translation=data.mocap_pos[mocap], quaternion=_xyzw(data.mocap_quat[mocap])
                ),
            )
            for kind, archetype in _primitives(rr, model, self._obstacle_geoms).items():
                rec.log(f"{OBSTACLE}/{kind}", archetype)
        else:
            rec.log(OBSTACLE, rr.Clear(recursive=True))
        self._obstacle_shown = show

    def _set_time(self, t_s: float) -> None:
        self._rec.set_time(SIM_TIME, duration=np.timedelta64(int(_ns([t_s])[0]), "ns"))
        self._rec.set_time(STEP, sequence=self._step)

    def _event(self, t_s: float, text: str, level: str) -> None:
        self._set_time(t_s)
        self._rec.log(EVENTS, self._rr.TextLog(text, level=level))

    def _end_episode(self, why: str) -> None:
        ep = self._episode
        self._event(
            ep.end_s,
            f"episode {ep.number} ends after {self._step} steps: {why}, return {ep.episode_return:.4g}",
            "INFO",
        )
        ep.ended = True
        self._send_rows()

    def _send_rows(self) -> None:
        for rows in self._rows.values():
            rows.send(self._rec, self._rr)

    def _finish(self) -> None:
        if self._rec is None:  # nothing was recorded: no file
            if self._tmp is not None:
                self._tmp.unlink(missing_ok=True)
                self._cleanup.detach()
            return
        if self._episode is not None and not self._episode.ended:
            self._end_episode("recorder closed")
        try:
            self.flush()
        except RuntimeError as err:  # the viewer went away; the file is still complete
            warnings.warn(f"streaming to {self.url} failed: {err}", RuntimeWarning, stacklevel=3)
        self._rec.disconnect()
        if self._tmp is not None:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(self._tmp, 0o666 & ~umask)  # as a plainly created file, not mkstemp's 0600
            os.replace(self._tmp, self.path)
            self._cleanup.detach()


def _primitives(rr: Any, model: mujoco.MjModel, geoms: list[int]) -> dict[str, Any]:
    """Rerun archetypes for MuJoCo geoms, grouped by kind, in their body's frame."""
    groups: dict[str, dict[str, list]] = {}
    for g in geoms:
        kind = _MUJOCO_GEOMS.get(int(model.geom_type[g]))
        if kind is None:  # meshes and height fields are not drawn
            continue
        size, pos, quat = model.geom_size[g], model.geom_pos[g], model.geom_quat[g]
        matid = model.geom_matid[g]
        rgba = model.mat_rgba[matid] if matid >= 0 else model.geom_rgba[g]
        entry = groups.setdefault(kind, {"a": [], "b": [], "pos": [], "quat": [], "rgba": []})
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
            half = [size[0] or 1.0, size[1] or 1.0, 0.002]
            entry["a"].append(half)
            pos = pos - np.array([0.0, 0.0, half[2]])
        elif kind == "boxes":
            entry["a"].append(size.copy())
        elif kind == "ellipsoids":
            sphere = model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
            entry["a"].append([size[0]] * 3 if sphere else size.copy())
        else:  # cylinders and capsules: radius, half-length along the local z axis
            entry["a"].append(2.0 * size[1])
            entry["b"].append(size[0])
            if kind == "capsules":  # Rerun's capsules start at their first end
                axis = np.zeros(3)
                mujoco.mju_rotVecQuat(axis, np.array([0.0, 0.0, size[1]]), quat)
                pos = pos - axis
        entry["pos"].append(np.array(pos))
        entry["quat"].append(_xyzw(quat))
        entry["rgba"].append(np.round(np.clip(rgba, 0, 1) * 255).astype(np.uint8))
    out = {}
    for kind, e in groups.items():
        common = {"quaternions": e["quat"], "colors": e["rgba"]}
        if kind == "boxes":
            out[kind] = rr.Boxes3D(half_sizes=e["a"], centers=e["pos"], fill_mode="solid", **common)
        elif kind == "ellipsoids":
            out[kind] = rr.Ellipsoids3D(
                half_sizes=e["a"], centers=e["pos"], fill_mode="solid", **common
            )
        elif kind == "cylinders":
            out[kind] = rr.Cylinders3D(
                lengths=e["a"], radii=e["b"], centers=e["pos"], fill_mode="solid", **common
            )
        else:
            out[kind] = rr.Capsules3D(lengths=e["a"], radii=e["b"], translations=e["pos"], **common)
    return out


# ----------------------------------------------------------------------------- reading back
@dataclass(frozen=True)
class RrdContents:
    """A recording read back from a ``.rrd`` file: per entity path, its rows as Arrow tables.

    ``temporal`` rows are ordered by ``step`` then ``sim_time`` and lack Rerun's row ids (which
    hold the wall-clock time of logging), so two recordings of the same seed compare equal.
    """

    application_id: str
    recording_id: str
    temporal: dict[str, Any]
    static: dict[str, Any]

    def column(self, entity: str, component: str) -> list:
        """One component of an entity's temporal rows as Python values (e.g. ``"Scalars:scalars"``)."""
        table = self.temporal.get(entity if entity.startswith("/") else f"/{entity}")
        if table is None:
            raise KeyError(f"entity {entity!r} is not in the recording")
        return table.column(component).to_pylist()

    def texts(self) -> list[str]:
        """The event log's entries, in order."""
        return [t[0] for t in self.column(EVENTS, "TextLog:text")]


def read_rrd(path: str | os.PathLike) -> RrdContents:
    """Read the recording (not the blueprint) in a ``.rrd`` file."""
    import pyarrow as pa

    _import_rerun()
    from rerun.chunk import RrdReader

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no recording at {str(path)!r}")
    reader = RrdReader(path)
    stores = reader.recordings()
    if not stores:
        raise ValueError(f"{str(path)!r} holds no recording")
    parts: dict[tuple[str, bool], list] = {}
    for chunk in reader.stream(store=stores[0]):
        batch = chunk.to_record_batch()
        keep = [n for n in batch.schema.names if n != "rerun.controls.RowId"]
        parts.setdefault((chunk.entity_path, chunk.is_static), []).append(
            pa.Table.from_batches([batch.select(keep)])
        )
    temporal, static = {}, {}
    for (entity, is_static), tables in sorted(parts.items()):
        table = pa.concat_tables(
            [t.replace_schema_metadata(None) for t in tables], promote_options="default"
        )
        if is_static:
            static[entity] = table
        else:
            order = [(c, "ascending") for c in (STEP, SIM_TIME) if c in table.column_names]
            temporal[entity] = table.sort_by(order) if order else table
    store = stores[0]
    return RrdContents(store.application_id, store.recording_id, temporal, static)


def describe_rrd(contents: RrdContents) -> str:
    """A short, human-readable account of what a recording holds."""
    lines = [f"recording {contents.recording_id} ({contents.application_id})"]
    steps, times = set(), []
    for table in contents.temporal.values():
        if STEP in table.column_names:
            steps.update(table.column(STEP).to_pylist())
        if SIM_TIME in table.column_names and table.num_rows:
            col = table.column(SIM_TIME).cast("int64").to_numpy()
            times += [col.min(), col.max()]
    if times:
        lines.append(
            f"  {len(steps)} periods (steps {min(steps)}..{max(steps)}), "
            f"sim time {min(times) / 1e9:.2f}..{max(times) / 1e9:.2f} s"
        )
    for joint in JOINT_NAMES:
        entity = f"/{joint_entity(joint, 'current/raw')}"
        if entity in contents.temporal:
            values = contents.column(entity, "Scalars:scalars")
            width = len(values[0]) if values else 0
            lines.append(f"  {joint}: {len(values)} current samples x {width} channel(s)")
    lines.append(f"  {len(contents.temporal)} entities with data over time:")
    lines += [f"    {e}" for e in contents.temporal]
    if f"/{EVENTS}" in contents.temporal:
        texts = contents.texts()
        lines.append(f"  {len(texts)} events:")
        lines += [f"    {t}" for t in texts]
    return "\n".join(lines)
