"""Maintenance policies for ScaraCurrent-v0: SB3 training, baselines, the oracle, evaluation."""

#: The recommended agent config (``agents/configs/ppo_health.toml``): PPO on the health
#: estimator's outputs and the operating status, no hand-made current feature. The default of
#: ``scara-pdm train`` and ``demo``, of the pipeline and of the agent benchmarks.
RECOMMENDED_CONFIG = "ppo_health"
