"""Data safety of recordings: a partial recording never replaces a complete one, keeps a name
that says it is partial, leaves no hidden temporary file, and a broken .rrd file is refused
in one line that names it."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import pytest

from agents.cli import main as cli_main
from scara_gym.recording import RerunRecorder, partial_path, read_rrd

pytest.importorskip("rerun")

REPO = Path(__file__).resolve().parents[1]
INTERRUPT_AT_STEP = 3
APPEAR_TIMEOUT_S = 120.0
EXIT_TIMEOUT_S = 60.0
EPISODE_UNDER_WAY_BYTES = 100_000  # more than the layout and static geometry take


@pytest.fixture(scope="module")
def complete_rrd(tmp_path_factory) -> Path:
    """A short, complete recording to stand for the one a user already has."""
    path = tmp_path_factory.mktemp("complete") / "kept.rrd"
    with RerunRecorder(gym.make("ScaraCurrent-v0", max_episode_steps=1), path) as env:
        env.reset(seed=5)
        env.step(0)
    return path


def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


class _Interrupting:
    """Actions that press Ctrl-C after ``at_step`` steps."""

    def __init__(self, at_step: int) -> None:
        self.at_step, self.steps = at_step, 0

    def __call__(self) -> int:
        self.steps += 1
        if self.steps > self.at_step:
            raise KeyboardInterrupt
        return 0


def _start_record(out: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "agents.cli", "record", "--policy", "always_slow"]
    cmd += ["--out", str(out), "--max-steps", "5000"]
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.Popen(
        cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def _wait_for_data(path: Path, proc: subprocess.Popen) -> None:
    """Until the recording has written the episode's first rows under its partial name."""
    deadline = time.monotonic() + APPEAR_TIMEOUT_S
    while not (path.is_file() and path.stat().st_size > EPISODE_UNDER_WAY_BYTES):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            _, err = proc.communicate()
            pytest.fail(f"no data in {path}: rc {proc.returncode}, {err[-2000:]}")
        time.sleep(0.05)


def test_an_interrupted_recording_keeps_the_complete_one_and_a_readable_partial(
    complete_rrd, tmp_path
):
    out = tmp_path / "episode.rrd"
    shutil.copyfile(complete_rrd, out)
    before = out.read_bytes()
    act = _Interrupting(INTERRUPT_AT_STEP)
    with pytest.raises(KeyboardInterrupt):
        with RerunRecorder(gym.make("ScaraCurrent-v0"), out) as env:
            env.reset(seed=0)
            while True:
                env.step(act())
    assert out.read_bytes() == before
    assert _names(tmp_path) == ["episode.partial.rrd", "episode.rrd"]  # nothing hidden
    partial = read_rrd(partial_path(out))
    assert partial.texts()[-1].startswith("episode 1 ends after 3 steps: recording interrupted")
    assert partial.temporal["/truth/health"].column("step").to_pylist() == [0, 1, 2, 3]


def test_a_clean_record_replaces_the_file_and_leaves_nothing_else(complete_rrd, tmp_path, capsys):
    out = tmp_path / "episode.rrd"
    shutil.copyfile(complete_rrd, out)
    args = ["record", "--policy", "always_slow", "--out", str(out), "--max-steps", "2"]
    assert cli_main(args) == 0
    assert _names(tmp_path) == ["episode.rrd"]
    assert read_rrd(out).recording_id != read_rrd(complete_rrd).recording_id
    assert "wrote" in capsys.readouterr().out


def test_a_recorder_closed_before_recording_leaves_no_file(tmp_path):
    env = RerunRecorder(gym.make("ScaraCurrent-v0"), tmp_path / "never.rrd")
    assert _names(tmp_path) == ["never.partial.rrd"]  # the in-progress name, visible
    env.close()
    assert _names(tmp_path) == []


def test_record_stopped_by_ctrl_c_sigterm_or_kill_keeps_the_complete_file(complete_rrd, tmp_path):
    """Three ``record`` runs at once onto existing files, stopped three ways partway through."""
    runs = {}
    try:
        for name, signum in (
            ("ctrl-c", signal.SIGINT),
            ("sigterm", signal.SIGTERM),
            ("kill", None),
        ):
            folder = tmp_path / name
            folder.mkdir()
            out = folder / "episode.rrd"
            shutil.copyfile(complete_rrd, out)
            runs[name] = (signum, out, _start_record(out))
        for signum, out, proc in runs.values():
            _wait_for_data(partial_path(out), proc)
            if signum is None:
                proc.kill()  # kill -9
            else:
                proc.send_signal(signum)
    except BaseException:
        for _, _, proc in runs.values():
            proc.kill()
            proc.communicate()
        raise
    before = complete_rrd.read_bytes()
    for name, (signum, out, proc) in runs.items():
        _, err = proc.communicate(timeout=EXIT_TIMEOUT_S)
        assert out.read_bytes() == before, name
        assert _names(out.parent) == ["episode.partial.rrd", "episode.rrd"], name  # none hidden
        if signum is None:  # nothing could run: the file says it is partial, and is refused
            with pytest.raises(ValueError, match=r"partial\.rrd' is not a readable, complete"):
                read_rrd(partial_path(out))
            continue
        assert proc.returncode == (130 if signum == signal.SIGINT else 143), name
        assert err.strip().count("\n") == 0, err
        assert f"{partial_path(out)} (partial); {out} was left as it was" in err, err
        assert any("recording interrupted" in t for t in read_rrd(partial_path(out)).texts())


def test_broken_recordings_are_refused_in_one_line_naming_the_file(complete_rrd, tmp_path, capsys):
    garbage = tmp_path / "garbage.rrd"
    garbage.write_bytes(b"not a recording at all\n" * 50)
    cut = tmp_path / "cut.rrd"
    data = complete_rrd.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    empty = tmp_path / "empty.rrd"
    empty.write_bytes(b"")
    for path in (garbage, cut, empty):
        with pytest.raises(ValueError, match=rf"{path.name}' is not a readable, complete Rerun"):
            read_rrd(path)
        assert cli_main(["replay", "--no-viewer", str(path)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("scara-pdm replay: error: ") and err.count("\n") == 1, err
        assert str(path) in err
    missing = tmp_path / "missing.rrd"
    with pytest.raises(FileNotFoundError, match="missing.rrd"):
        read_rrd(missing)
