"""Metrics over a replay's results table (polars): energy, regen band, histogram, safety,
comfort, health, the EHMPP/baseline/logged comparison, and the report."""

from metrics.summary import compute_metrics, strip_timing

__all__ = ["compute_metrics", "strip_timing"]
