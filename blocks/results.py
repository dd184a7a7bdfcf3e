"""Results of a run: the time vector, logged signals as NumPy arrays, metadata; .npz on disk."""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Iterator, KeysView, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import LtvffError, listed
from .files import atomic_write

if TYPE_CHECKING:
    import pandas
    from matplotlib.figure import Figure

_META_KEY = "__meta__"
_TIME_KEY = "__t__"
_NOT_RESULTS = "not an .npz archive of results written by Results.save"
_REPR_SIGNALS = 8  # names a repr shows before "..."
_PLOT_HEIGHT = 2.0  # inches per signal axis


@dataclass(repr=False)
class Results(Mapping[str, np.ndarray]):
    """`t` (seconds), signals by 'block.port' ((n,) for width 1, else (n, width)), metadata.

    metadata holds the resolved spec (when there is one), package versions and the timings
    build_s, compile_s and run_s (the simulation loop alone). to_pandas() and plot() serve the
    users of pandas and matplotlib; both are imported only when called.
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

    def keys(self) -> KeysView[str]:
        """The logged signal names (a view that prints as the names, not the arrays)."""
        return self.signals.keys()

    def __repr__(self) -> str:
        """Sizes and names, never the arrays: Results(3400 samples, Ts=0.0001 s, signals: ...)."""
        shown = listed(self.signals, _REPR_SIGNALS)
        Ts = self.metadata.get("Ts")
        step = f", Ts={Ts:g} s" if isinstance(Ts, int | float) else ""
        return f"Results({self.samples} samples{step}, signals: {shown or 'none'})"

    def _columns(self) -> dict[str, np.ndarray]:
        """One 1-D array per scalar signal and per component NAME[i] of a vector signal."""
        flat: dict[str, np.ndarray] = {}
        for name, values in self.signals.items():
            if values.ndim == 1:
                flat[name] = values
                continue
            for i, column in enumerate(values.reshape(values.shape[0], -1).T):
                flat[f"{name}[{i}]"] = column
        return flat

    def to_pandas(self) -> pandas.DataFrame:
        """A pandas DataFrame indexed by t [s]: a column per scalar signal, NAME[i] per entry."""
        try:
            import pandas
        except ImportError as error:
            raise ImportError("Results.to_pandas needs pandas: pip install pandas") from error
        return pandas.DataFrame(self._columns(), index=pandas.Index(self.t, name="t"))

    def plot(self, *names: str) -> Figure:
        """A matplotlib Figure, one axis per named signal (default: all) over t [s], one line
        per component; shown by plt.show() or saved by fig.savefig like any pyplot figure."""
        chosen = names or tuple(self.signals)
        values = [self[name] for name in chosen]  # an unknown name: KeyError listing the known
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(
            max(len(chosen), 1),
            1,
            sharex=True,
            squeeze=False,
            figsize=(8.0, 1.0 + _PLOT_HEIGHT * len(chosen)),
            layout="constrained",
        )
        for ax, name, signal in zip(axes[:, 0], chosen, values, strict=False):
            lines = ax.plot(self.t, signal.reshape(signal.shape[0], -1))
            if len(lines) > 1:
                ax.legend(lines, [f"{name}[{i}]" for i in range(len(lines))], fontsize="small")
            ax.set_ylabel(name)
            ax.grid(True, alpha=0.3)
        axes[-1, 0].set_xlabel("t [s]")
        return fig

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
