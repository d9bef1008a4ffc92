"""The ``ehmpp`` command line: a thin Typer layer over the ``planner``, ``replay`` and ``metrics`` libraries."""
