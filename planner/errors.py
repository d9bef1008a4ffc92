"""The one exception type that means "the user gave us something we cannot use"."""

from __future__ import annotations

from pathlib import Path


class UserError(Exception):
    """A user error: the CLI prints ``str(err)`` on one line and exits with ``exit_code``.

    ``source`` names the file (or preset, option) at fault; ``topic`` and ``index`` locate the
    problem inside a log where that applies.
    """

    exit_code: int = 2

    def __init__(self, source: str | Path | None, problem: str, *, topic: str | None = None,
                 index: int | None = None) -> None:
        self.source = str(source) if source is not None else None
        self.problem = problem
        self.topic = topic
        self.index = index
        super().__init__(self.one_line())

    def __reduce__(self) -> tuple:
        # The default pickling calls cls(*self.args) with the one formatted line only, which does
        # not fit this signature: a worker process's error could not be rebuilt in the parent.
        return (_rebuild, (type(self), self.source, self.problem, self.topic, self.index))

    def one_line(self) -> str:
        """``file: topic /x message 12: problem`` with the parts that apply."""
        where = []
        if self.source:
            where.append(self.source)
        if self.topic:
            loc = f"topic {self.topic}"
            if self.index is not None:
                loc += f" message {self.index}"
            where.append(loc)
        elif self.index is not None:
            where.append(f"message {self.index}")
        return ": ".join(where + [self.problem])


def _rebuild(cls: type[UserError], source: str | None, problem: str, topic: str | None,
             index: int | None) -> UserError:
    """Unpickling helper of `UserError` (keyword-only ``topic``/``index``)."""
    return cls(source, problem, topic=topic, index=index)
