"""RerunRecording: a blocks Logger that records a run for the rerun viewer, a chunk at a time."""

from __future__ import annotations

import errno
import os
import shutil
import socket
import sys
import threading
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import urlsplit

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from blocks import LtvffError
from blocks.files import publish, temporary_beside

from .beam import BeamDrawing, BeamView
from .layout import Track, blueprint, colours, default_panels, log_static, send, time_column, tracks

if TYPE_CHECKING:
    from blocks import System

FLUSH_TIMEOUT_S = 60.0  # a sink that cannot take the data (a full disk, no viewer) fails, not hangs
CONNECT_TIMEOUT_S = 5.0
CLOSE_TIMEOUT_S = 10.0  # for rerun to close a sink whose flush failed, which it may never do
FULL_DISK_BYTES = 2**20  # free space below which a failed file sink is a full disk


def viewer_url(spawn: bool, connect: str | None, spawn_port: int = 9876) -> str | None:
    """The gRPC URL of the viewer asked for (a spawned one listens on localhost), or None;
    a URL rerun does not accept is refused."""
    if spawn and connect is not None:
        raise LtvffError("give spawn=True or connect=URL, not both", "connect")
    url = f"rerun+http://127.0.0.1:{spawn_port}/proxy" if spawn else connect
    if url is not None:
        try:
            rr.GrpcSink(url)
        except RuntimeError as exc:
            raise LtvffError(f"{exc}; e.g. rerun+http://127.0.0.1:9876/proxy", "connect") from None
    return url


