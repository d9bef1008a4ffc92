"""Simulation of a replay: closed/open-loop engines, longitudinal model, results table, recording,
and the energy-optimal oracle."""
