"""Training of the maintenance agents with Stable-Baselines3 (PPO by default, DQN as an option).

The policy is SB3's ``MultiInputPolicy`` on the Dict of
:class:`agents.engineered_features.PolicyFeatures` (with or without an estimator inside: the agent
and its ablation), or, for a health config, of :class:`agents.health_inputs.HealthPolicyInputs` on
the health estimator (its ablation on :class:`agents.current_inputs.CurrentSummaryInputs`,
:func:`agents.teacher_runs.current_summaries`). Environments run in parallel (``SubprocVecEnv`` when
there is more than one CPU and more than one environment), episodes come from their own seed block
(:mod:`agents.seeds`), the reward is scaled by ``reward_scale`` for the learner only (returns are
reported unscaled). Callbacks validate the agent on validation seeds (in as many processes as the
training environments; the best is kept as ``best.zip``) and write checkpoints; every file is
written atomically. Hyper-parameters live in TOML files (``agents/configs/``).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym

from agents import pretrain
from agents import seeds as seed_blocks
from agents.agent_io import AgentPolicy, _algorithm_class, load_role_estimator, save_agent
from agents.config import AgentConfig
from agents.environments import ENV_ID, make_env, make_vec_env
from agents.observation_stack import observation_wrappers
from agents.teacher_runs import TeacherRuns, own_inputs, teacher_runs
from agents.training_callbacks import training_callbacks, write_json
from predictors.datasets.container import package_version

#: What a training run writes into its folder besides ``tb/``: a folder holding any of them
#: holds an earlier run, which a new run leaves whole until the new one is complete.
RUN_FILES = (
    "config.json",
    "pretrain.json",
    "pretrained.zip",
    "validation.json",
    "best.zip",
    "checkpoints",
    "agent.zip",  # last: a run is published file by file, and agent.zip marks it complete
)


@dataclass
class TrainOutcome:
    """Where a training run put its files, and how long it took [s]."""

    out_dir: Path
    final: Path
    best: Path | None
    validation: list[dict[str, Any]]
    wall_s: float
    timesteps: int
    pretrained: Path | None = None

    @property
    def agent(self) -> Path:
        """The file to use: the best validated agent when there is one, else the final one."""
        return self.best if self.best is not None and self.best.is_file() else self.final

    @property
    def kept_warm_start(self) -> bool:
        """Whether :attr:`agent` is the warm start: no RL checkpoint beat it in validation."""
        kept = [entry for entry in self.validation if entry.get("best")]
        return self.pretrained is not None and bool(kept) and kept[-1]["timesteps"] == 0


def _warm_start(
    model: Any,
    config: AgentConfig,
    data: dict[str, Any],
    out: Path,
    save: Callable[[Any, Path], Path],
) -> Path:
    """Behaviour cloning of the teacher (:mod:`agents.pretrain`) on its runs; writes
    ``pretrained.zip`` (the cloned agent before RL) and ``pretrain.json``."""
    report = pretrain.clone(model, data, config.pretrain, seed=config.seed)
    report["peak_sensitivity"] = list(config.features.peak_sensitivity or ())
    report["reference_bound"] = list(config.features.reference_bound or ())
    if config.features.readout is not None:
        report["readout_trees"] = [len(t.roots) for t in config.features.readout.joints]
    seeds = {"seeds": data["seeds"], "obstructed_seeds": data["obstructed_seeds"]}
    write_json(out / "pretrain.json", {**seeds, **report})
    return save(model, out / "pretrained.zip")


def _policy_kwargs(config: AgentConfig) -> dict[str, Any]:
    return {"net_arch": list(config.net_arch)}


def agent_meta(config: AgentConfig, name: str, timesteps: int) -> dict[str, Any]:
    """The metadata stored in an agent file (see :mod:`agents.agent_io`)."""
    return {
        "name": name,
        "algorithm": config.algorithm,
        "hyperparams": dict(config.hyperparams),
        "policy_kwargs": _policy_kwargs(config),
        "features": config.features.to_dict(),
        "env_id": ENV_ID,
        "env_kwargs": config.to_dict()["env"],
        "max_episode_steps": config.max_episode_steps,
        "config": config.to_dict(),
        "timesteps": int(timesteps),
        "package_version": package_version(),
    }


def build_model(
    config: AgentConfig, vec: Any, *, seed: int | None = None, tensorboard_log: str | None = None
) -> Any:
    """The untrained SB3 model of ``config`` on the vectorised environment ``vec``, its weights
    drawn from ``seed`` (default ``config.seed``) and its action bias set from
    ``initial_action_probs``."""
    from stable_baselines3.common.utils import set_random_seed

    seed = config.seed if seed is None else seed
    set_random_seed(seed)
    model = _algorithm_class(config.algorithm)(
        "MultiInputPolicy",
        vec,
        seed=seed,
        verbose=0,
        device="cpu",
        tensorboard_log=tensorboard_log,
        policy_kwargs=_policy_kwargs(config),
        **config.hyperparams,
    )
    if config.initial_action_probs is not None:
        import torch

        with torch.no_grad():
            bias = model.policy.action_net.bias
            bias.copy_(torch.log(torch.tensor(config.initial_action_probs)))
    return model


class _SpacesOnly(gym.Env):
    """An environment that has only its spaces: enough to construct an SB3 model on."""

    def __init__(self, observation_space: gym.Space, action_space: gym.Space) -> None:
        self.observation_space = observation_space
        self.action_space = action_space

    def step(self, action: Any) -> Any:
        raise RuntimeError("a spaces-only environment cannot step")


def check_training(config: AgentConfig, estimator_files: dict[str, str] | None = None) -> None:
    """Refuse what would fail once training started, before anything is written: the ``[env]``
    table by building the environment with the observation stack, and the algorithm's table by
    constructing the untrained model (on spaces-only copies of it, ``n_envs`` of them). A
    second of work; a ``ValueError`` naming the table."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    try:
        env = make_env(config.env, config.max_episode_steps)
    except (TypeError, ValueError) as err:
        raise ValueError(f"[env]: {err}") from err
    try:
        policy_env = observation_wrappers(env, estimator_files or None, config.features)[-1]
        spaces = (policy_env.observation_space, policy_env.action_space)
    finally:
        env.close()
    vec = DummyVecEnv([partial(_SpacesOnly, *spaces) for _ in range(config.n_envs)])
    try:
        build_model(config, vec)
    except (AssertionError, ValueError, TypeError) as err:
        raise ValueError(f"[{config.algorithm}]: the model cannot be built ({err})") from err