def check_display() -> None:
    """Refuse to spawn a viewer where no window can open: outside macOS and Windows a window
    needs X11 or Wayland, named by the environment."""
    if sys.platform in ("darwin", "win32"):
        return
    if not any(os.environ.get(name) for name in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")):
        raise LtvffError(
            "no display to open a rerun viewer on (DISPLAY and WAYLAND_DISPLAY are unset); "
            "open the recording with `rerun FILE` where there is one",
            "spawn",
        )


def warm_up() -> None:
    """Send a blueprint once, into memory: rerun's first use (~0.3 s) done before a recording
    is asked for, by a process that will make one (ltvff.forked_logger)."""
    stream = rr.RecordingStream("ltvff-warm-up")
    stream.memory_recording()
    stream.send_blueprint(rrb.Blueprint(rrb.TimeSeriesView()))
    rr.disconnect(recording=stream)


def _disconnect(stream: rr.RecordingStream, failed: bool) -> None:
    """Close the stream's sinks. After a failed flush rerun may wait for the failed sink
    without end: then the stream is closed by a thread given CLOSE_TIMEOUT_S, and one it has
    not closed by then is left behind, with rerun's exit flush, which would wait for it too."""
    if not failed:
        rr.disconnect(recording=stream)
        return
    closing = threading.Thread(target=rr.disconnect, kwargs={"recording": stream}, daemon=True)
    closing.start()
    closing.join(CLOSE_TIMEOUT_S)
    if closing.is_alive():
        rr.unregister_shutdown()


def _check_listening(url: str, key: str) -> None:
    """Refuse a viewer URL nothing listens at (a quick TCP connect, before rerun's gRPC client
    retries for seconds)."""
    parts = urlsplit(url)
    port = parts.port or (80 if parts.scheme == "rerun+http" else 443)
    try:
        socket.create_connection((parts.hostname, port), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        raise LtvffError(f"no rerun viewer at {url} ({exc.strerror or exc})", key) from None


def _components(system: System, signal: str) -> tuple[tuple[str, str], ...] | None:
    """The (name, unit) of each component of a block's vector output, as its block declares
    them; None when it declares none."""
    path, _, port = signal.rpartition(".")
    block = system.blocks.get(path)
    declared = None if block is None else block.components.get(port)
    width = system.signals[signal].stop - system.signals[signal].start
    if declared is not None and len(declared) != width:
        raise LtvffError(
            f"block {path!r} declares {len(declared)} components for its {width}-wide {port!r}",
            "components",
        )
    return declared


class RerunRecording:
    """Records one run: each chosen signal (default: all logged) as a named, coloured time
    series on the timeline `sim_time`, sent in columns per chunk, and optionally the beam.
    `titles` names signals for what they are, with their unit ({"err.y": "tracking error e
    [m]"}): each titled signal is an entity and a plot of that name. A vector output whose
    block declares its `components` is one entity and plot per component, named with its unit.

    Output: an .rrd file at `path` (written beside it and moved into place at the end of the
    run, finished or failed), a viewer it starts (`spawn=True`) or a running one
    (`connect="rerun+http://127.0.0.1:9876/proxy"`). `panels` maps plot titles to signals
    (default: a plot per titled signal or component, one per block for the others).
    Each recording has its own rerun.RecordingStream.
    """

    def __init__(
        self,
        path: str | os.PathLike[str] | None = None,
        *,
        signals: Sequence[str] | None = None,
        titles: Mapping[str, str] | None = None,
        beam: BeamView | None = None,
        panels: Mapping[str, Sequence[str]] | None = None,
        spawn: bool = False,
        connect: str | None = None,
        spawn_port: int = 9876,
        application_id: str = "ltvff",
    ) -> None:
        self.url = viewer_url(spawn, connect, spawn_port)
        if path is None and self.url is None:
            raise LtvffError("give a path, spawn=True or connect=URL", "path")
        self.path = None if path is None else Path(path)
        self.signals = None if signals is None else tuple(signals)
        self.titles = dict(titles or {})
        self.beam = beam
        self.panels = None if panels is None else {t: tuple(s) for t, s in panels.items()}
        self.spawn_port = spawn_port if spawn else None
        self.application_id = application_id
        self._used = False
        self._stream: rr.RecordingStream | None = None
        self._partial: Path | None = None
        self._tracks: list[Track] = []
        self._drawing: BeamDrawing | None = None
        self._layout: rrb.Blueprint | None = None
        self._recording_id = str(uuid.uuid4())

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
        self._chosen(list(self.titles), dict.fromkeys(series), "titles")
        recorded = self._tracks_of(system, series, widths)
        if self.panels is None:
            panels = default_panels(recorded)
        else:
            panels = {
                title: self._shown(
                    recorded, self._chosen(shown, dict.fromkeys(series), f"panels.{title}")
                )
                for title, shown in self.panels.items()
            }
        drawing = None if self.beam is None else self.beam.drawing(widths, system.Ts)
        stream = rr.RecordingStream(self.application_id, recording_id=self._recording_id)
        if not stream.is_enabled():
            raise LtvffError("rerun is disabled (the environment sets RERUN=off)")
        self._stream, self._tracks, self._drawing = stream, recorded, drawing
        try:
            layout = blueprint(panels, drawing.views() if drawing else ())
            self._open(stream, system.name, layout)
        except BaseException:
            self._close()
            self._discard()
            raise

    def _tracks_of(
        self, system: System, series: Sequence[str], widths: Mapping[str, int]
    ) -> list[Track]:
        """The entities of the chosen signals, under their titles and their blocks' declared
        components; two signals that would share an entity are refused."""
        recorded = [
            track
            for signal in series
            for track in tracks(
                signal, widths[signal], self.titles.get(signal), _components(system, signal)
            )
        ]
        paths = [track.path for track in recorded]
        for track in recorded:
            if paths.count(track.path) > 1:
                raise LtvffError(f"two signals are titled {track.title!r}", "titles")
        return recorded

    @staticmethod
    def _shown(recorded: Sequence[Track], signals: Sequence[str]) -> list[Track]:
        """The tracks of the given signals, in the order the signals are given."""
        return [track for signal in signals for track in recorded if track.signal == signal]

    def _open(self, stream: rr.RecordingStream, name: str, layout: rrb.Blueprint) -> None:
        """Attach the sinks and log what holds for the whole run: name, layout, styles."""
        stream.send_recording_name(name)
        stream.set_sinks(*self._sinks(stream), default_blueprint=layout)
        self._layout = layout
        first = 0
        for track in self._tracks:
            style = rr.SeriesLines(names=track.names, colors=colours(first, len(track.names)))
            log_static(stream, track.path, style)
            first += len(track.names)
        if self._drawing is not None:
            self._drawing.setup(stream)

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
        for track in self._tracks:
            values = signals[track.signal]
            if track.column is not None:
                values = values[:, track.column]
            send(self._stream, track.path, times, rr.Scalars.columns(scalars=values))
        if self._drawing is not None:
            self._drawing.chunk(self._stream, t, signals)

    def finish(self) -> None:
        """Flush, close the sinks and move the .rrd into place (also after a failed run). A sink
        that cannot take the data is an error naming the file (a full disk) or the viewer, and
        leaves no partial file behind."""
        if self._stream is None:
            return
        failure = self._close()
        try:
            if failure is not None:
                raise failure
            if self._partial is not None and self.path is not None:
                publish(self._partial, self.path)
        finally:
            self._discard()

    def _close(self) -> Exception | None:
        """Flush and disconnect the stream: None, or the error of the sink that failed."""
        stream, self._stream = self._stream, None
        if stream is None:
            return None
        failure: Exception | None = None
        try:
            stream.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except RuntimeError as exc:
            failure = self._failure(str(exc))
        finally:
            _disconnect(stream, failed=failure is not None)
        return failure

    def _failure(self, reason: str) -> Exception:
        """What a failed flush means: the viewer unreachable (rerun's gRPC client says so), or
        the file not written: a full disk when its folder has no room left."""
        if self.path is None or "grpc" in reason.lower():
            key = "connect" if self.spawn_port is None else "spawn"
            return LtvffError(f"no rerun viewer took the recording at {self.url} ({reason})", key)
        if shutil.disk_usage(self.path.parent).free < FULL_DISK_BYTES:
            return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self.path))
        return OSError(errno.EIO, f"rerun could not write the recording ({reason})", str(self.path))

    def _discard(self) -> None:
        """Remove the partial file, if still there (a recording that failed)."""
        if self._partial is not None:
            self._partial.unlink(missing_ok=True)
            self._partial = None

    def show(
        self, *, spawn: bool = False, connect: str | None = None, spawn_port: int = 9876
    ) -> None:
        """Send the finished recording's file to a rerun viewer: one started now (spawn) or the
        running one at `connect`; for callers that write their other files first. A viewer that
        cannot be reached is an LtvffError naming it ('spawn' or 'connect')."""
        if self.path is None or self._layout is None or self._stream is not None:
            raise LtvffError("show() sends a finished recording's file: give it a path", "path")
        url = viewer_url(spawn, connect, spawn_port)
        if url is None:
            raise LtvffError("give spawn=True or connect=URL", "connect")
        key = "spawn" if spawn else "connect"
        if spawn:
            check_display()
        stream = rr.RecordingStream(self.application_id, recording_id=self._recording_id)
        failed = False
        try:
            if spawn:
                stream.spawn(port=spawn_port, connect=False)
            _check_listening(url, key)
            stream.set_sinks(rr.GrpcSink(url), default_blueprint=self._layout)
            rr.send_chunks(RrdReader(self.path).stream(), recording=stream)
            stream.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except RuntimeError as exc:
            failed = True
            raise LtvffError(f"no rerun viewer took the recording at {url} ({exc})", key) from None
        finally:
            _disconnect(stream, failed)
