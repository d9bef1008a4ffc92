"""Keeping console lines short: long lists and values are summarised (``--json`` has them whole)."""

from __future__ import annotations

from typing import Any, Iterable

LINE_WIDTH = 100  # characters a summarised console line aims to stay within


def clip(text: str, width: int = LINE_WIDTH) -> str:
    """``text`` cut to ``width`` characters, with ``...`` where it was cut."""
    return text if len(text) <= width else text[: max(width - 3, 0)] + "..."


def summarise(items: Iterable[str], *, shown: int = 3, width: int = LINE_WIDTH, more: str = "") -> str:
    """The first ``shown`` items joined by ``; `` (each clipped), then ``(+N more...)``."""
    items = list(items)
    head = "; ".join(clip(str(i), width // max(shown, 1) + 20) for i in items[:shown])
    rest = len(items) - shown
    return head + (f" (+{rest} more{more})" if rest > 0 else "")


def summarise_mapping(data: dict[str, Any], *, width: int = LINE_WIDTH, more: str = "") -> str:
    """``k=v, ...`` of ``data`` within about ``width`` characters (long values clipped), then
    ``(+N more keys...)`` for what did not fit."""
    parts: list[str] = []
    used = 0
    for i, (k, v) in enumerate(data.items()):
        part = f"{k}={clip(str(v), 40)}"
        if parts and used + len(part) + 2 > width:
            return ", ".join(parts) + f" (+{len(data) - i} more key{'s' if len(data) - i != 1 else ''}{more})"
        parts.append(part)
        used += len(part) + 2
    return ", ".join(parts)
