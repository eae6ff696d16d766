"""The warm start's teacher runs: episodes labelled by the teacher, collected once and shared
by an agent and its ablation (:class:`TeacherRuns`, :func:`teacher_runs`), and the ablations'
configs: :func:`currents_alone` (an engineered config's agent on the current features alone)
and :func:`current_summaries` (a health config's agent without its estimator).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym

from agents import pretrain
from agents import seeds as seed_blocks
from agents.config import AgentConfig
from agents.engineered_features import (
    ESTIMATOR_FEATURES,
    tainted_references,
    wear_index,
    wear_readout,
)
from agents.environments import make_env
from agents.feature_calibration import fit_peak_sensitivity, fit_reference_bound
from agents.observation_stack import observation_wrappers
from agents.wear_readout import fit_wear_readout


@dataclass(frozen=True)
class TeacherRuns:
    """The warm start's teacher-labelled episodes (:func:`teacher_runs`).

    ``source`` is the config they were collected with, ``config`` the same with the features
    fitted on them, ``estimator_files`` the estimators in their observation. The teacher acts
    on ``info``, never on the observation, so the runs with a classifier hold the engineered
    features without it: one collection serves an engineered config's agent and its ablation
    alike (:meth:`for_agent`). A health config's ablation reads other inputs than its agent
    (:func:`current_summaries`), so it has runs of its own.
    """

    source: AgentConfig
    config: AgentConfig
    estimator_files: dict[str, str]
    data: dict[str, Any]

    def for_agent(
        self, config: AgentConfig, estimator_files: dict[str, str]
    ) -> tuple[AgentConfig, dict[str, Any]]:
        """The fitted config and the data for an agent of ``config`` with ``estimator_files``
        (none: :func:`currents_alone`, whose runs leave out the estimator's features,
        :data:`agents.engineered_features.ESTIMATOR_FEATURES`, the read-out's ``fitted_wear`` and
        its relabelling of unseen joints; for a health config :func:`current_summaries`, which
        only runs collected without the estimator hold); a ``ValueError`` where the runs
        cannot serve it."""
        config = own_inputs(config, estimator_files)
        summaries = config.features.inputs == "current_summaries"
        if summaries and self.estimator_files:
            raise ValueError(
                "an agent on the current summaries (a health config's without its estimator) "
                f"cannot learn from teacher runs in the observation of {self.estimator_files}: "
                "collect its own (teacher_runs(config) without estimator files)"
            )
        if config.to_dict() != self.source.to_dict():
            raise ValueError(
                "teacher runs were collected with another config than the agent's: collect "
                "them with the agent's config (teacher_runs(config, ...))"
            )
        if estimator_files and estimator_files != self.estimator_files:
            raise ValueError(
                f"teacher runs were collected with estimator_files {self.estimator_files}, "
                f"the agent reads {estimator_files}: collect them with the agent's estimators"
            )
        if estimator_files:
            return self.config, self.data
        learned = (*ESTIMATOR_FEATURES, "fitted_wear")
        obs = {k: v for k, v in self.data["obs"].items() if k not in learned}
        data = {**self.data, "obs": obs, "actions": self.data["teacher_actions"]}
        return (self.config if summaries else currents_alone(self.config)), data


def current_summaries(config: AgentConfig) -> AgentConfig:
    """``config`` for a health config's agent without its estimator (the ablation): it reads the
    generic per-period summaries of the streams the health estimator reads, with the same
    operating status (:class:`agents.current_inputs.CurrentSummaryInputs`), and no engineered
    feature, so that beside the agent on the estimator it shows what the learned estimator
    adds."""
    return config.replace(features=dataclasses.replace(config.features, inputs="current_summaries"))


def own_inputs(config: AgentConfig, files: dict[str, Any] | None) -> AgentConfig:
    """``config`` as its agent reads with estimator ``files``: a health config's without them
    reads the current summaries (:func:`current_summaries`); any other is left as it is."""
    if files or config.estimator != "health":
        return config
    return current_summaries(config)


def currents_alone(config: AgentConfig) -> AgentConfig:
    """``config`` for an engineered config's agent on the current features alone (the
    ablation; a health config's reads :func:`current_summaries` instead): without the wear
    read-out, which is fitted on the teacher's labels of the true wear as the estimator is on
    the environment's, and so without its ``reference_bound`` (which only marks joints the
    read-out cannot see). The features' other calibration, the wear index's
    ``peak_sensitivity``, stays: one scale per joint that the policy could learn itself."""
    features = dataclasses.replace(
        config.features, readout_quantiles=None, readout=None, reference_bound=None
    )
    return config.replace(features=features)


def teacher_seeds(config: AgentConfig) -> tuple[list[int], list[int]]:
    """The reset seeds of the warm start's teacher runs: ``pretrain.episodes`` from the
    training seed block at offset 500, then ``pretrain.obstructed_episodes`` right after them
    (each with a certain obstruction)."""
    first = seed_blocks.training_seed(config.seed) + 500
    end = first + config.pretrain.episodes
    return list(range(first, end)), list(range(end, end + config.pretrain.obstructed_episodes))


def teacher_env(config: AgentConfig, files: dict[str, str]) -> gym.Env:
    """The observation stack a teacher run plays in (built again in a worker)."""
    return observation_wrappers(
        make_env(config.env, config.max_episode_steps), files or None, config.features
    )[-1]


def teacher_runs(
    config: AgentConfig,
    estimator_files: dict[str, str | os.PathLike] | None = None,
    progress: bool = False,
) -> TeacherRuns:
    """The warm start's teacher-labelled episodes (:func:`agents.pretrain.collect`, training
    seed block, offset 500; the obstructed ones right after the ordinary ones) in the
    observation of an agent with ``estimator_files``, and the config with the wear index's
    ``peak_sensitivity`` and, with ``readout_quantiles`` set, the wear ``readout`` and the
    ``reference_bound`` fitted on them (unless the config sets them); the runs' observations
    get those features too, and their labels say "maintain" where a joint is unseen. Without
    ``estimator_files`` a health config's runs play in the current summaries' observation
    (:func:`current_summaries`): the teacher acts on ``info``, so any observation serves it."""
    files = {k: str(Path(v)) for k, v in (estimator_files or {}).items()}
    config = own_inputs(config, files)
    source = config
    if not files and config.features.inputs == "engineered":
        config = currents_alone(config)
    env = teacher_env(config, files)
    seeds, obstructed = teacher_seeds(config)
    gamma = float(config.hyperparams.get("gamma", 0.99))
    try:
        data = pretrain.collect(
            env,
            config.pretrain,
            seeds,
            gamma,
            config.reward_scale,
            progress,
            obstructed,
            make_env=partial(teacher_env, config, files),
        )
    finally:
        env.close()
    data["seeds"] = seeds
    data["obstructed_seeds"] = obstructed
    data["teacher_actions"] = data["actions"]  # before the read-out relabels unseen joints
    obs = data["obs"]
    features = config.features
    if "peak_ratio" in obs:  # the engineered features' wear index (not on the health estimate)
        sensitivity = features.peak_sensitivity or fit_peak_sensitivity(
            obs["peak_ratio"], data["wear"]
        )
        features = dataclasses.replace(features, peak_sensitivity=sensitivity)
        obs["wear_index"] = wear_index(obs["peak_ratio"], obs["peak_ratio_fast"], sensitivity)
    if "columns" in data:
        readout = features.readout or fit_wear_readout(
            data["columns"], data["wear"], seed=config.seed, increasing=features.readout_increasing
        )
        bound = features.reference_bound or fit_reference_bound(obs)
        features = dataclasses.replace(features, readout=readout, reference_bound=bound)
        unseen = data.pop("dead")
        if bound is not None:
            unseen = unseen | tainted_references(obs, bound)
        obs["fitted_wear"] = wear_readout(data.pop("columns"), readout, unseen)
        data["actions"] = pretrain.relabel_unseen(data["actions"], obs, unseen)
    return TeacherRuns(source, config.replace(features=features), files, data)


__all__ = [
    "TeacherRuns",
    "current_summaries",
    "currents_alone",
    "own_inputs",
    "teacher_env",
    "teacher_runs",
    "teacher_seeds",
]
