"""The maintenance lead time: a flag calls a technician who arrives later, the robot works on
meanwhile, and the oracle slows a worn joint down to carry it to the stop."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from agents.baselines import ConstantAction, Oracle
from agents.evaluation import evaluate
from agents.evaluation_report import evaluation_table, markdown_table
from agents.evaluation_stats import summarise
from scara_gym import ScaraCurrentEnv
from scara_gym.envs.maintenance import (
    ACTION_MAINTAIN,
    ACTION_NOMINAL,
    ACTION_SLOW,
    MaintenanceConfig,
)
from scara_gym.faults.config import FaultConfig
from scara_gym.faults.wear import WearConfig

#: A third of the default lives and no obstruction: a few wear cycles in a short episode.
FAST_WEAR = FaultConfig(
    obstruction=None,
    sensor=None,
    wear=WearConfig(life_work_j=(7800.0, 270.0, 720.0, 9.0), onset_fraction=(0.0, 0.0)),
)


def test_the_default_lead_time_is_a_minute_and_zero_stops_at_the_flag():
    assert MaintenanceConfig().lead_time_s == 60.0
    env = ScaraCurrentEnv(maintenance={"lead_time_s": 0.0})
    obs, info = env.reset(seed=0)
    assert "maintenance_call" not in obs and info["maintenance_call_s"] == 0.0
    *_, info = env.step(ACTION_MAINTAIN)
    assert info["state"] == "maintenance" and info["maintenances"] == 1


def test_the_robot_works_on_until_the_technician_arrives():
    """A flag with a 4 s lead time: 4 more working periods (at the speed the actions select,
    further flags ignored), the call counting down in the observation, then the stop."""
    env = ScaraCurrentEnv(maintenance=MaintenanceConfig(lead_time_s=4.0, downtime_s=3.0))
    obs, info = env.reset(seed=0, options={"wear": {"J2": 0.6}})
    assert env.observation_space["maintenance_call"].high[0] == 4.0
    assert obs["maintenance_call"][0] == 0.0
    seen = []
    for action in (ACTION_MAINTAIN, ACTION_MAINTAIN, ACTION_SLOW, ACTION_NOMINAL, ACTION_NOMINAL):
        obs, _, _, _, info = env.step(action)
        seen.append((float(obs["speed"][0]), float(obs["maintenance_call"][0]), info["state"]))
    nominal, slow = env.speed_levels
    assert seen[:4] == [
        (nominal, 3.0, "worn"),
        (nominal, 2.0, "worn"),
        (slow, 1.0, "worn"),
        (nominal, 0.0, "worn"),
    ]
    assert seen[4] == (0.0, 0.0, "maintenance") and info["maintenances"] == 1
    assert info["false_alarms"] == 0 and np.all(info["health"] == 0.0)
    assert info["reward_terms"]["maintenance"] < 0  # charged at the stop, not at the call


def test_slowing_while_waiting_wears_the_joint_less():
    wear = {}
    for action in (ACTION_NOMINAL, ACTION_SLOW):
        env = ScaraCurrentEnv(faults=FAST_WEAR, maintenance={"lead_time_s": 10.0})
        env.reset(seed=1, options={"wear": {"J2": 0.5}})
        env.step(ACTION_MAINTAIN)
        for _ in range(6):
            *_, info = env.step(action)
        wear[action] = float(info["health"][1])
    assert 0.5 < wear[ACTION_SLOW] < wear[ACTION_NOMINAL]


def _fast_env(lead_time_s: float) -> gym.Env:
    return gym.make(
        "ScaraCurrent-v0",
        faults=FAST_WEAR,
        maintenance=MaintenanceConfig(lead_time_s=lead_time_s, downtime_s=2.0),
        max_episode_steps=150,
    )


def test_the_oracle_calls_ahead_and_slows_where_the_nominal_speed_would_not_reach_the_stop():
    """With a 20 s lead time an oracle that calls at a wear threshold, as without one, lets
    joints fail before the technician arrives; the lead-aware oracle calls ahead, slows in
    some periods, and never fails."""
    env = _fast_env(20.0)
    seeds = [0, 1]
    naive = evaluate(env, Oracle(0.9), seeds)
    aware = evaluate(env, Oracle.for_env(0.9, env), seeds)
    env.close()
    assert any(s.failed for s in naive)
    assert not any(s.failed for s in aware)
    assert all(s.maintenances >= 1 for s in aware)
    assert all(w < 1.0 for s in aware for w in s.maintenance_wear)
    summary = summarise(aware)
    assert 0.0 < summary["slow_share"] < 1.0
    assert summary["mean_return"] > summarise(naive)["mean_return"]


def test_without_a_lead_time_the_oracle_is_the_threshold_rule():
    env = _fast_env(0.0)
    oracle = Oracle.for_env(0.6, env)
    assert oracle.lead_time_s == 0.0 and oracle.decision_period_s == 1.0
    stats = evaluate(env, oracle, [0])
    env.close()
    assert stats[0].slow_periods == 0 and stats[0].maintenances >= 2
    assert all(0.6 <= w < 0.7 for w in stats[0].maintenance_wear)


def test_slow_share_counts_the_working_periods_at_the_slow_speed():
    env = _fast_env(5.0)
    slow = evaluate(env, ConstantAction(ACTION_SLOW), [0])[0]
    nominal = evaluate(env, ConstantAction(ACTION_NOMINAL), [0])[0]
    env.close()
    assert slow.slow_share == 1.0 and slow.running_periods == slow.steps
    assert nominal.slow_share == 0.0 and nominal.slow_periods == 0
    result = {"policies": {"always_slow": summarise([slow]), "run": summarise([nominal])}}
    assert "| 1.00 |" in markdown_table(result).splitlines()[2]
    assert evaluation_table(result).columns[-1].header == "slow share"


def test_the_oracle_refuses_bad_parameters():
    with pytest.raises(ValueError, match="lead_time_s must be >= 0"):
        Oracle(0.9, lead_time_s=-1.0)
    with pytest.raises(ValueError, match="safe_wear must lie in"):
        Oracle(0.9, lead_time_s=5.0, safe_wear=1.5)
    with pytest.raises(ValueError, match="slow_ratio must lie in"):
        Oracle(0.9, slow_ratio=0.0)


def test_an_agent_is_refused_where_the_lead_time_changes_its_observation():
    """The ``maintenance_call`` observation exists only with a lead time: an agent trained
    without one is refused by an environment with one, and the other way round, naming both."""
    from agents.agent_io import check_environment

    without = {"env_kwargs": {"maintenance": {"lead_time_s": 0.0}}}
    with pytest.raises(ValueError, match="lead time of 0 s, the environment has 60 s"):
        check_environment("agent.zip", without, ScaraCurrentEnv())
    check_environment("agent.zip", without, ScaraCurrentEnv(maintenance={"lead_time_s": 0.0}))
    stored_repr = {"env_kwargs": {"maintenance": repr(MaintenanceConfig(lead_time_s=30.0))}}
    check_environment("agent.zip", stored_repr, ScaraCurrentEnv())
    with pytest.raises(ValueError, match="lead time of 30 s, the environment has 0 s"):
        check_environment("agent.zip", stored_repr, ScaraCurrentEnv(maintenance={"lead_time_s": 0}))
