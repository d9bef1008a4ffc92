"""Orchestration above ``replay`` and ``metrics``: read, replay, score, report, write outputs."""
