"""Orchestration above replay and metrics: replay jobs, sweeps (`jobs.sweep`)."""
