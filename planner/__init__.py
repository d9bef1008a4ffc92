"""EHMPP and baseline motion planners, the EV vehicle model and its energy targets.

Importable without the CLI: plain data in (``PlanningRequest``), plain data out (``Trajectory``).
"""
