"""Building plain dataclass instances the way pickle and copy do: ``object.__new__`` and one
update of the instance ``__dict__``, without ``__init__``.

The replay engine makes several small immutable objects per tick (the request and ego state
given to the planner, the counted-down SPaT signals, its own step results) and ~10^5 obstacles
per drive. A frozen dataclass's ``__init__`` sets each field through ``object.__setattr__``,
which costs about twice what the object is worth; this way gives an equal object (same fields,
same values, same ``==`` and ``hash``) in about half the time.

Only valid for a dataclass whose ``__init__`` does nothing but store its arguments: no
``__post_init__``, no ``__slots__``, no ``InitVar``. `require_plain` checks that when a caller
module is imported, so a later change to one of those classes fails loudly instead of being
bypassed silently.
"""

from __future__ import annotations

import dataclasses
import gc
from contextlib import contextmanager
from typing import Any, Iterable, Iterator, Sequence, TypeVar

T = TypeVar("T")

_new = object.__new__


def require_plain(*classes: type) -> None:
    """Raise TypeError unless each class is a dataclass that `instance` may build (see module)."""
    for cls in classes:
        if not dataclasses.is_dataclass(cls):
            raise TypeError(f"{cls.__qualname__} is not a dataclass")
        if hasattr(cls, "__post_init__") or "__slots__" in cls.__dict__:
            raise TypeError(f"{cls.__qualname__} has __post_init__ or __slots__: build it with its constructor")
        init_vars = [f.name for f in dataclasses.fields(cls) if not f.init]
        if init_vars or any(isinstance(v, dataclasses.InitVar) for v in cls.__annotations__.values()):
            raise TypeError(f"{cls.__qualname__} has fields outside __init__: build it with its constructor")


def field_names(cls: type) -> tuple[str, ...]:
    """The dataclass's field names in declaration order (the order ``__init__`` stores them)."""
    return tuple(f.name for f in dataclasses.fields(cls))


def instance(cls: type[T], state: dict[str, Any]) -> T:
    """An instance of ``cls`` with ``state`` as its fields, equal to ``cls(**state)``. ``state``
    must name every field, in field order (the instance dict keeps the order it is given)."""
    obj = _new(cls)
    obj.__dict__.update(state)
    return obj


def instances(cls: type[T], rows: Iterable[Sequence[Any]]) -> list[T]:
    """``[cls(*row) for row in rows]`` (every field given, positionally), built as `instance`."""
    names = field_names(cls)
    out = []
    append = out.append
    for row in rows:
        obj = _new(cls)
        obj.__dict__.update(zip(names, row))
        append(obj)
    return out


@contextmanager
def paused_gc() -> Iterator[None]:
    """The cyclic garbage collector off for a bulk build of many acyclic objects (restored after,
    if it was on): otherwise it runs hundreds of times over the objects being built, which cost
    ~40% of building a drive's ~10^5 obstacles. Reference counting still frees garbage."""
    was_on = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_on:
            gc.enable()
