"""Maintenance policies for ScaraCurrent-v0: SB3 training, baselines, the oracle, evaluation."""
