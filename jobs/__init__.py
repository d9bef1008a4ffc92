"""Orchestration above replay and metrics: one replay job, batches of logs, sweeps, backends."""
