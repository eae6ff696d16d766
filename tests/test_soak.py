"""A shortened soak (``benchmarks/soak.py``) as a slow test: run by ``make test-slow`` in CI."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_soak_with_every_fault_and_randomisation_stays_finite_and_flat() -> None:
    """20,000 random-action steps that rarely maintain, so wear runs to failure in some
    episodes: no non-finite value, no MuJoCo warning, memory flat (the full run: 200,000)."""
    run = subprocess.run(
        [
            sys.executable,
            str(REPO_ROOT / "benchmarks" / "soak.py"),
            "--steps",
            "20000",
            "--maintain-probability",
            "0.002",
        ],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    lines = run.stdout.strip().splitlines()
    assert "non-finite observations or rewards: 0" in lines
    assert any(line.startswith("MuJoCo warnings: 0 ") for line in lines)
    assert lines[-1] == "soak_ok: true", run.stdout
    summary = next(line for line in lines if line.startswith("steps: "))
    failures = int(summary.split(", ")[-1].split()[0])
    assert failures > 0, summary  # the failure path is exercised
