"""RerunRecording: a blocks Logger that records a run for the rerun viewer, a chunk at a time."""

from __future__ import annotations

import os
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import rerun as rr

from blocks import LtvffError
from blocks.files import publish, temporary_beside

from .beam import BeamDrawing, BeamView
from .layout import (
    block_panels,
    blueprint,
    colours,
    log_static,
    send,
    series_names,
    signal_path,
    time_column,
)

if TYPE_CHECKING:
    from blocks import System


class RerunRecording:
    """Records one run: each chosen signal (default: all logged) as a named, coloured time
    series on the timeline `sim_time`, sent in columns per chunk, and optionally the beam.

    Output: an .rrd file at `path` (written beside it and moved into place at the end of the
    run, finished or failed), a viewer it starts (`spawn=True`) or a running one
    (`connect="rerun+http://127.0.0.1:9876/proxy"`). `panels` maps plot titles to signals
    (default: one plot per block). Each recording has its own rerun.RecordingStream.
    """

    def __init__(
        self,
        path: str | os.PathLike[str] | None = None,
        *,
        signals: Sequence[str] | None = None,
        beam: BeamView | None = None,
        panels: Mapping[str, Sequence[str]] | None = None,
        spawn: bool = False,
        connect: str | None = None,
        spawn_port: int = 9876,
        application_id: str = "ltvff",
    ) -> None:
        if spawn and connect is not None:
            raise LtvffError("give spawn=True or connect=URL, not both", "connect")
        if path is None and not spawn and connect is None:
            raise LtvffError("give a path, spawn=True or connect=URL", "path")
        self.path = None if path is None else Path(path)
        self.signals = None if signals is None else tuple(signals)
        self.beam = beam
        self.panels = None if panels is None else {t: tuple(s) for t, s in panels.items()}
        self.url = f"rerun+http://127.0.0.1:{spawn_port}/proxy" if spawn else connect
        self.spawn_port = spawn_port if spawn else None
        self.application_id = application_id
        self._used = False
        self._stream: rr.RecordingStream | None = None
        self._partial: Path | None = None
        self._series: tuple[str, ...] = ()
        self._drawing: BeamDrawing | None = None

    def start(self, system: System, samples: int) -> None:
        """Check the configuration against the run, open the stream, log styles and layout."""
        if self._used:
            raise LtvffError("a RerunRecording records one run: make a new one for the next")
        self._used = True
        widths = {
            name: system.signals[name].stop - system.signals[name].start for name in system.logged
        }
        series = self._chosen(
            system.logged if self.signals is None else self.signals, widths, "signals"
        )
        wanted = block_panels(series) if self.panels is None else self.panels
        panels = {
            title: self._chosen(shown, dict.fromkeys(series), f"panels.{title}")
            for title, shown in wanted.items()
        }
        drawing = None if self.beam is None else self.beam.drawing(widths, system.Ts)
        stream = rr.RecordingStream(self.application_id, recording_id=uuid.uuid4())
        if not stream.is_enabled():
            raise LtvffError("rerun is disabled (the environment sets RERUN=off)")
        stream.send_recording_name(system.name)
        layout = blueprint(panels, drawing.views() if drawing else ())
        stream.set_sinks(*self._sinks(stream), default_blueprint=layout)
        first = 0
        for name in series:
            names = series_names(name, widths[name])
            log_static(
                stream,
                signal_path(name),
                rr.SeriesLines(names=names, colors=colours(first, len(names))),
            )
            first += len(names)
        if drawing is not None:
            drawing.setup(stream)
        self._stream, self._series, self._drawing = stream, series, drawing

    @staticmethod
    def _chosen(names: Sequence[str], known: Mapping[str, object], key: str) -> tuple[str, ...]:
        """`names` if every one is known, else an error naming the first that is not."""
        for name in names:
            if name not in known:
                raise LtvffError(
                    f"{name!r} is not a recorded signal; recorded: {', '.join(known)}", key
                )
        return tuple(names)

    def _sinks(self, stream: rr.RecordingStream) -> list[rr.FileSink | rr.GrpcSink]:
        """The file sink (to a temporary beside `path`) and the viewer's, as configured."""
        sinks: list[rr.FileSink | rr.GrpcSink] = []
        if self.path is not None:
            self._partial = temporary_beside(self.path, suffix=".rrd")
            sinks.append(rr.FileSink(self._partial))
        if self.spawn_port is not None:
            stream.spawn(port=self.spawn_port, connect=False)
        if self.url is not None:
            sinks.append(rr.GrpcSink(self.url))
        return sinks

    def chunk(self, t: np.ndarray, signals: dict[str, np.ndarray]) -> None:
        """Send each series' column for this chunk (one call per signal) and the beam's frames."""
        if self._stream is None:
            raise LtvffError(
                "chunk() before start(): hand the recording to System.run or Simulator.advance"
            )
        times = [time_column(t)]
        for name in self._series:
            send(self._stream, signal_path(name), times, rr.Scalars.columns(scalars=signals[name]))
        if self._drawing is not None:
            self._drawing.chunk(self._stream, t, signals)

    def finish(self) -> None:
        """Flush, close the sinks and move the .rrd into place (also after a failed run)."""
        if self._stream is None:
            return
        self._stream.flush()
        rr.disconnect(recording=self._stream)
        self._stream = None
        if self._partial is not None and self.path is not None:
            publish(self._partial, self.path)
            self._partial = None
