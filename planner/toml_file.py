"""Reading a user's TOML file (vehicle, planner config, topic mapping) with one-line errors."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from planner.errors import UserError


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """The parsed TOML at ``path``; `UserError` naming the file when it is missing, not a
    readable file or not valid TOML. ``what`` names the file's role ("vehicle file", ...)."""
    p = Path(path)
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserError(p, f"{what} not found") from None
    except IsADirectoryError:
        raise UserError(p, f"is a directory, not a {what}") from None
    except (OSError, UnicodeDecodeError) as err:
        raise UserError(p, f"cannot read {what}: {err}") from None
    except tomllib.TOMLDecodeError as err:
        raise UserError(p, f"invalid TOML: {err}") from None