class TrainingInterrupted(KeyboardInterrupt):
    """A training run stopped by Ctrl-C: ``out`` is the run folder, ``partial`` the folder
    holding the interrupted run's complete files (``out`` itself unless ``out`` held an
    earlier run, which stays whole)."""

    def __init__(self, out: Path, partial: Path) -> None:
        super().__init__(str(partial))
        self.out = out
        self.partial = partial


def _holds_run(out: Path) -> bool:
    return any((out / name).exists() for name in RUN_FILES)


def _publish(work: Path, out: Path) -> None:
    """Move a completed run from ``work`` into ``out`` over an earlier run: each file by a
    rename (``agent.zip`` last), the earlier run's files this one did not write removed
    (checkpoints of other step counts stay), then ``work`` removed."""
    for name in RUN_FILES:
        new, old = work / name, out / name
        if new.is_dir():
            old.mkdir(exist_ok=True)
            for f in sorted(new.iterdir()):
                os.replace(f, old / f.name)
        elif new.exists():
            os.replace(new, old)
        elif old.is_file():
            old.unlink()
    shutil.rmtree(work)


def train_agent(
    config: AgentConfig,
    out_dir: str | os.PathLike,
    *,
    estimator_files: dict[str, str | os.PathLike] | None = None,
    name: str | None = None,
    progress: bool = True,
    tensorboard: bool = True,
    threads: int | None = 1,
    teacher: TeacherRuns | None = None,
) -> TrainOutcome:
    """Train an agent into ``out_dir``: ``agent.zip`` (final), ``best.zip`` (best on the
    validation seeds), ``checkpoints/``, ``validation.json``, ``config.json`` and TensorBoard
    logs in ``tb/``. ``estimator_files`` (roles ``classifier``/``regressor``) put estimators in
    the observation; without them the agent acts on the current features alone
    (:func:`agents.teacher_runs.currents_alone`: no wear read-out either), or, for a health config
    (``estimator`` ``"health"``), on the generic summaries of the health estimator's input streams
    (:func:`agents.teacher_runs.current_summaries`). ``teacher``
    (:func:`agents.teacher_runs.teacher_runs`, collected with the same config) spares the warm start
    its own collection: an agent and its ablation can share one
    (:meth:`agents.teacher_runs.TeacherRuns.for_agent`).

    The config is checked first (:func:`check_training`): a bad one writes nothing. An
    interruption (Ctrl-C, a kill) leaves only complete files: each is written to a temporary
    name and renamed. Where ``out_dir`` holds an earlier run, the new run is written into a
    hidden folder in it and moved over the earlier one once complete; until then the earlier
    run stays whole (an interrupted or failed run's complete files stay in that folder;
    :class:`TrainingInterrupted` says where).
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"the output folder {out} is a file, not a folder")
    files = {k: str(Path(v)) for k, v in (estimator_files or {}).items()}
    for role, f in files.items():
        if not Path(f).is_file():
            raise FileNotFoundError(f"{role} estimator file not found: {f}")
    if teacher is not None and not config.pretrain.enabled:
        raise ValueError("teacher runs were given, but the config has no warm start (pretrain)")
    label = name or (f"{config.algorithm}_estimator" if files else f"{config.algorithm}_currents")
    config = own_inputs(config, files)
    if threads:
        import torch

        torch.set_num_threads(threads)
    check_training(config, files)
    out.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(dir=out, prefix=".run-")) if _holds_run(out) else out
    try:
        return _train(config, out, work, files, label, progress, tensorboard, teacher)
    except KeyboardInterrupt as err:
        raise TrainingInterrupted(out, work) from err


def _train(
    config: AgentConfig,
    out: Path,
    work: Path,
    files: dict[str, str],
    label: str,
    progress: bool,
    tensorboard: bool,
    teacher: TeacherRuns | None,
) -> TrainOutcome:
    """:func:`train_agent`'s run, written into ``work`` and published into ``out``."""
    start = time.perf_counter()
    data = None
    if config.pretrain.enabled:  # before the environments: it calibrates their features
        runs = teacher or teacher_runs(config, files, progress)
        config, data = runs.for_agent(config, files)
    write_json(
        work / "config.json", {"name": label, "estimator_files": files, "config": config.to_dict()}
    )
    history: list[dict[str, Any]] = []
    loaded_estimators: dict[str, Any] = {}

    def save(model: Any, path: Path) -> Path:
        return save_agent(model, path, agent_meta(config, label, model.num_timesteps), files)

    def policy_for(model: Any, env: gym.Env) -> AgentPolicy:
        if files and not loaded_estimators:
            loaded_estimators.update({r: load_role_estimator(r, f) for r, f in files.items()})
        return AgentPolicy(model, env, loaded_estimators or None, config.features, name=label)

    vec = make_vec_env(config, files)
    try:
        model = build_model(config, vec, tensorboard_log=str(out / "tb") if tensorboard else None)
        pretrained = None
        if data is not None:
            pretrained = _warm_start(model, config, data, work, save)
        # SB3 seeded the environments with config.seed + i; move them to their own block.
        vec.seed(seed_blocks.training_seed(config.seed))
        callbacks = training_callbacks(config, work, save, policy_for, history, label)
        model.learn(
            config.total_timesteps, callback=callbacks, progress_bar=progress, tb_log_name=label
        )
        save(model, work / "agent.zip")
    finally:
        vec.close()
    if work != out:
        _publish(work, out)
    best = out / "best.zip"
    if pretrained is not None:
        pretrained = out / pretrained.name
    return TrainOutcome(
        out,
        out / "agent.zip",
        best if best.is_file() else None,
        history,
        time.perf_counter() - start,
        int(model.num_timesteps),
        pretrained,
    )


__all__ = [
    "RUN_FILES",
    "TrainOutcome",
    "TrainingInterrupted",
    "agent_meta",
    "build_model",
    "check_training",
    "train_agent",
]
