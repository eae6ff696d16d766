"""The counterfactual bookkeeping of ``benchmarks/maintenance_rules.py`` on hand-made records."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "maintenance_rules.py"


@pytest.fixture(scope="module")
def rules():
    spec = importlib.util.spec_from_file_location("maintenance_rules", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass looks its module up
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        del sys.modules[spec.name]


def _records(rules, lengths, failed, throughput=0.5):
    cycle = np.concatenate([np.full(n, i) for i, n in enumerate(lengths)])
    wear = np.concatenate([np.linspace(0.0, 1.0, n) for n in lengths])[:, None] * np.ones(4)
    return rules.Records(
        features={},
        columns=np.zeros((len(wear), 4, 6)),
        wear=wear.astype(np.float32),
        demag=np.zeros_like(wear),
        cycle=cycle,
        length=np.asarray(lengths),
        failed=np.asarray(failed),
        throughput_per_period=throughput,
    )


def test_first_maintain_is_the_first_fire_of_each_cycle(rules):
    records = _records(rules, [5, 4, 3], [True, True, False])
    fire = np.zeros(12, dtype=bool)
    fire[[2, 3]] = True  # cycle 0 (rows 0-4) fires at its periods 2 and 3
    fire[8] = True  # cycle 1 (rows 5-8) at its period 3; cycle 2 (rows 9-11) never
    life, failed = rules.first_maintain(records, fire)
    np.testing.assert_array_equal(life, [2, 3, 3])
    # cycles 0 and 1 are maintained before they fail; cycle 2 reached the horizon
    np.testing.assert_array_equal(failed, [False, False, False])
    life, failed = rules.first_maintain(records, np.zeros(12, dtype=bool))
    np.testing.assert_array_equal(life, [5, 4, 3])
    np.testing.assert_array_equal(failed, [True, True, False])


def test_renewal_return_counts_throughput_downtime_and_costs(rules):
    records = _records(rules, [10], [True], throughput=1.0)
    rng = np.random.default_rng(0)
    # maintained after 10 periods each time: 10 earned, 10 paid, 5 periods down, ... horizon 30:
    # 10 - 10 (t=15) + 10 - 10 (t=30) -> 0
    got = rules.renewal_return(np.array([10]), np.array([False]), records, 30, 5, 10.0, 200.0, rng)
    assert got == pytest.approx(0.0)
    # a failure at period 10 ends the episode: 10 - 200
    got = rules.renewal_return(np.array([10]), np.array([True]), records, 30, 5, 10.0, 200.0, rng)
    assert got == pytest.approx(-190.0)
    # a life beyond the horizon earns the horizon's throughput
    got = rules.renewal_return(np.array([50]), np.array([True]), records, 30, 5, 10.0, 200.0, rng)
    assert got == pytest.approx(30.0)


def test_readout_errors_split_robot_to_robot_from_within_a_cycle(rules):
    """An estimate off by a constant per cycle has spread between cycles only; noise within a
    cycle shows within; periods below the wear, or of the other magnet state, are left out."""
    records = _records(rules, [40, 40, 40], [True, True, True])
    records.demag[:, 1] = 1.0  # J2 demagnetises in every cycle
    offsets = np.array([-0.1, 0.0, 0.1])[records.cycle]
    noise = np.tile([0.05, -0.05], 60)
    estimate = records.wear + offsets[:, None] + noise[:, None] * np.array([0, 0, 1, 0])
    rows = rules.readout_errors(records, estimate, min_wear=0.5)
    by = {(r["joint"], r["demag"]): r for r in rows}
    assert set(by) == {("J1", False), ("J2", True), ("J3", False), ("J4", False)}
    j1 = by[("J1", False)]
    assert j1["bias"] == pytest.approx(0.0, abs=1e-6)
    assert j1["between_sd"] == pytest.approx(np.std([-0.1, 0.0, 0.1]), abs=1e-6)
    assert j1["within_sd"] == pytest.approx(0.0, abs=1e-6)
    assert j1["cycles"] == 3 and j1["periods"] == int(np.sum(records.wear[:, 0] >= 0.5))
    j3 = by[("J3", False)]
    assert j3["within_sd"] == pytest.approx(0.05, abs=2e-3)
    assert j3["between_sd"] == pytest.approx(j1["between_sd"], abs=2e-3)


def test_linear_readout_fits_each_joint_on_its_ready_periods(rules):
    """Exactly linear columns give their coefficients back; periods whose references are not
    complete (all columns but the constant 0) stay out of the fit."""
    rng = np.random.default_rng(0)
    columns = rng.normal(size=(200, 4, 3))
    columns[..., -1] = 1.0
    truth = np.array([[0.5, -0.2, 0.1], [1.0, 0.0, 0.0], [0.0, 2.0, -0.3], [0.3, 0.3, 0.3]])
    wear = np.einsum("pjn,jn->pj", columns, truth)
    columns[:20, :, :-1] = 0.0
    wear[:20] = 9.0  # would pull the fit if those periods counted
    np.testing.assert_allclose(rules.linear_readout(columns, wear), truth, atol=1e-9)
