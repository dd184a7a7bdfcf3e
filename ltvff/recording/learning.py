"""The rerun recording of `ltvff learn`: each trial's error and force against time, an entity
per trial (trials/03/error), and the metrics of every trial on a timeline of their own.

The file is written whole, from the trials so far, each time a trial ends (beside its place,
then moved there): a learning stopped early keeps a readable recording of what it did.
"""

from __future__ import annotations

import errno
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import rerun as rr

from blocks import LtvffError
from blocks.files import publish, temporary_beside
from blocks.spec import plain_name

from .layout import Track, blueprint, colours, log_static, send, time_column
from .logger import FLUSH_TIMEOUT_S

TRIAL_TIMELINE = "trial"
ERROR_TITLE = "tracking error e [m]"
FORCE_TITLE = "feedforward force u [N]"
METRICS_TITLE = "metrics per trial [nm] (timeline: trial)"
# the colours of the first trial's lines (light) and the last's (dark)
FIRST, LAST = np.array((158, 202, 225)), np.array((8, 48, 107))


def trial_path(trial: int, what: str) -> str:
    """Entity path of one trial's series: trial_path(3, "error") -> 'trials/03/error'."""
    return f"trials/{trial:02d}/{what}"


def metric_path(label: str) -> str:
    """Entity path of a metric's values per trial: 'scan max |e|' -> 'metrics/scan_max_e'."""
    return f"metrics/{plain_name(label)}"


def trial_colours(count: int) -> list[tuple[int, int, int]]:
    """`count` colours from light to dark: the later the trial, the darker its lines."""
    weights = np.linspace(0.0, 1.0, count) if count > 1 else np.ones(1)
    return [tuple(int(c) for c in np.rint(FIRST + w * (LAST - FIRST))) for w in weights]


def _trial_tracks(count: int, what: str, title: str) -> list[Track]:
    return [Track(what, trial_path(j, what), None, [f"trial {j}"], title) for j in range(count)]


def _send(
    stream: rr.RecordingStream,
    tracks: Sequence[Track],
    palette: Sequence[tuple[int, int, int]],
    times: list[rr.TimeColumn],
    rows: np.ndarray,
) -> None:
    """Each track's style and its row of values against `times`, one column per track."""
    for track, colour, row in zip(tracks, palette, rows, strict=True):
        log_static(stream, track.path, rr.SeriesLines(names=track.names, colors=[colour]))
        send(stream, track.path, times, rr.Scalars.columns(scalars=row))


def write_learning_recording(
    path: Path,
    name: str,
    t: np.ndarray,
    errors: np.ndarray,
    forces: np.ndarray,
    metrics_nm: Mapping[str, Sequence[float]],
) -> Path:
    """Write the recording of the trials (errors [m] and forces [N], trials x samples; each
    metric's label and its value per trial [nm]) to `path`, atomically."""
    stream = rr.RecordingStream("ltvff")
    if not stream.is_enabled():
        raise LtvffError("rerun is disabled (the environment sets RERUN=off)")
    count = len(errors)
    panels = {
        ERROR_TITLE: _trial_tracks(count, "error", ERROR_TITLE),
        FORCE_TITLE: _trial_tracks(count, "force", FORCE_TITLE),
        METRICS_TITLE: [
            Track(label, metric_path(label), None, [label], METRICS_TITLE) for label in metrics_nm
        ],
    }
    on_time, on_trial = [time_column(t)], [rr.TimeColumn(TRIAL_TIMELINE, sequence=range(count))]
    tmp = temporary_beside(path, suffix=".rrd")
    try:
        try:
            stream.send_recording_name(f"{name}: learning")
            stream.set_sinks(rr.FileSink(tmp), default_blueprint=blueprint(panels))
            _send(stream, panels[ERROR_TITLE], trial_colours(count), on_time, errors)
            _send(stream, panels[FORCE_TITLE], trial_colours(count), on_time, forces)
            metrics = np.array(list(metrics_nm.values()), dtype=float).reshape(-1, count)
            _send(stream, panels[METRICS_TITLE], colours(0, len(metrics)), on_trial, metrics)
            stream.flush(timeout_sec=FLUSH_TIMEOUT_S)
        finally:
            rr.disconnect(recording=stream)
        return publish(tmp, path)
    except RuntimeError as exc:
        raise OSError(
            errno.EIO, f"rerun could not write the recording ({exc})", str(path)
        ) from None
    finally:
        tmp.unlink(missing_ok=True)
