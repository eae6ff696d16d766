"""``scara-pdm record`` and ``scara-pdm replay``: episodes as Rerun recordings.

``record`` plays one episode of a policy on ScaraCurrent-v0 and writes it to a ``.rrd``
file (optionally streaming it to a running viewer as well); ``replay`` opens a recording in
the Rerun viewer where there is a display, and otherwise says how to open it and what it holds.

``record --out FILE.rrd`` writes ``FILE.partial.rrd`` and renames it onto ``FILE.rrd`` only
when the episode is recorded in full, so an existing ``FILE.rrd`` is never replaced by a
partial one. Ctrl-C or SIGTERM ends the recording under its partial name, says so in one line
on stderr and exits 130 (Ctrl-C) or 143 (SIGTERM); after ``kill -9``, where nothing can run,
the file left behind is the visibly named ``FILE.partial.rrd`` (no hidden temporary file).
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from agents.policies import BASELINE_NAMES, resolve_policy
from predictors.cli import integer_at_least


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``record`` and ``replay`` to ``scara-pdm``."""
    record = subparsers.add_parser(
        "record",
        help="record one episode of a policy as a Rerun .rrd file",
        description="Play one ScaraCurrent-v0 episode of a policy and record it for the Rerun viewer: "
        "the moving robot, every joint's currents and torque, truth, estimator and agent, events.",
    )
    record.add_argument(
        "--policy",
        required=True,
        help=f"a baseline ({', '.join(BASELINE_NAMES)}; NAME:VALUE sets its parameter, "
        "e.g. fixed_interval:100) or a trained-policy file",
    )
    record.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    record.add_argument("--out", type=Path, required=True, help="the .rrd file to write")
    record.add_argument(
        "--sensor-mode",
        default=None,
        help="rms, abc or dq: what the sensors measure (default: a trained policy's own "
        "environment, else rms)",
    )
    record.add_argument(
        "--max-steps",
        type=integer_at_least(1),
        default=None,
        help="end the episode after N steps (default: the environment's limit)",
    )
    record.add_argument(
        "--connect",
        nargs="?",
        const=True,
        default=None,
        metavar="URL",
        help="also stream to a running Rerun viewer at URL (default: the local viewer, port 9876)",
    )
    record.set_defaults(func=_record_interruptible)

    replay = subparsers.add_parser(
        "replay",
        help="open a recorded episode in the Rerun viewer",
        description="Open a .rrd recording in the Rerun viewer where there is a display; "
        "otherwise print how to open it and a summary of what it holds.",
    )
    replay.add_argument("file", type=Path, help="a .rrd file written by `scara-pdm record`")
    replay.add_argument(
        "--no-viewer", action="store_true", help="only print the summary, even with a display"
    )
    replay.set_defaults(func=_replay)


def _record(args: argparse.Namespace) -> int:
    from agents.environments import make_env
    from agents.evaluation import run_episode  # the simulator and numpy stay off --help
    from predictors.filters import anti_pulse_average
    from scara_gym.recording import DEFAULT_VIEWER_URL, RerunRecorder

    kwargs: dict = {"sensor_mode": args.sensor_mode or "rms"}
    if args.policy.partition(":")[0] not in BASELINE_NAMES and Path(args.policy).is_file():
        from agents.agent_io import check_agent_file, read_agent_meta

        # the agent plays on the environment it was trained on (a bad file is refused here)
        check_agent_file(args.policy)
        kwargs = dict(read_agent_meta(args.policy).get("env_kwargs") or {})
        if args.sensor_mode is not None:
            kwargs["sensor_mode"] = args.sensor_mode
            check_agent_file(args.policy, kwargs)
    sensor_mode = kwargs.get("sensor_mode", "rms")
    if args.max_steps is not None:
        kwargs["max_episode_steps"] = args.max_steps
    env = make_env(kwargs)
    try:
        policy = resolve_policy(args.policy, env)
        recorder = RerunRecorder(
            env,
            args.out,
            connect=DEFAULT_VIEWER_URL if args.connect is True else args.connect,
            recording_name=f"{policy.name} seed {args.seed} ({sensor_mode})",
            current_filter=anti_pulse_average,
        )
    except BaseException:
        env.close()
        raise
    with recorder:
        stats = run_episode(recorder, policy, args.seed)
    outcome = f"failure {stats.failure_reason}" if stats.failed else "no failure"
    print(
        f"recorded {policy.name}, seed {args.seed}, sensor mode {sensor_mode}: "
        f"{stats.steps} steps, return {stats.episode_return:.4g}, {outcome}, "
        f"{stats.maintenances} maintenance(s) ({stats.false_alarms} false alarm(s))"
    )
    size_mb = recorder.path.stat().st_size / 1e6
    print(f"wrote {recorder.path} ({size_mb:.1f} MB)")
    print(f"open it with: rerun {recorder.path}   (or: scara-pdm replay {recorder.path})")
    return 0


EXIT_INTERRUPTED = 130  # 128 + SIGINT: what shells report for Ctrl-C
EXIT_TERMINATED = 143  # 128 + SIGTERM


class _Terminated(BaseException):
    """SIGTERM, raised in the main thread so that ``record`` cleans up as after Ctrl-C."""


def _raise_terminated(signum: int, frame: object) -> None:
    raise _Terminated


def _record_interruptible(args: argparse.Namespace) -> int:
    """``record``, where Ctrl-C and SIGTERM end the recording under its partial name."""
    started_s = time.time()
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _raise_terminated) if in_main else None
    try:
        return _record(args)
    except (KeyboardInterrupt, _Terminated) as err:
        why = "SIGTERM" if isinstance(err, _Terminated) else "Ctrl-C"
        print(f"scara-pdm record: {_interrupted(args.out, started_s, why)}", file=sys.stderr)
        return EXIT_TERMINATED if isinstance(err, _Terminated) else EXIT_INTERRUPTED
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


def _interrupted(out: Path, started_s: float, why: str) -> str:
    """One line on what an interrupted ``record`` left on disk."""
    from scara_gym.recording import partial_path  # the simulator stays off --help

    def written(path: Path) -> bool:  # by this command, not before it
        return path.is_file() and path.stat().st_mtime >= started_s

    partial = partial_path(out)
    if written(partial):
        kept = f"{out} was left as it was" if out.exists() else f"no {out} was written"
        return f"interrupted by {why}: the recording so far is in {partial} (partial); {kept}"
    if written(out):
        return f"interrupted by {why} after the recording was complete: {out}"
    return f"interrupted by {why} before recording began: nothing written"


def _replay(args: argparse.Namespace) -> int:
    from scara_gym.envs.scara_current import display_available  # the simulator stays off --help
    from scara_gym.recording import describe_rrd, read_rrd

    contents = read_rrd(args.file)
    print(describe_rrd(contents))
    if not args.no_viewer and display_available():
        subprocess.Popen(
            [sys.executable, "-m", "rerun_cli", str(args.file)],
            start_new_session=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        print(f"opening {args.file} in the Rerun viewer")
    else:
        print(
            f"no display here: open the file where there is one with `rerun {args.file}` "
            "(pip install 'scara-pdm[rerun]'), or drop it into a Rerun 0.41 viewer"
        )
    return 0
