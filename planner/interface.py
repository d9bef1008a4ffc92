"""The planner interface: what the replay engines call, and how a planner is built.

A planner is any object with ``plan(request) -> Trajectory``. The engines build one instance
per replay (per driver) and call ``plan`` once per tick, in time order, with the state the
ego actually reached (closed loop) or the logged state (open loop); the instance may keep state
between calls (EHMPP keeps its last good path and the phase hysteresis).

What ``plan`` gets (`planner.types.PlanningRequest`):

* ``ego``: `EgoState` (x, y, yaw, v, a, kappa) in the world frame, SI units;
* ``route``: `planner.route.Route` (centerline, ``s``, ``speed_limit_at(s)``, ``grade_at(s)``,
  lane bounds), the same object every tick;
* ``obstacles``: `Obstacle` snapshots at ``t`` (world frame; predict them yourself, the log's
  future is never given); ``signals``: `Signal` (stop line at route arc length ``s_m``, state);
* ``t``: drive time, s; ``s_hint``: the ego's previous route arc length (for projections).

What ``plan`` returns (`planner.types.Trajectory`), arrays of one length n >= 2 on a time grid:

* ``t``: absolute drive times starting at ``request.t`` (the engines use ``t - t[0]``);
* ``s``: route arc length, non-decreasing; ``l``: lateral offset from the centerline (left +);
* ``x``, ``y``, ``yaw``, ``kappa``: the path in the world frame (closed loop moves the ego along
  it by interpolating in ``s``);
* ``v``, ``a``, ``jerk``: the speed profile the controller tracks (closed loop takes the commanded
  acceleration from ``v`` over the first step, limited by the vehicle: `replay.sim.longitudinal`);
* ``phase``: `Phase` (accelerate / cruise / decelerate), recorded per tick;
* ``diagnostics``: `Diagnostics()` (defaults are fine; ``stage_ms`` and ``fallback_rung`` fill
  the timing and fallback columns when given).

A planner is built by a factory ``factory(name, vehicle, config) -> Planner``: ``name`` is the
driver name it replays under, ``vehicle`` the `planner.vehicle.Vehicle` being simulated (use it
for limits and energy), ``config`` the planner's configuration or None for its defaults (for
the built-ins a `PlannerConfig`; for a user's planner the table of a ``--config`` TOML file whose
``name`` is the planner's name). The built-in factories are listed in `planner.registry`; a
user's factory is given as ``module:function`` (``ehmpp replay --planner NAME=module:function``).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from planner.types import PlanningRequest, Trajectory
from planner.vehicle import Vehicle


@runtime_checkable
class Planner(Protocol):
    """A motion planner the replay engines can drive (see the module docstring)."""

    def plan(self, request: PlanningRequest) -> Trajectory:
        """The trajectory from ``request.ego`` at ``request.t`` (called once per tick)."""
        ...


class PlannerFactory(Protocol):
    """Builds a `Planner` for driver ``name`` of ``vehicle`` (``config`` None = defaults)."""

    def __call__(self, name: str, vehicle: Vehicle, config: Any | None) -> Planner:
        ...
