"""The files `ltvff learn` writes, each rewritten atomically as a trial ends (a learning that
stops keeps what it did): learning.json (the metrics of every trial), learned.npz (every
trial's force and error), learned.toml (the spec that replays the last trial's force from a
`table` source), learning.rrd (ltvff.recording.learning) and the figure learning.png.
"""

from __future__ import annotations

import copy
import dataclasses
import io
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from blocks import BuildError, Spec
from blocks.files import atomic_write, write_text_atomic
from ltvff.drawing import FigureTask
from ltvff.learning import LearningSettings, Trial
from ltvff.metrics import METRIC_KEYS, write_json

METRIC_LABELS = {  # the keys of METRIC_KEYS, as a line and the figure name them
    "scan_max_abs_e": "scan max |e|",
    "scan_rms_e": "scan RMS e",
    "scan_max_abs_ma": "scan max |MA|",
    "scan_max_msd": "scan max MSD",
    "max_abs_e": "max |e|",
}
REPLAY_DROPS = ("variants", "sweep", "learning")  # what a spec replaying one force leaves out


@dataclass
class LearningRecord:
    """The trials of one learning so far: each one's force, error and metrics [m], and why it
    stopped (None while it runs or once it has done every trial)."""

    scenario: str
    settings: LearningSettings
    Ts: float
    scan: tuple[float, float]
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    forces: list[np.ndarray] = field(default_factory=list)
    errors: list[np.ndarray] = field(default_factory=list)
    metrics: list[dict[str, float]] = field(default_factory=list)
    stopped: str | None = None

    def add(self, trial: Trial) -> None:
        """Keep a trial that ended (the times of the first)."""
        if not self.metrics:
            self.t = np.asarray(trial.results.t, dtype=float)
        self.forces.append(trial.force)
        self.errors.append(trial.error)
        self.metrics.append({key: float(trial.metrics[key]) for key in METRIC_KEYS})

    def document(self) -> dict[str, Any]:
        """learning.json: the metrics of each trial in metres, the settings, the run."""
        return {
            "scenario": self.scenario,
            "trials": [{"trial": n, **metrics} for n, metrics in enumerate(self.metrics)],
            "settings": dataclasses.asdict(self.settings),
            "samples": len(self.t),
            "Ts": self.Ts,
            "scan_interval": list(self.scan),
            "stopped": self.stopped,
        }

    def metrics_nm(self) -> dict[str, list[float]]:
        """Each metric's label and its value per trial, in nanometres."""
        return {
            label: [metrics[key] * 1e9 for metrics in self.metrics]
            for key, label in METRIC_LABELS.items()
        }


def trial_line(trial: Trial) -> str:
    """What is printed as a trial ends: its metrics in nm."""
    metrics = ", ".join(
        f"{label} = {trial.metrics[key] * 1e9:.4g} nm" for key, label in METRIC_LABELS.items()
    )
    return f"trial {trial.trial}: {metrics}"


def replay_template(
    spec: Spec, block: str, force_signal: str, replayed: Callable[[str], str]
) -> dict[str, Any]:
    """The data of learned.toml but the force: the spec with the feedforward `block` a table
    source, the wires into it removed, its force signal renamed `replayed(force_signal)` where
    wired, logged and studied, without REPLAY_DROPS, named <scenario>_learned."""
    blocks = spec.data.get("blocks", {})
    if block not in blocks:
        raise BuildError(
            f"learned.toml replays the force of a block of the spec's own [blocks]; {block!r} "
            "is not one",
            "learning.feedforward",
        )
    data = {
        key: copy.deepcopy(value) for key, value in spec.data.items() if key not in REPLAY_DROPS
    }
    data["blocks"][block] = {"type": "table"}
    data["connect"] = [
        _rewired(wire, force_signal, replayed)
        for wire in data.get("connect", [])
        if wire.split("->")[1].strip().rpartition(".")[0] != block
    ]
    data["sim"]["name"] = f"{spec.name}_learned"
    if "log" in data["sim"]:
        data["sim"]["log"] = [replayed(signal) for signal in data["sim"]["log"]]
    study = data.get("study", {})
    if "feedforward" in study:
        study["feedforward"] = replayed(study["feedforward"])
    return data


def _rewired(wire: str, force_signal: str, replayed: Callable[[str], str]) -> str:
    """A wire from the force signal made a wire from its replayed name; others as they are."""
    source, destination = (part.strip() for part in wire.split("->"))
    return f"{replayed(source)} -> {destination}" if source == force_signal else wire


def learned_spec_text(template: dict[str, Any], block: str, trial: int, force: np.ndarray) -> str:
    """learned.toml: the template with trial `trial`'s force as the table's rows."""
    data = copy.copy(template)
    data["blocks"] = {**template["blocks"], block: {"type": "table", "values": force.tolist()}}
    return (
        f"# ltvff learn: the force of trial {trial} replayed by a table source; "
        f"`ltvff run learned.toml` repeats that trial\n{Spec(data).to_toml()}"
    )


def _write_npz(path: Path, record: LearningRecord) -> Path:
    """learned.npz: t, the last trial's force, and every trial's force and error."""
    buffer = io.BytesIO()
    forces = np.array(record.forces)
    np.savez(buffer, t=record.t, force=forces[-1], forces=forces, errors=np.array(record.errors))
    with atomic_write(path, suffix=".npz") as tmp:
        tmp.write_bytes(buffer.getvalue())
    return path


def write_learning_files(
    out: Path, record: LearningRecord, template: dict[str, Any], rerun: bool
) -> list[Path]:
    """Write learning.json, and once a trial has ended learned.npz, learned.toml and (rerun)
    learning.rrd, from the trials so far; the files written."""
    files = [write_json(out / "learning.json", record.document())]
    if not record.forces:
        return files
    block = record.settings.feedforward
    text = learned_spec_text(template, block, len(record.forces) - 1, record.forces[-1])
    files += [
        _write_npz(out / "learned.npz", record),
        write_text_atomic(out / "learned.toml", text),
    ]
    if rerun:
        from ltvff.recording.learning import write_learning_recording

        files.append(
            write_learning_recording(
                out / "learning.rrd",
                record.scenario,
                record.t,
                np.array(record.errors),
                np.array(record.forces),
                record.metrics_nm(),
            )
        )
    return files


def learning_figure(record: LearningRecord, path: Path) -> FigureTask:
    """learning.png of the trials so far: the metrics [nm] against the trial number."""
    title = f"{record.scenario}: learning over {len(record.metrics) - 1} trials"
    return FigureTask(
        "learning_curve", (np.arange(len(record.metrics)), record.metrics_nm(), title), path
    )
