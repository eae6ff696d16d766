"""Agent files: a loaded agent acts like the trained model, loading never unpickles,
damaged or foreign files are refused, and an interrupted training leaves only complete ones."""

from __future__ import annotations

import base64
import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest
from agent_helpers import REPO_ROOT, SHORT

from agents.agent_io import META_MEMBER, load_policy, read_agent_meta
from agents.cli import main as cli_main
from agents.observation_stack import observation_wrappers


def test_loaded_agent_acts_like_the_trained_model(trained, make_env):
    from stable_baselines3 import PPO

    env = make_env(randomize=True, max_episode_steps=SHORT)
    policy = load_policy(trained.final, env)
    assert policy.name == "ppo_estimator"
    wrapped = observation_wrappers(
        make_env(randomize=True, max_episode_steps=SHORT),
        policy.estimators,
        policy.pipeline.wrappers[-1].config,
    )[-1]
    reference = PPO.load(trained.final, device="cpu")  # SB3's own loader (it unpickles)
    obs, info = env.reset(seed=9)
    wobs, _ = wrapped.reset(seed=9)
    policy.reset()
    for _ in range(6):
        action = policy.act(obs, info)
        expected, _ = reference.predict(wobs, deterministic=True)
        assert action == int(expected)
        obs, _, _, _, info = env.step(action)
        wobs, *_ = wrapped.step(action)


def _rewrite_member(src: Path, dst: Path, name: str, data: bytes) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item, data if item.filename == name else zin.read(item.filename))


def test_an_unknown_pickled_entry_is_refused_unexecuted(trained, tmp_path, make_env):
    import pickle

    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    with zipfile.ZipFile(trained.final) as zf:
        data = json.loads(zf.read("data"))
        meta = json.loads(zf.read(META_MEMBER))
    data["sneaky"] = {":serialized:": base64.b64encode(pickle.dumps(Payload())).decode()}
    blob = json.dumps(data).encode()
    import hashlib

    meta["sha256"]["data"] = hashlib.sha256(blob).hexdigest()  # even with a matching digest
    forged = tmp_path / "forged.zip"
    step = tmp_path / "step.zip"
    _rewrite_member(trained.final, step, "data", blob)
    _rewrite_member(step, forged, META_MEMBER, json.dumps(meta).encode())
    with pytest.raises(ValueError, match="'sneaky' is stored as a pickle"):
        load_policy(forged, make_env())
    assert not marker.exists()


def test_missing_altered_or_corrupt_agent_files(trained, tmp_path, make_env):
    env = make_env()
    with pytest.raises(FileNotFoundError, match="agent file not found"):
        load_policy(tmp_path / "none.zip", env)
    truncated = tmp_path / "truncated.zip"
    truncated.write_bytes(trained.final.read_bytes()[:5000])
    with pytest.raises(ValueError, match="not a trained-agent file|damaged"):
        load_policy(truncated, env)
    altered = tmp_path / "altered.zip"
    with zipfile.ZipFile(trained.final) as zf:
        weights = bytearray(zf.read("policy.pth"))
    weights[-100] ^= 0xFF
    _rewrite_member(trained.final, altered, "policy.pth", bytes(weights))
    with pytest.raises(ValueError, match="'policy.pth' fails its SHA-256 check"):
        load_policy(altered, env)
    foreign = tmp_path / "foreign.zip"
    with zipfile.ZipFile(foreign, "w") as zf:
        zf.writestr("data", "{}")
    with pytest.raises(ValueError, match="not a scara-pdm agent file"):
        load_policy(foreign, env)
    # an env whose observations differ from the agent's (dq sensors: other channels)
    with pytest.raises(ValueError, match="channels"):
        load_policy(trained.final, make_env(sensor_mode="dq"))
    assert (
        cli_main(
            [
                "evaluate",
                "--agent",
                f"x={tmp_path / 'none.zip'}",
                "--episodes",
                "2",
                "--out",
                str(tmp_path / "ev"),
            ]
        )
        == 2
    )


def test_policies_resolve_an_agent_file(trained, make_env):
    from agents.policies import resolve_policy

    policy = resolve_policy(str(trained.final), make_env())
    assert policy.name == "ppo_estimator"


_INTERRUPTED = """
import sys
from agents.pretrain import PretrainConfig
from agents.config import load_config
from agents.training import train_agent
cfg = load_config("ppo", total_timesteps=100000, n_envs=1, vec_env="dummy", max_episode_steps=20,
                  eval_freq=0, checkpoint_freq=64, net_arch=(8,))
cfg = cfg.replace(hyperparams={**cfg.hyperparams, "n_steps": 64, "batch_size": 32, "n_epochs": 1},
                  pretrain=PretrainConfig())
train_agent(cfg, sys.argv[1], progress=False, tensorboard=False)
"""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
def test_an_interrupted_training_leaves_only_complete_files(tmp_path, sig):
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-c", _INTERRUPTED, str(tmp_path)],
        cwd=REPO_ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        # a shell's background job ignores SIGINT, and so would the training it starts: give
        # it the default disposition, as in a terminal, however the tests were launched
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    checkpoints = tmp_path / "checkpoints"
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if checkpoints.is_dir() and len(list(checkpoints.glob("agent_*.zip"))) >= 2:
                break
            time.sleep(0.02)
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
        proc.send_signal(sig)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert not (tmp_path / "agent.zip").exists()  # never finished
    files = sorted(checkpoints.glob("agent_*.zip"))
    assert len(files) >= 2
    for f in files:
        assert read_agent_meta(f)["algorithm"] == "ppo"  # complete and unaltered
    if sig == signal.SIGINT:  # a clean interruption removes its temporary file too
        assert not [p for p in tmp_path.rglob(".*") if p.is_file()]
