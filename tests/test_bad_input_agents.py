"""Bad input to the agents' commands ends in one line naming the key, file or option and its
valid range, before any work starts, and never costs an earlier run its files (issue 38's
battery: the agents side)."""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from agent_helpers import REPO_ROOT

from agents.cli import main

#: A PPO config that trains in seconds (one env, short episodes, no warm start).
TINY = """algorithm = "ppo"
total_timesteps = {timesteps}
n_envs = 1
vec_env = "dummy"
max_episode_steps = 20
eval_freq = 0
checkpoint_freq = 0
net_arch = [8]
[env]
randomize = true
{env}
[ppo]
{ppo}
"""
TINY_PPO = {"n_steps": "64", "batch_size": "32", "n_epochs": "1"}


def tiny_toml(tmp_path: Path, env: str = "", ppo: str = "", timesteps: int = 128) -> Path:
    """:data:`TINY` with one more ``[env]`` line and one ``[ppo]`` line (``key = value``,
    replacing the tiny value of that key)."""
    table = dict(TINY_PPO)
    if ppo:
        key, _, value = ppo.partition("=")
        table[key.strip()] = value.strip()
    lines = "\n".join(f"{k} = {v}" for k, v in table.items())
    path = tmp_path / "tiny.toml"
    path.write_text(TINY.format(env=env, ppo=lines, timesteps=timesteps))
    return path


