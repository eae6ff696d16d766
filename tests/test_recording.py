"""Rerun recordings: written .rrd files read back with the SDK's reader (rerun.chunk.RrdReader)."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from agents.baselines import ConstantAction, CurrentRMSThreshold, FixedInterval, Oracle
from agents.cli import main as cli_main
from agents.policies import (
    DEFAULT_FIXED_INTERVAL_STEPS,
    DEFAULT_ORACLE_THRESHOLD,
    resolve_policy,
)
from predictors.filters import anti_pulse_average
from scara_gym.recording import (
    RecorderConfig,
    RerunRecorder,
    joint_entity,
    partial_path,
    read_rrd,
)

pytest.importorskip("rerun")

STEPS = 8
MAINTAIN_AT = 3  # the 4th step: its period starts at 4 s, while J2 is still obstructed
OPTIONS = {"obstruction": {"joint": "J2", "magnitude": 2.0, "onset_s": 2, "duration_s": 3}}
BODIES = ("arm1", "arm2", "quill", "tool", "payload")


#: The stop at the flag, so that the maintenance falls within the short episode.
LEAD_0 = {"lead_time_s": 0.0}


def _play(env, seed, steps=STEPS, options=OPTIONS):
    """Reset and step ``env``; returns what it observed, period by period."""
    obs, info = env.reset(seed=seed, options=options)
    seen = [(obs["currents"].copy(), info["sample_times_s"].copy())]
    for k in range(steps):
        obs, _, _, _, info = env.step(2 if k == MAINTAIN_AT else 0)
        seen.append((obs["currents"].copy(), info["sample_times_s"].copy()))
    return seen


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    """One abc-mode episode with an obstruction on J2 and a maintenance, written and read back."""
    path = tmp_path_factory.mktemp("rec") / "episode.rrd"
    env = RerunRecorder(
        gym.make("ScaraCurrent-v0", sensor_mode="abc", maintenance=LEAD_0),
        path,
        current_filter=anti_pulse_average,
    )
    seen = _play(env, seed=0)
    assert not path.exists()  # nothing at the destination until the recording is complete
    assert partial_path(path).is_file()  # meanwhile it is there under a name that says so
    env.close()
    assert sorted(p.name for p in path.parent.iterdir()) == ["episode.rrd"]
    return path, read_rrd(path), seen


def test_entity_paths_are_there(episode):
    _, rec, _ = episode
    for body in BODIES:
        assert f"/world/robot/{body}" in rec.temporal  # poses over time
    assert "/world/robot/arm1/boxes" in rec.static and "/world/robot/arm1/cylinders" in rec.static
    assert "/world/scene/boxes" in rec.static
    for joint in ("J1", "J2", "J3", "J4"):
        for series in ("current/raw", "current/filtered", "current/rms", "torque"):
            assert f"/{joint_entity(joint, series)}" in rec.temporal
    for entity in (
        "/truth/health",
        "/truth/state/healthy",
        "/truth/state/obstructed",
        "/events",
        "/agent/action",
        "/agent/reward_terms",
    ):
        assert entity in rec.temporal
    assert rec.application_id == "scara-pdm"
    from rerun.chunk import RrdReader

    assert RrdReader(episode[0]).blueprints()  # the layout travels with the data


def test_every_current_sample_is_logged_at_its_own_time(episode):
    _, rec, seen = episode
    periods = STEPS + 1  # the reset period and every step
    for joint in ("J1", "J2", "J3", "J4"):
        rows = rec.column(joint_entity(joint, "current/raw"), "Scalars:scalars")
        assert sum(len(r) for r in rows) == periods * 240 * 3
    table = rec.temporal["/joints/J2/current/raw"]
    logged = np.array(table.column("Scalars:scalars").to_pylist())
    currents = np.concatenate([c for c, _ in seen])
    np.testing.assert_array_equal(logged, currents[:, 3:6].astype(np.float64))
    times_ns = table.column("sim_time").cast("int64").to_numpy()
    expected = np.round(np.concatenate([t for _, t in seen]) * 1e9).astype(np.int64)
    np.testing.assert_array_equal(times_ns, expected)
    filtered = np.array(rec.column("joints/J2/current/filtered", "Scalars:scalars"))
    np.testing.assert_allclose(
        filtered,
        np.concatenate([anti_pulse_average(c[:, 3:6].astype(np.float64), 12) for c, _ in seen]),
    )
    assert len(rec.column("joints/J2/current/rms", "Scalars:scalars")) == periods * 20


def test_the_arm_moves_in_the_recording(episode):
    _, rec, _ = episode
    table = rec.temporal["/world/robot/arm2"]
    assert table.num_rows == (STEPS + 1) * 10  # 10 Hz poses
    positions = np.array(table.column("Transform3D:translation").to_pylist())[:, 0]
    assert np.ptp(positions[:, :2], axis=0).max() > 0.05  # J1 swings the elbow around


def test_events_are_logged(episode):
    _, rec, _ = episode
    texts = rec.texts()
    assert any(t.startswith("episode 1 starts: seed 0") for t in texts)
    assert "obstruction on: reaction on J2, 2 N·m" in texts
    assert "maintenance started: the robot stops for 30 s" in texts
    assert "obstruction cleared" in texts
    events = rec.temporal["/events"]
    onset = texts.index("obstruction on: reaction on J2, 2 N·m")
    assert events.column("sim_time").cast("int64")[onset].as_py() == 2_000_000_000
    actions = [a[0] for a in rec.column("agent/action", "Scalars:scalars")]
    assert actions == [2.0 if k == MAINTAIN_AT else 0.0 for k in range(STEPS)]
    obstructed = [v[0] for v in rec.column("truth/state/obstructed", "Scalars:scalars")]
    assert obstructed[2:4] == [1.0, 1.0] and obstructed[0] == 0.0


def test_same_seed_writes_the_same_data_and_recorders_coexist(episode, tmp_path):
    first, rec, _ = episode
    paths = [tmp_path / "again.rrd", tmp_path / "other.rrd"]
    envs = [
        RerunRecorder(
            gym.make("ScaraCurrent-v0", sensor_mode="abc", maintenance=LEAD_0),
            p,
            current_filter=anti_pulse_average,
        )
        for p in paths
    ]
    envs[0].reset(seed=0, options=OPTIONS)
    envs[1].reset(seed=1, options=OPTIONS)
    for k in range(STEPS):  # two recordings open at once, stepped in turn
        for env in envs:
            env.step(2 if k == MAINTAIN_AT else 0)
    for env in envs:
        env.close()
    again, other = read_rrd(paths[0]), read_rrd(paths[1])
    assert again.recording_id == rec.recording_id != other.recording_id
    assert again.temporal.keys() == rec.temporal.keys()
    for entity, table in rec.temporal.items():
        assert table.equals(again.temporal[entity]), entity
    for entity, table in rec.static.items():
        assert table.equals(again.static[entity]), entity
    assert not rec.temporal["/joints/J1/current/raw"].equals(
        other.temporal["/joints/J1/current/raw"]
    )


def test_unwritable_path_fails_before_the_episode(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    env = gym.make("ScaraCurrent-v0")
    with pytest.raises(ValueError, match=r"path '.*a_file/out\.rrd' is not writable"):
        RerunRecorder(env, blocker / "out.rrd")
    with pytest.raises(ValueError, match=r"path must name a \.rrd file"):
        RerunRecorder(env, tmp_path / "out.txt")
    with pytest.raises(ValueError, match="give path"):
        RerunRecorder(env)
    with pytest.raises(ValueError, match="connect must be a Rerun viewer URL"):
        RerunRecorder(env, tmp_path / "x.rrd", connect="http://127.0.0.1:9876")
    with socket.socket() as s:  # a loopback port that nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(ValueError, match="no Rerun viewer accepts connections"):
        RerunRecorder(env, tmp_path / "x.rrd", connect=f"rerun+http://127.0.0.1:{port}/proxy")
    with pytest.raises(ValueError, match="block_samples"):
        RecorderConfig(block_samples=0)
    with pytest.raises(ValueError, match="pose_rate_hz must be a positive"):
        RecorderConfig(pose_rate_hz=0.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]  # nothing left behind
    env.close()


class _RMSShareEstimator(gym.ObservationWrapper):
    """Adds what an estimator wrapper adds: ``state_probs`` (each joint's share of the current
    RMS, as a distribution over four labels) and an ``anomaly_score`` (the largest share)."""

    label_names = ("J1_high", "J2_high", "J3_high", "J4_high")

    def __init__(self, env):
        super().__init__(env)
        spaces = dict(env.observation_space.spaces)
        spaces["state_probs"] = gym.spaces.Box(0.0, 1.0, (4,), np.float32)
        spaces["anomaly_score"] = gym.spaces.Box(0.0, 1.0, (1,), np.float32)
        self.observation_space = gym.spaces.Dict(spaces)

    def observation(self, obs):
        rms = np.sqrt(np.mean(obs["currents"].astype(np.float64) ** 2, axis=0)) + 1e-9
        share = (rms / rms.sum()).astype(np.float32)
        return {**obs, "state_probs": share, "anomaly_score": share.max(keepdims=True)}


def test_estimator_outputs_and_episodes_follow_each_other(tmp_path):
    path = tmp_path / "estimator.rrd"
    env = RerunRecorder(_RMSShareEstimator(gym.make("ScaraCurrent-v0")), path)
    _play(env, seed=2, steps=2, options=None)
    contact = {"obstruction": {"kind": "contact", "onset_s": 1, "duration_s": 1}}
    _play(env, seed=3, steps=2, options=contact)
    env.close()
    rec = read_rrd(path)
    probs = [rec.column(f"estimator/state_probs/J{j}_high", "Scalars:scalars") for j in range(1, 5)]
    assert all(len(p) == 6 for p in probs)
    np.testing.assert_allclose(np.sum([[v[0] for v in p] for p in probs], axis=0), 1.0, rtol=1e-6)
    assert len(rec.column("estimator/anomaly_score", "Scalars:scalars")) == 6
    steps = rec.temporal["/truth/health"].column("step").to_pylist()
    assert steps == [0, 1, 2, 3, 4, 5]
    times = rec.temporal["/truth/health"].column("sim_time").cast("int64").to_pylist()
    assert times == [k * 1_000_000_000 for k in range(1, 7)]  # episode 2 goes on at 3 s
    texts = rec.texts()
    assert any(t.startswith("episode 1 ends after 2 steps") for t in texts)
    assert any(t.startswith("episode 2 starts: seed 3") for t in texts)
    assert "obstruction on: contact with the obstacle on the transfer path" in texts
    shown = rec.temporal["/world/obstacle/boxes"]  # drawn while the contact lasts, then cleared
    assert shown.column("sim_time").cast("int64").to_pylist() == [4_000_000_000]
    assert "/world/obstacle" in rec.temporal


def test_cli_record_then_replay_without_a_display(tmp_path, monkeypatch, capsys):
    out = tmp_path / "cli" / "fixed.rrd"
    args = ["record", "--policy", "fixed_interval:3", "--seed", "1", "--out", str(out)]
    assert cli_main([*args, "--max-steps", "5"]) == 0
    printed = capsys.readouterr().out
    assert "5 steps" in printed and f"rerun {out}" in printed
    rec = read_rrd(out)
    assert len(rec.column("joints/J1/current/raw", "Scalars:scalars")) == 6 * 240  # rms mode
    assert any("maintenance" in t for t in rec.texts())

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert cli_main(["replay", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "J1: 1440 current samples x 1 channel(s)" in printed
    assert f"rerun {out}" in printed and "no display" in printed

    assert cli_main(["replay", str(tmp_path / "missing.rrd")]) == 2
    assert cli_main(["record", "--policy", "nope", "--out", str(tmp_path / "n.rrd")]) == 2
    assert "not a known policy name" in capsys.readouterr().err
    assert not (tmp_path / "n.rrd").exists()


def test_resolve_policy_names_and_parameters(tmp_path):
    env = gym.make("ScaraCurrent-v0")
    assert resolve_policy("run_to_failure", env) == ConstantAction(0)
    assert resolve_policy("always_slow", env) == ConstantAction(1)
    assert resolve_policy("fixed_interval", env).interval_steps == DEFAULT_FIXED_INTERVAL_STEPS
    assert resolve_policy("fixed_interval:40", env).interval_steps == 40
    assert isinstance(resolve_policy("rms_threshold:1.5", env), CurrentRMSThreshold)
    oracle = resolve_policy("oracle", env)
    assert isinstance(oracle, Oracle) and oracle.threshold == DEFAULT_ORACLE_THRESHOLD
    assert isinstance(resolve_policy("fixed_interval", env), FixedInterval)
    with pytest.raises(ValueError, match="must be an integer"):
        resolve_policy("fixed_interval:ten", env)
    with pytest.raises(ValueError, match="takes no parameter"):
        resolve_policy("run_to_failure:3", env)
    with pytest.raises(ValueError, match="not a known policy name.*no trained-policy file at"):
        resolve_policy(str(tmp_path / "agent.zip"), env)
    env.close()


def test_importing_scara_gym_does_not_import_rerun():
    code = (
        "import sys, scara_gym, scara_gym.recording; "
        "assert 'rerun' not in sys.modules, 'rerun imported'"
    )
    subprocess.run(
        [sys.executable, "-c", code], check=True, cwd=Path(__file__).resolve().parents[1]
    )
