"""The command line of the agents: its train, evaluate and demo commands."""

from __future__ import annotations

import pytest

from agents.cli import main as cli_main


def test_cli_lists_the_agent_commands(capsys):
    from agents.cli import build_parser

    parser = build_parser()
    for command in ("train", "evaluate", "demo"):
        with pytest.raises(SystemExit) as info:
            parser.parse_args([command, "--help"])
        assert info.value.code == 0
    assert "--preset" in capsys.readouterr().out
    assert cli_main(["train", "--config", "nope"]) == 2


def test_train_demo_and_the_pipeline_default_to_the_recommended_health_config():
    import inspect

    from agents import RECOMMENDED_CONFIG
    from agents.cli import build_parser
    from agents.config import load_config
    from agents.pipeline import run_pipeline

    parser = build_parser()
    assert parser.parse_args(["train"]).config == RECOMMENDED_CONFIG
    assert parser.parse_args(["demo"]).config == RECOMMENDED_CONFIG
    assert inspect.signature(run_pipeline).parameters["config"].default == RECOMMENDED_CONFIG
    assert load_config(RECOMMENDED_CONFIG).estimator == "health"


def test_evaluate_plays_on_the_environment_its_agents_were_trained_on(tmp_path, capsys):
    """A dq agent is evaluated on dq robots (the baselines too), without an option to say so;
    agents of two environments are refused before any episode."""
    import json

    from agent_helpers import tiny_config

    from agents.training import train_agent

    env = {"randomize": True, "sensor_mode": "dq", "command_observation": True}
    dq = train_agent(tiny_config(env=env), tmp_path / "dq", progress=False, tensorboard=False)
    rms = train_agent(tiny_config(), tmp_path / "rms", progress=False, tensorboard=False)
    sizes = ["--episodes", "2", "--tuning-episodes", "1", "--workers", "1"]
    sizes += ["--max-episode-steps", "5", "--no-progress"]
    out = tmp_path / "evaluation"
    assert cli_main(["evaluate", *sizes, "--agent", f"dq={dq.final}", "--out", str(out)]) == 0
    result = json.loads((out / "evaluation.json").read_text())
    assert result["settings"]["env"] == env
    far = tmp_path / "out_of_range"
    oor = ["evaluate", *sizes, "--agent", f"dq={dq.final}", "--out-of-range", "--out", str(far)]
    capsys.readouterr()
    assert cli_main(oor) == 0
    assert "(outside the training ranges)" in " ".join(capsys.readouterr().out.split())
    played = json.loads((far / "evaluation.json").read_text())["settings"]["env"]
    assert played["sensor_mode"] == "dq" and played["randomization"]["payload_kg"] == [3.5, 4.0]
    assert played["faults"]["wear"]["rate"] == [2.5, 4.0]
    mixed = ["--agent", f"dq={dq.final}", "--agent", f"rms={rms.final}"]
    capsys.readouterr()
    assert cli_main(["evaluate", *sizes, *mixed, "--out", str(tmp_path / "mixed")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "different environments" in err[0]
    assert not (tmp_path / "mixed").exists()


def test_out_of_range_robots_are_drawn_beyond_the_training_ranges():
    from agents.environments import (
        OUT_OF_RANGE_ROBOTS,
        OUT_OF_RANGE_WEAR_RATE,
        make_env,
        out_of_range,
    )
    from scara_gym.envs.randomization import RandomizationRanges
    from scara_gym.faults.config import FaultConfig

    kwargs = out_of_range({"sensor_mode": "rms"})
    assert kwargs["sensor_mode"] == "rms" and kwargs["randomize"] is True
    env = make_env(kwargs)
    try:
        for seed in range(4):
            env.reset(seed=seed)
            robot = env.unwrapped
            assert OUT_OF_RANGE_ROBOTS["payload_kg"][0] <= robot.payload_kg <= 4.0
            lo, hi = OUT_OF_RANGE_ROBOTS["friction_scale"]
            assert ((robot.friction_scale >= lo) & (robot.friction_scale <= hi)).all()
        assert robot.fault_config.wear.rate == OUT_OF_RANGE_WEAR_RATE
    finally:
        env.close()
    assert RandomizationRanges().friction_scale[1] <= OUT_OF_RANGE_ROBOTS["friction_scale"][0]
    no_obstruction = FaultConfig(obstruction=None)
    assert out_of_range({"faults": no_obstruction})["faults"].obstruction is None
    with pytest.raises(ValueError, match="already sets randomization"):
        out_of_range({"randomization": RandomizationRanges()})
    with pytest.raises(ValueError, match="needs the wear fault process"):
        out_of_range({"faults": False})
