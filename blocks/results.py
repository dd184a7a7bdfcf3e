"""Results of a run: the time vector, logged signals as NumPy arrays, metadata; .npz on disk."""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import LtvffError
from .files import atomic_write

_META_KEY = "__meta__"
_TIME_KEY = "__t__"
_NOT_RESULTS = "not an .npz archive of results written by Results.save"


@dataclass
class Results(Mapping[str, np.ndarray]):
    """`t` (seconds), signals by 'block.port' ((n,) for width 1, else (n, width)), metadata.

    metadata holds the resolved spec (when there is one), package versions and the timings
    build_s, compile_s and run_s (the simulation loop alone).
    """

    t: np.ndarray
    signals: dict[str, np.ndarray]
    metadata: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self.signals:
            known = ", ".join(self.signals) or "none"
            raise KeyError(f"no logged signal {name!r}; logged: {known}")
        return self.signals[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self.signals)

    def __len__(self) -> int:
        return len(self.signals)

    @property
    def samples(self) -> int:
        """Number of samples recorded."""
        return int(self.t.shape[0])

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write to `path` (.npz) atomically: a crash leaves the old file or the new, never half."""
        with atomic_write(path, suffix=".npz") as tmp:
            np.savez(
                tmp,
                **{_TIME_KEY: self.t, _META_KEY: np.array(json.dumps(self.metadata))},
                **self.signals,
            )
        return Path(path)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Results:
        """Read results saved by `save`; a missing, truncated or foreign file is an LtvffError
        naming it."""
        try:
            with open(path, "rb") as file:
                if not zipfile.is_zipfile(file):
                    raise LtvffError(
                        _NOT_RESULTS + " (truncated, or another kind of file)", str(path)
                    )
                file.seek(0)
                with np.load(file, allow_pickle=False) as data:
                    meta = json.loads(str(data[_META_KEY]))
                    signals = {k: data[k] for k in data.files if k not in (_META_KEY, _TIME_KEY)}
                    return cls(data[_TIME_KEY], signals, meta)
        except OSError as exc:
            raise LtvffError(f"cannot read results: {exc.strerror or exc}", str(path)) from None
        except (KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise LtvffError(f"{_NOT_RESULTS} ({exc})", str(path)) from None
