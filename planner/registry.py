"""The planner registry: built-in planners by name, and users' planners given as ``module:function``.

One signature for every planner: ``factory(name, vehicle, config) -> Planner``
(`planner.interface`). The built-ins (EHMPP and the baseline, one pipeline with two configs) are
in `BUILTIN`; a user's factory is loaded with `load_factory` ("module:function", or
"path/to/file.py:function"), checked here so that a typo is one line, not a traceback.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import re
import sys
from pathlib import Path
from typing import Any

from planner.errors import UserError
from planner.interface import Planner, PlannerFactory
from planner.vehicle import Vehicle


def _pipeline_factory(name: str, vehicle: Vehicle, config: Any | None = None) -> Planner:
    """`planner.pipeline.make_planner`, imported on first use: a process that only coordinates
    (a batch's parent) then never loads the solvers and scipy (~30 MiB resident)."""
    from planner.pipeline import make_planner

    return make_planner(name, vehicle, config)


BUILTIN: dict[str, PlannerFactory] = {
    "ehmpp": _pipeline_factory,  # PlannerConfig from planner.config.ehmpp_config()
    "baseline": _pipeline_factory,  # planner.config.baseline_config()
    # EHMPP with the signal-aware approach and coasting (planner.config.ehmpp_spat_config(),
    # beyond the paper); not replayed unless asked for (--planners ehmpp,baseline,ehmpp_spat).
    "ehmpp_spat": _pipeline_factory,
}
DEFAULT_PLANNERS = ("ehmpp", "baseline")  # what a replay or a sweep runs unless told otherwise
RESERVED = ("logged", "oracle")  # driver names that are not planners
NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")


def builtin_names() -> tuple[str, ...]:
    """Names of the built-in planners, in report order."""
    return tuple(BUILTIN)


def make(name: str, vehicle: Vehicle, config: Any | None = None) -> Planner:
    """Build built-in planner ``name`` (UserError for an unknown name)."""
    factory = BUILTIN.get(name)
    if factory is None:
        raise UserError("planner", f"unknown planner {name!r}; built-in planners: {', '.join(BUILTIN)}")
    return factory(name, vehicle, config)


def check_name(name: str, source: str = "--planner") -> str:
    """``name`` if it can be a user planner's driver name, else UserError."""
    if name in BUILTIN or name in RESERVED:
        raise UserError(source, f"planner name {name!r} is taken (built-in or reserved: "
                                f"{', '.join((*BUILTIN, *RESERVED))}); choose another")
    if not NAME_RE.match(name):
        raise UserError(source, f"planner name {name!r} must start with a letter and use only letters, "
                                f"digits, '_' or '-' (at most 32 characters)")
    return name


def parse_spec(text: str, source: str = "--planner") -> tuple[str, str]:
    """``"NAME=module:function"`` -> (name, "module:function"), checked (not loaded)."""
    name, eq, spec = text.partition("=")
    name, spec = name.strip(), spec.strip()
    if not eq or not name or not spec:
        raise UserError(source, f"expected NAME=module:function, got {text!r}")
    check_name(name, source)
    mod, colon, fn = spec.rpartition(":")
    if not colon or not mod or not fn:
        raise UserError(source, f"{name}: expected module:function after '=', got {spec!r}")
    return name, spec


def _import(mod: str) -> Any:
    """The module ``mod``: a dotted name (importable from the current directory too) or a .py path."""
    if mod.endswith(".py") or os.sep in mod or "/" in mod:
        path = Path(mod).resolve()
        if not path.is_file():
            raise FileNotFoundError(f"no such file {mod}")
        key = "ehmpp_user_planner_" + re.sub(r"\W", "_", str(path))
        if key in sys.modules:
            return sys.modules[key]
        spec = importlib.util.spec_from_file_location(key, path)
        if spec is None or spec.loader is None:
            raise ImportError(f"cannot load {mod} as a Python module")
        module = importlib.util.module_from_spec(spec)
        sys.modules[key] = module
        try:
            spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[key]
            raise
        return module
    if "" not in sys.path and os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())  # like `python -m`: modules in the working directory
    return importlib.import_module(mod)


def load_factory(spec: str, source: str = "--planner") -> PlannerFactory:
    """The callable named by ``"module:function"`` (UserError if it cannot be imported or called)."""
    mod, _, fn = spec.rpartition(":")
    try:
        module = _import(mod)
    except Exception as err:  # noqa: BLE001 - any failure of the user's module is one line
        raise UserError(source, f"cannot import {mod!r}: {type(err).__name__}: {err}") from None
    factory = getattr(module, fn, None)
    if factory is None:
        raise UserError(source, f"module {mod!r} has no attribute {fn!r}")
    if not callable(factory):
        raise UserError(source, f"{spec} is not callable (a factory (name, vehicle, config) -> Planner)")
    return factory


def source_file(spec: str) -> Path | None:
    """The file defining the module of ``"module:function"`` (None when it cannot be found), so
    that a change to a user's planner makes earlier results stale."""
    mod = spec.rpartition(":")[0]
    if mod.endswith(".py") or os.sep in mod or "/" in mod:
        path = Path(mod).resolve()
        return path if path.is_file() else None
    try:
        found = importlib.util.find_spec(mod)
    except (ImportError, ValueError):
        return None
    origin = getattr(found, "origin", None)
    return Path(origin) if origin and Path(origin).is_file() else None
