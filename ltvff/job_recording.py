"""The rerun recording `ltvff run` writes, from the resolved study: the study's signals titled
with their units, and the beam drawn deforming when the study's plant logs its shape.

Made in this process for a run shown to a viewer (RerunRecording.show sends it), else in a
LoggerProcess warmed up while the job checks and builds (ltvff.forked_logger): its factory is
a partial of `rerun_recording` with plain data, so that it can be sent there; this module
imports no rerun.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ltvff.study import ResolvedStudy
from ltvff.without_pandas import refuse_pandas

if TYPE_CHECKING:
    from ltvff.recording import RerunRecording


def _beam(study: ResolvedStudy) -> dict[str, Any] | None:
    """The BeamView's arguments when the study's plant logs its shape: the POI and the
    sensors as points on the beam ((signal, positions, label) each)."""
    plant = study.plant
    if plant is None or f"{plant.path}.shape" not in study.logged:
        return None
    name = plant.path
    return {
        "shape": f"{name}.shape",
        "positions": plant.block.display_positions(),
        "exaggeration": study.settings.exaggeration,
        "rigid": f"{name}.y_rb",
        "points": (
            (f"{name}.y", plant.poi, "POI"),
            (f"{name}.y_sensors", plant.block.sensors, "sensors"),
        ),
    }


def rerun_recording(
    path: Path, titles: dict[str, str], beam: dict[str, Any] | None
) -> RerunRecording:
    """The recording to `path` with these titles and the BeamView of these arguments."""
    from ltvff.recording import BeamPoints, BeamView, RerunRecording

    view = None
    if beam is not None:
        view = BeamView(**{**beam, "points": tuple(BeamPoints(*p) for p in beam["points"])})
    return RerunRecording(path, titles=titles, beam=view)


def recording_factory(path: Path, study: ResolvedStudy) -> partial[RerunRecording]:
    """What makes the recording of the study's run to `path` (picklable)."""
    return partial(rerun_recording, path, dict(study.titles), _beam(study))


def warm_up() -> None:
    """Import rerun and use it once, where the recording will be made (ltvff.recording): in the
    recording's own process (ltvff.forked_logger), which has no use for pandas. pyarrow imports
    pandas at its first conversion of Python data (0.3-0.4 s) only to ask whether that data is
    pandas', and rerun converts every name so; pandas refused there, pyarrow takes it as absent."""
    refuse_pandas()
    from ltvff.recording import warm_up as warm_up_rerun

    warm_up_rerun()
