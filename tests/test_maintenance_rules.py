"""Maintenance rules on recorded cycles (:mod:`agents.maintenance_rules`): the counterfactual
bookkeeping on hand-made records."""

from __future__ import annotations

import numpy as np
import pytest

from agents.maintenance_rules import (
    Records,
    first_maintain,
    linear_readout,
    renewal_return,
)


def records_of(lengths, failed, throughput=0.5) -> Records:
    """Cycles of ``lengths`` periods whose wear rises from 0 to 1 on every joint."""
    cycle = np.concatenate([np.full(n, i) for i, n in enumerate(lengths)])
    wear = np.concatenate([np.linspace(0.0, 1.0, n) for n in lengths])[:, None] * np.ones(4)
    return Records(
        features={},
        columns=np.zeros((len(wear), 4, 6)),
        wear=wear.astype(np.float32),
        demag=np.zeros_like(wear),
        cycle=cycle,
        length=np.asarray(lengths),
        failed=np.asarray(failed),
        throughput_per_period=throughput,
    )


def test_first_maintain_is_the_first_fire_of_each_cycle():
    records = records_of([5, 4, 3], [True, True, False])
    fire = np.zeros(12, dtype=bool)
    fire[[2, 3]] = True  # cycle 0 (rows 0-4) fires at its periods 2 and 3
    fire[8] = True  # cycle 1 (rows 5-8) at its period 3; cycle 2 (rows 9-11) never
    life, failed = first_maintain(records, fire)
    np.testing.assert_array_equal(life, [2, 3, 3])
    # cycles 0 and 1 are maintained before they fail; cycle 2 reached the horizon
    np.testing.assert_array_equal(failed, [False, False, False])
    life, failed = first_maintain(records, np.zeros(12, dtype=bool))
    np.testing.assert_array_equal(life, [5, 4, 3])
    np.testing.assert_array_equal(failed, [True, True, False])


def test_renewal_return_counts_throughput_downtime_and_costs():
    records = records_of([10], [True], throughput=1.0)
    rng = np.random.default_rng(0)
    # maintained after 10 periods each time: 10 earned, 10 paid, 5 periods down, ... horizon 30:
    # 10 - 10 (t=15) + 10 - 10 (t=30) -> 0
    got = renewal_return(np.array([10]), np.array([False]), records, 30, 5, 10.0, 200.0, rng)
    assert got == pytest.approx(0.0)
    # a failure at period 10 ends the episode: 10 - 200
    got = renewal_return(np.array([10]), np.array([True]), records, 30, 5, 10.0, 200.0, rng)
    assert got == pytest.approx(-190.0)
    # a life beyond the horizon earns the horizon's throughput
    got = renewal_return(np.array([50]), np.array([True]), records, 30, 5, 10.0, 200.0, rng)
    assert got == pytest.approx(30.0)


def test_linear_readout_fits_each_joint_on_its_ready_periods():
    """Exactly linear columns give their coefficients back; periods whose references are not
    complete (all columns but the constant 0) stay out of the fit."""
    rng = np.random.default_rng(0)
    columns = rng.normal(size=(200, 4, 3))
    columns[..., -1] = 1.0
    truth = np.array([[0.5, -0.2, 0.1], [1.0, 0.0, 0.0], [0.0, 2.0, -0.3], [0.3, 0.3, 0.3]])
    wear = np.einsum("pjn,jn->pj", columns, truth)
    columns[:20, :, :-1] = 0.0
    wear[:20] = 9.0  # would pull the fit if those periods counted
    np.testing.assert_allclose(linear_readout(columns, wear), truth, atol=1e-9)


def test_records_and_the_renewal_estimate_refuse_what_does_not_add_up():
    """Cycle lengths that do not sum to the periods, fire flags of another length and a
    horizon of no period are refused with the parameter named."""
    records = records_of([5, 4], [True, False])
    with pytest.raises(ValueError, match="cycle lengths"):
        Records(**{**records.__dict__, "length": np.asarray([5, 5])})
    with pytest.raises(ValueError, match="fire"):
        first_maintain(records, np.zeros(8, dtype=bool))
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="horizon"):
        renewal_return(np.array([5]), np.array([False]), records, 0, 5, 10.0, 200.0, rng)
