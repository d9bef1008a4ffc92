"""Cruise-speed policy: what reference speed a planner cruises at, given the posted limit.

A policy is written as a string (TOML ``strategy.cruise``, the CLI's ``--cruise``):

* ``"limit"``: the posted limit (the baseline's default, Apollo's EM planner);
* ``"v_opt"``: min(V_OPT(grade), limit), the paper's energy-optimal cruise speed (EHMPP's default);
* a speed in km/h, e.g. ``"60"`` (or the TOML number ``60``): min(60 km/h, limit);
* a fraction of the limit, e.g. ``"0.9 limit"``: 0.9 x limit, the fraction in (0, 1].

Every policy is capped by the limit: a planner never cruises above it. Parsing is strict: an
unknown value raises `UserError` naming where it came from.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from planner.errors import UserError

KMH = 1.0 / 3.6
KINDS = ("limit", "v_opt", "speed", "fraction")
_FRACTION = re.compile(r"^\s*([0-9]*\.?[0-9]+)\s*(?:x|\*)?\s*limit\s*$")


@dataclass(frozen=True)
class CruisePolicy:
    """A parsed policy: ``kind`` in `KINDS`; ``value`` is m/s for ``speed``, the fraction for
    ``fraction``, unused otherwise; ``label`` the canonical text (``"60"``, ``"0.9 limit"``)."""

    kind: str
    value: float = 0.0

    @property
    def label(self) -> str:
        """Canonical text of the policy (what `parse_cruise` reads back)."""
        if self.kind == "speed":
            return f"{self.value / KMH:g}"
        if self.kind == "fraction":
            return f"{self.value:g} limit"
        return self.kind

    def speed(self, v_limit: np.ndarray, v_opt: np.ndarray | None = None) -> np.ndarray:
        """The cruise speed (m/s) at limits ``v_limit``; ``v_opt`` is needed for ``"v_opt"``.
        Never above the limit."""
        v_limit = np.asarray(v_limit, float)
        if self.kind == "limit":
            return v_limit
        if self.kind == "fraction":
            return self.value * v_limit
        if self.kind == "speed":
            return np.minimum(self.value, v_limit)
        if v_opt is None:
            raise ValueError("the v_opt cruise policy needs V_OPT")
        return np.minimum(np.asarray(v_opt, float), v_limit)


@lru_cache(maxsize=64)
def _parse(text: str) -> CruisePolicy | str:
    """The policy of ``text``, or the problem with it (a string)."""
    t = text.strip().lower()
    if t in ("limit", "v_opt"):
        return CruisePolicy(t)
    m = _FRACTION.match(t)
    if m:
        f = float(m.group(1))
        if not 0.0 < f <= 1.0:
            return f"fraction of the limit must be in (0, 1], got {f:g} (never above the limit)"
        return CruisePolicy("fraction", f)
    try:
        kmh = float(t)
    except ValueError:
        return (f"unknown cruise setting {text!r}; use 'limit', 'v_opt', a speed in km/h "
                "(e.g. 60) or a fraction of the limit (e.g. '0.9 limit')")
    if not math.isfinite(kmh) or kmh <= 0:
        return f"cruise speed must be a positive number of km/h, got {text!r}"
    return CruisePolicy("speed", kmh * KMH)


def parse_cruise(spec: str | float | int, source: str = "strategy.cruise") -> CruisePolicy:
    """Parse a cruise policy (see the module docstring); `UserError` naming ``source`` if bad."""
    if isinstance(spec, bool) or not isinstance(spec, (str, int, float)):
        raise UserError(source, f"cruise setting must be a string or a number, got {spec!r}")
    out = _parse(f"{spec:g}" if isinstance(spec, (int, float)) else spec)
    if isinstance(out, str):
        raise UserError(source, out)
    return out


def check_top_speed(policy: CruisePolicy, v_max_mps: float, source: str = "strategy.cruise") -> None:
    """`UserError` if a fixed cruise speed is above the vehicle's top speed ``v_max_mps``."""
    if policy.kind == "speed" and policy.value > v_max_mps + 1e-9:
        raise UserError(source, f"cruise speed {policy.label} km/h is above the vehicle's top speed "
                                f"({v_max_mps / KMH:.0f} km/h)")
