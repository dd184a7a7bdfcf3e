"""The project's one exception type, and the places an error can point at."""

from __future__ import annotations

from collections.abc import Iterable


def printable(text: str) -> str:
    """`text` on one line: newlines and other control characters (from a user's keys and
    values) written as escapes, so an error is one line and cannot drive the terminal."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def listed(names: Iterable[str], most: int = 12) -> str:
    """The first `most` names, comma-separated, and how many there are in all beyond them."""
    names = list(names)
    shown = ", ".join(names[:most])
    return shown + (f", ... ({len(names)} in all)" if len(names) > most else "")


class LtvffError(Exception):
    """Any error ltvff reports to a user: bad spec, bad diagram, or a run gone numerically wrong.

    `key` is the offending spec key, block or port (dotted path) when one is known.
    """

    def __init__(self, message: str, key: str | None = None) -> None:
        self.key = key
        self.message = message
        super().__init__(f"{printable(key)}: {printable(message)}" if key else printable(message))

    def at(self, prefix: str) -> LtvffError:
        """The same error with its key placed under `prefix` (e.g. a spec table or subsystem)."""
        key = f"{prefix}.{self.key}" if self.key else prefix
        return type(self)(self.message, key)


class BuildError(LtvffError):
    """The diagram or spec is malformed: found at build time, before anything runs. A rooted
    key names a whole path (sim.t_end, or another block's parameter, from inside a block's
    bind): at() leaves it as it is."""

    def __init__(self, message: str, key: str | None = None, rooted: bool = False) -> None:
        super().__init__(message, key)
        self.rooted = rooted

    def at(self, prefix: str) -> LtvffError:
        return self if self.rooted else super().at(prefix)


class SimulationError(LtvffError):
    """A run went numerically wrong (NaN, Inf, divergence); what was computed before is kept."""

    def __init__(self, message: str, key: str | None = None, results: object = None) -> None:
        super().__init__(message, key)
        self.results = results
