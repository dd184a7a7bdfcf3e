"""pandas refused in a process dedicated to one job: pyarrow imports pandas (0.3-0.4 s) at its
first conversion of any data only to ask whether that data is pandas', and takes it as absent
when its import fails. Only for a process that nothing else runs in (it is forked for the job
and ends with it): the refusal lasts as long as the process, and pyarrow remembers it."""

from __future__ import annotations

import importlib.abc
import sys

PACKAGE = "pandas"


class _Refusing(importlib.abc.MetaPathFinder):
    """An import finder that refuses the modules of one package (ImportError, as when it is
    not installed)."""

    def __init__(self, package: str) -> None:
        self.package = package

    def find_spec(self, name: str, path: object = None, target: object = None) -> None:
        if name.partition(".")[0] == self.package:
            raise ImportError(f"{name} is not imported by this process of ltvff's", name=name)


def refuse_pandas() -> None:
    """Refuse pandas from now on in this process, unless it is imported already."""
    if PACKAGE not in sys.modules and not any(
        isinstance(finder, _Refusing) for finder in sys.meta_path
    ):
        sys.meta_path.insert(0, _Refusing(PACKAGE))
