"""The drives' trips: overspeed at once naming the worst joint, overcurrent only after the
time at the limit, carried across periods and cleared by a break or a reset."""

from __future__ import annotations

import numpy as np

from scara_gym.motor.drive_trips import DriveTrips, saturation_runs

DT = 0.001
STEPS = 100  # 0.1 s per period


def trips() -> DriveTrips:
    return DriveTrips(
        speed_limit=np.array([1.0, 2.0, 3.0, 4.0]),
        overspeed_trip=1.2,
        peak_current=np.full((4, 1), 5.0),
        overcurrent_s=0.25,
        physics_dt=DT,
    )


def test_overspeed_trips_at_once_and_names_the_worst_joint():
    t = trips()
    qd = np.zeros((4, STEPS))
    qd[1, 10] = 2.3  # 0.96 of J2's trip speed: no trip
    assert t.check(np.zeros((4, STEPS)), qd) is None
    qd[2, 50] = -3.7  # 1.03 of J3's
    qd[3, 60] = 5.0  # 1.04 of J4's: the worst
    assert t.check(np.zeros((4, STEPS)), qd) == "overspeed:J4"


def test_overcurrent_trips_after_the_time_at_the_limit_across_periods():
    t = trips()
    qd = np.zeros((4, STEPS))
    demand = np.zeros((4, STEPS))
    demand[1] = 5.0  # J2 at its peak for whole periods
    assert t.check(demand, qd) is None  # 0.1 s
    assert t.check(demand, qd) is None  # 0.2 s
    assert t.check(demand, qd) == "overcurrent:J2"  # 0.3 s >= 0.25 s
    t.reset()
    assert t.check(demand, qd) is None
    assert t.check(np.zeros((4, STEPS)), qd) is None  # a break clears the time
    assert t.check(demand, qd) is None and t.check(demand, qd) is None


def test_saturation_runs_carry_in_and_out():
    flag = np.array([1, 1, 0, 1, 1, 1, 0, 1], dtype=bool)
    longest, carried = saturation_runs(flag, 0.5, 0.1)
    assert np.isclose(longest, 0.7) and np.isclose(carried, 0.1)  # 0.5 + 0.2 leading
    longest, carried = saturation_runs(np.ones(4, dtype=bool), 0.5, 0.1)
    assert np.isclose(longest, 0.9) and np.isclose(carried, 0.9)
