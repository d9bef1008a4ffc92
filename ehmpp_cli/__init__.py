"""The ``ehmpp`` command line: a thin Typer layer over the ``planner``, ``replay`` and ``metrics`` libraries."""

from jobs.memory import prompt_allocator_env

prompt_allocator_env()  # before anything loads polars: freed memory goes back at once (jobs.memory)
