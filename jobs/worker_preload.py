"""What the local pool's fork server loads once, before it forks each planner worker.

With `jobs.backends.local.start_fork_server` (the CLI's replay and sweep commands call it),
the pool's workers are forked from one server process instead of each being spawned: that
server imports this module while the parent reads the log, and every worker then starts
with the planners imported, numba set up and the compiled kernels loaded from numba's disk
cache. Spawned, each worker spent ~1.3 s of CPU on that itself, both at once on a 2-core
machine, before its first planning cycle (measured: `import jobs.worker_preload` in a fresh
process, 1.29-1.33 s).

What is loaded is code, not state: the kernels are loaded by planning a few cycles of a
made-up scene (`load_kernels`) with planners that are then dropped, and the QP solvers they
cached are dropped too; every other cache the planners keep holds values of its key (a route,
a vehicle, a grade), so a worker's replay gives the same results bit for bit as in a spawned
worker (tests/test_worker_preload.py compares them). polars is not imported here: it starts
threads of its own on import (jemalloc's, a spill cleaner), and its documentation warns
against forking a process that has them.

Nothing here may fail the fork server (an exception would end it, and the pool with it):
whatever fails is left for the worker to meet again, as without the preload.
"""

from __future__ import annotations

import contextlib
import signal
import warnings

# A Ctrl-C reaches the whole process group, and the parent alone answers it, with its one line.
# The server is started with SIGINT blocked (`start_fork_server`); ignored too, in case not.
signal.signal(signal.SIGINT, signal.SIG_IGN)


def made_up_scene() -> list:
    """Planning requests of a made-up scene that takes each stage of both built-in planners
    through its usual kernels: a straight road then a bend, a slower lead car, a parked car
    beside the lane (the path DP), an oncoming car in the next lane (with three obstacles the
    ST graph screens them at once), a red light ahead (a stop line), at speed and from rest."""
    import numpy as np

    from planner.route import Route
    from planner.types import EgoState, Obstacle, PlanningRequest, Signal

    s = np.linspace(0.0, 400.0, 81)
    bend = np.where(s > 150.0, (s - 150.0) ** 2 / 900.0, 0.0)  # a gentle left bend after 150 m
    route = Route(centerline=np.column_stack([s, bend]), speed_limit_s=np.array([0.0, 200.0]),
                  speed_limit_mps=np.array([13.9, 11.1]), grade_s=np.array([0.0, 400.0]),
                  grade=np.array([0.0, 0.02]), lanes_left=1)
    lead = Obstacle("lead", "vehicle", 45.0, 0.0, 0.0, 6.0, 4.5, 1.8)
    parked = Obstacle("parked", "static", 25.0, 1.6, 0.0, 0.0, 4.5, 1.8)
    oncoming = Obstacle("oncoming", "vehicle", 90.0, 3.5, np.pi, 8.0, 4.5, 1.8)
    red = Signal("light", 120.0, "red", 8.0, 12.0)
    requests = []
    for k, v in enumerate((10.0, 9.8, 0.0)):
        ego = EgoState(1.0 * k, 0.0, 0.0, v, -0.3 if v else 0.0)
        requests.append(PlanningRequest(ego, route, (lead, parked, oncoming), (red,), 0.1 * k, 1.0 * k))
    return requests


def load_kernels() -> None:
    """Plan the made-up scene with every built-in planner (the default vehicle), so that the
    kernels they call are compiled or loaded from numba's cache now."""
    from planner import registry
    from planner.piecewise_jerk import clear_solver_cache
    from planner.vehicle import load_vehicle

    vehicle = load_vehicle(None)
    requests = made_up_scene()
    try:
        for name in registry.builtin_names():
            planner = registry.make(name, vehicle)
            for request in requests:
                planner.plan(request)
    finally:
        # A reused PIQP solver can answer ~1e-8 apart from a fresh one (planner.pj_backends.
        # piqp_direct): no worker may start with one the made-up scene set up.
        clear_solver_cache()


def preload() -> None:
    """Import the planners, set numba up and load the kernels; quietly (see the module)."""
    with contextlib.suppress(Exception), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import planner.pipeline  # noqa: F401 - the import is the point
        from planner import kernels

        kernels.warm_up()
        if kernels.enabled():
            load_kernels()


preload()