def digests(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` (hidden ones too) and its SHA-256."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def one_line_error(capsys, *needles: str) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, err
    return err


@pytest.fixture
def earlier_run(tmp_path, trained) -> Path:
    """A copy of a complete run folder (agent.zip, best.zip, checkpoints, config.json, ...)."""
    return Path(shutil.copytree(trained.out_dir, tmp_path / "run"))


# --------------------------------------------------------------------------------------
# train: the config is checked whole before anything is written
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("env", "ppo", "needles"),
    [
        ("warp = 9", "", ("[env]", "warp", "valid:", "sensor_mode")),
        ('sensor_mode = "xyz"', "", ("[env]", "sensor_mode", "'dq'")),
        ("", "batch_size = 0", ("[ppo] batch_size", ">= 2", "got 0")),
        ("", 'clip_range = "0.1"', ("[ppo] clip_range", "> 0", "'0.1'")),
        ("", "gamma = 1.5", ("[ppo] gamma", "(0, 1]", "1.5")),
        ("", "learning_rate = -1", ("[ppo] learning_rate", "> 0")),
        ("", "gae_lambda = 2", ("[ppo] gae_lambda", "[0, 1]")),
        ("", "ent_coef = -0.1", ("[ppo] ent_coef", ">= 0")),
        ("", "warp = 1", ("[ppo]", "'warp'", "allowed:", "gamma")),
        ("", "n_steps = 1", ("[ppo]", "n_steps")),  # only building the model finds this one
    ],
    ids=[
        "env-unknown",
        "env-value",
        "batch_size",
        "clip_range-str",
        "gamma",
        "learning_rate",
        "gae_lambda",
        "ent_coef",
        "ppo-unknown",
        "n_steps-model",
    ],
)
def test_a_bad_config_table_is_refused_naming_its_key_before_the_out_folder_is_made(
    tmp_path, capsys, env, ppo, needles
):
    config = tiny_toml(tmp_path, env=env, ppo=ppo)
    out = tmp_path / "out"
    assert main(["train", "--no-progress", "--config", str(config), "--out", str(out)]) == 2
    one_line_error(capsys, "scara-pdm train: error:", *needles)
    assert not out.exists()


@pytest.mark.parametrize("ppo", ["learning_rate = -1", "batch_size = 0", "n_steps = 1"])
def test_a_failing_config_leaves_an_earlier_run_byte_identical(tmp_path, capsys, earlier_run, ppo):
    before = digests(earlier_run)
    config = tiny_toml(tmp_path, ppo=ppo)
    assert main(["train", "--no-progress", "--config", str(config), "--out", str(earlier_run)]) == 2
    one_line_error(capsys, "[ppo]")
    assert digests(earlier_run) == before


@pytest.mark.parametrize(
    "content",
    ['algorithm = "ppo"\n'.encode("utf-16"), bytes(range(256)) * 4],
    ids=["utf-16", "binary"],
)
def test_a_config_file_that_is_not_utf8_toml_is_named(tmp_path, capsys, content):
    config = tmp_path / "bad.toml"
    config.write_bytes(content)
    assert main(["train", "--config", str(config), "--out", str(tmp_path / "out")]) == 2
    one_line_error(capsys, str(config), "UTF-8")


@pytest.mark.parametrize(
    ("source", "overrides", "match"),
    [
        ("ppo", {"hyperparams": {"gamma": -3}}, r"\[ppo\] gamma must be a number in \(0, 1\]"),
        ("ppo", {"hyperparams": {"n_epochs": 0}}, r"\[ppo\] n_epochs must be an integer >= 1"),
        ("ppo", {"hyperparams": {"vf_coef": float("nan")}}, r"\[ppo\] vf_coef"),
        ("dqn", {"hyperparams": {"tau": 0}}, r"\[dqn\] tau must be a number in \(0, 1\]"),
        ("dqn", {"hyperparams": {"exploration_final_eps": 2}}, r"exploration_final_eps"),
        ("dqn", {"hyperparams": {"train_freq": [4, "weeks"]}}, r"train_freq .* 'episode'"),
        ("dqn", {"hyperparams": {"clip_range": 0.2}}, r"\[dqn\] .*'clip_range'.*allowed"),
        ("ppo", {"env": {"warp": 9}}, r"\[env\] .*'warp'"),
        (123, {}, r"config must be a config name .* got 123"),
    ],
    ids=["gamma", "n_epochs", "nan", "tau", "eps", "train_freq", "dqn-unknown", "env", "int"],
)
def test_load_config_refuses_bad_values_naming_them(source, overrides, match):
    from agents.config import load_config

    with pytest.raises(ValueError, match=match):
        load_config(source, **overrides)


def test_the_shipped_configs_and_their_algorithm_switch_still_load():
    from agents.config import CONFIG_DIR, load_config

    for path in sorted(CONFIG_DIR.glob("*.toml")):
        load_config(path)
        load_config(path, algorithm="dqn")


# --------------------------------------------------------------------------------------
# train over an earlier run: replaced only by a complete new one
# --------------------------------------------------------------------------------------
def test_a_complete_run_replaces_an_earlier_one_whole_and_no_tensorboard_line(
    tmp_path, capsys, earlier_run
):
    config = tiny_toml(tmp_path)
    args = ["train", "--no-progress", "--no-tensorboard", "--config", str(config)]
    assert main([*args, "--out", str(earlier_run)]) == 0
    out = capsys.readouterr().out
    assert "TensorBoard" not in out and not (earlier_run / "tb").exists()
    from agents.agent_io import read_agent_meta

    assert read_agent_meta(earlier_run / "agent.zip")["timesteps"] == 128
    assert '"total_timesteps": 128' in (earlier_run / "config.json").read_text()
    # the earlier run's validation files are not left beside an agent they do not describe
    assert not (earlier_run / "best.zip").exists()
    assert not (earlier_run / "validation.json").exists()
    assert not list(earlier_run.glob(".*"))


_TRAIN_CLI = "import sys; from agents.cli import main; sys.exit(main(sys.argv[1:]))"


def _interrupt_when(proc: subprocess.Popen, started, timeout_s: float = 120) -> None:
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline and proc.poll() is None and not started():
            time.sleep(0.05)
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()


def _cli(args: list[str], **kwargs) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", _TRAIN_CLI, *args],
        cwd=REPO_ROOT,
        env=dict(os.environ, PYTHONPATH=str(REPO_ROOT), MUJOCO_GL="egl"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        # a background job ignores SIGINT: give it the default disposition, as in a terminal
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        **kwargs,
    )


def test_ctrl_c_during_training_over_an_earlier_run_keeps_that_run_byte_identical(
    tmp_path, earlier_run
):
    before = digests(earlier_run)
    config = tiny_toml(tmp_path, timesteps=10_000_000)
    proc = _cli(["train", "--no-progress", "--no-tensorboard", "--config", str(config),
                 "--out", str(earlier_run)])  # fmt: skip
    _interrupt_when(proc, lambda: any(earlier_run.glob(".run-*/config.json")))
    err = proc.stderr.read().decode().strip()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "kept as it was" in err, err
    partial = [p for p in earlier_run.glob(".run-*") if p.is_dir()]
    assert len(partial) == 1 and str(partial[0]) in err
    assert {k: v for k, v in digests(earlier_run).items() if not k.startswith(".run-")} == before


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_ctrl_c_that_a_c_callback_swallows_is_raised_again():
    """A Ctrl-C that lands in a ctypes callback (Numba's JIT cache notifying llvmlite, the
    first time a compiled loop runs) is dropped by ctypes; under the CLI it is raised again
    at the next Python line, so that ``train`` stops instead of training on."""
    import ctypes

    from agents.cli import ctrl_c_not_swallowed

    @ctypes.CFUNCTYPE(None)
    def callback() -> None:
        raise KeyboardInterrupt

    callback()  # alone, ctypes prints "Exception ignored" and goes on
    reached = []
    with pytest.raises(KeyboardInterrupt), ctrl_c_not_swallowed():
        callback()
        for _ in range(500):  # the main thread going on with its own Python code
            time.sleep(0.01)
            reached.append(1)
    assert len(reached) < 500
    before = sys.unraisablehook
    with ctrl_c_not_swallowed():
        pass
    assert sys.unraisablehook is before


# --------------------------------------------------------------------------------------
# agents loaded onto another environment than their own
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "needles"),
    [
        ({"sensor_mode": "dq"}, ("sensor_mode='rms'", "sensor_mode='dq'")),
        ({"command_observation": True}, ("command_observation=False", "command_observation=True")),
        ({"adc_rate": 480.0}, ("adc_rate=240", "adc_rate=480")),
    ],
    ids=["sensor_mode", "command_observation", "adc_rate"],
)
def test_an_agent_is_refused_in_an_environment_unlike_its_own(trained, kwargs, needles):
    import gymnasium as gym

    from agents.agent_io import check_agent_file, load_policy

    for load in (
        lambda: check_agent_file(trained.final, kwargs),
        lambda: load_policy(trained.final, gym.make("ScaraCurrent-v0", **kwargs)),
    ):
        with pytest.raises(ValueError) as err:
            load()
        assert str(trained.final) in str(err.value)
        for needle in needles:
            assert needle in str(err.value)


def test_record_refuses_an_agent_on_another_sensor_mode(tmp_path, capsys, trained):
    out = tmp_path / "r.rrd"
    args = ["record", "--policy", str(trained.final), "--sensor-mode", "dq", "--out", str(out)]
    assert main([*args, "--max-steps", "2"]) == 2
    one_line_error(capsys, "sensor_mode='rms'", "sensor_mode='dq'")
    assert not out.exists()


# --------------------------------------------------------------------------------------
# evaluate's agent names, and --workers everywhere
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("agents", "needles"),
    [
        (["oracle=a.zip"], ("['oracle']", "run_to_failure")),
        (["fixed_interval=a.zip", "ok=b.zip"], ("['fixed_interval']",)),
        (["a=a.zip", "a=b.zip"], ("--agent NAME must be different",)),
    ],
    ids=["oracle", "baseline", "duplicate"],
)
def test_evaluate_refuses_an_agent_name_that_is_taken(tmp_path, capsys, agents, needles):
    out = tmp_path / "ev"
    args = ["evaluate", "--episodes", "2", "--out", str(out)]
    for item in agents:
        args += ["--agent", item]
    assert main(args) == 2
    one_line_error(capsys, *needles)
    assert not out.exists()


@pytest.mark.parametrize("command", ["evaluate", "demo"])
@pytest.mark.parametrize("workers", ["0", "100000", "two"])
def test_workers_outside_one_to_four_per_cpu_are_refused(tmp_path, capsys, command, workers):
    from agents.workers import max_workers

    out = tmp_path / "out"
    with pytest.raises(SystemExit) as stop:
        main([command, "--workers", workers, "--out", str(out)])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "--workers" in err and f"1..{max_workers()}" in err and "per CPU" in err
    assert not out.exists()


def test_the_workers_bound_holds_in_the_library_too(tmp_path):
    from agents.evaluate import EvaluationSettings
    from agents.pipeline import run_pipeline
    from agents.policy_specs import run_specs
    from agents.workers import max_workers

    with pytest.raises(ValueError, match=rf"workers must be an integer in 1\.\.{max_workers()}"):
        EvaluationSettings(workers=max_workers() + 1)
    with pytest.raises(ValueError, match="workers"):
        run_specs([], [0], {}, 5, workers=0)
    with pytest.raises(ValueError, match="workers"):
        run_pipeline("demo", tmp_path / "demo", workers=0)
    assert not (tmp_path / "demo").exists()


# --------------------------------------------------------------------------------------
# cli main: Ctrl-C and unwritable outputs in one line
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("workers", ["1", "2"])
def test_ctrl_c_during_evaluate_is_one_line_and_exit_130_with_nothing_written(tmp_path, workers):
    out = tmp_path / "ev"
    args = ["evaluate", "--episodes", "4", "--tuning-episodes", "2", "--workers", workers]
    proc = _cli([*args, "--max-episode-steps", "600", "--out", str(out)])
    seen = bytearray()

    def started() -> bool:  # the progress bar (on stderr) shows the episodes have begun
        os.set_blocking(proc.stderr.fileno(), False)
        seen.extend(proc.stderr.read() or b"")
        return b"tuning baselines" in seen

    _interrupt_when(proc, started)
    os.set_blocking(proc.stderr.fileno(), True)
    err = (bytes(seen) + proc.stderr.read()).decode()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and err.strip().splitlines()[-1].endswith(
        "scara-pdm evaluate: interrupted"
    ), err
    assert not out.exists() or not [p for p in out.rglob("*") if p.is_file()]


def test_after_ctrl_c_a_finalizer_that_fails_at_shutdown_prints_nothing(monkeypatch, capsys):
    """Ctrl-C can leave a half-built object (llvmlite's, while numba compiles) whose finalizer
    fails at shutdown: its "Exception ignored" traceback would follow the one-line message."""
    import agents.commands

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(sys, "unraisablehook", sys.unraisablehook)  # restored after the test
    monkeypatch.setattr(agents.commands, "_evaluate", interrupted)
    assert main(["evaluate"]) == 130

    class HalfBuilt:
        def __del__(self):
            raise AttributeError("no attribute '_as_parameter_'")

    HalfBuilt()
    assert capsys.readouterr().err == "scara-pdm evaluate: interrupted\n"


def test_an_output_path_that_is_a_folder_is_one_line(tmp_path, capsys):
    log = tmp_path / "log.csv"
    log.write_text("time,I1,I2,label\n" + "".join(f"{i / 20},0.1,-0.2,0\n" for i in range(200)))
    target = tmp_path / "adir.npz"
    target.mkdir()
    args = ["dataset", "--from-log", str(log), "--label-column", "label"]
    assert main([*args, "--time-column", "time", "--out", str(target)]) == 2
    one_line_error(capsys, "scara-pdm dataset: error:", str(target))
    assert target.is_dir() and not list(target.iterdir())


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"grids": {"fixed_interval": (float("nan"),)}}, "fixed_interval grid's candidates"),
        ({"grids": {"fixed_interval": (-5, 0)}}, r"fixed_interval grid's candidates .*\(0, inf\)"),
        ({"grids": {"oracle": (7.0,)}}, r"oracle grid's candidates .*\(0, 1\)"),
        ({"grids": {"rms_threshold": (0.5,)}}, r"rms_threshold grid's candidates .*\(1, inf\)"),
        ({"grids": {"oracle": "0.9"}}, "oracle grid must be a sequence"),
        ({"env": {"sensor_mode": "rms", "warp": 1}}, r"env has unknown .*\['warp'\]"),
        ({"env": "rms"}, "env must be a table of ScaraCurrent-v0 arguments"),
    ],
)
def test_evaluation_settings_refuse_grids_and_environments_out_of_range(changes, match):
    from agents.evaluate import EvaluationSettings

    with pytest.raises(ValueError, match=match):
        EvaluationSettings(**changes)
    EvaluationSettings(grids={"oracle": (0.9, 0.95), "fixed_interval": (1, 80)})
