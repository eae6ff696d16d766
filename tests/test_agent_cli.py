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
