"""The rerun recording, read back from the .rrd: entities, lengths, times, values, styles, views."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import rerun as rr

from blocks import Diagram, LtvffError, Results, SimulationError, System
from ltvff.job_recording import recording_factory
from ltvff.recording import BeamPoints, BeamView, RerunRecording
from ltvff.scenario import load_scenario
from ltvff.settings import study_settings
from ltvff.study import resolve_study
from tests.study.rrd import Recorded, read_rrd

Ts = 1e-3
SAMPLES = 10_000  # three chunks of the engine's 4096
R = np.linspace(0.0, 0.6, 7)  # display positions of the fake shape [m]
SCALARS = "Scalars:scalars"
FRAMES = np.arange(0, SAMPLES, 20)  # the samples drawn at 50 Hz with Ts = 1 ms


@pytest.fixture(scope="module")
def system() -> System:
    """sine -> gain, a vector sine as a fake beam shape, ramps as rigid motion and POI."""
    d = Diagram("fake_beam")
    d.add("src", "sine", amplitude=1.0, frequency_hz=3.0)
    d.add("g", "gain", gain=-2.0)
    d.add("shape", "sine", amplitude=list(1e-6 * np.sin(np.pi * R / 0.6)), frequency_hz=5.0)
    d.add("rb", "ramp", slope=0.003)
    d.add("poi", "ramp", slope=0.06)  # r_p from 0 to 0.6 m over the run
    d.add("sensors", "constant", value=[1.0, 2.0])
    d.connect("src.y", "g.u")
    return d.build(Ts=Ts)


@pytest.fixture(scope="module")
def run(system: System, tmp_path_factory) -> tuple[Results, Recorded, Recorded]:
    path = tmp_path_factory.mktemp("rec") / "out" / "recording.rrd"
    beam = BeamView(
        "shape.y",
        R,
        exaggeration=1e4,
        rigid="rb.y",
        points=[BeamPoints("g.y", "poi.y", label="POI"), BeamPoints("sensors.y", [0.0, 0.6])],
        rate_hz=50.0,
    )
    results = system.run(samples=SAMPLES, loggers=[RerunRecording(path, beam=beam)])
    assert [p.name for p in path.parent.iterdir()] == ["recording.rrd"]  # no partial file left
    return results, read_rrd(path), read_rrd(path, blueprint=True)


def nanoseconds(k: np.ndarray) -> np.ndarray:
    return np.rint(k * Ts * 1e9).astype(np.int64)


def test_every_logged_signal_is_a_time_series_with_every_sample(run) -> None:
    results, recorded, _ = run
    for name in results:
        entity = "/signals/" + name.replace(".", "/")
        np.testing.assert_array_equal(recorded.times[entity], nanoseconds(np.arange(SAMPLES)))
        values = recorded.values(entity, SCALARS)
        expected = results[name].reshape(SAMPLES, -1)
        assert values.shape == expected.shape
        np.testing.assert_array_equal(values, expected)  # float64 on the wire: exact


def test_series_are_named_per_component_and_coloured_distinctly(run) -> None:
    _, recorded, _ = run
    assert recorded.static["/signals/g/y"]["SeriesLines:names"] == ["g.y"]
    shape = recorded.static["/signals/shape/y"]["SeriesLines:names"]
    assert shape == [f"shape.y[{i}]" for i in range(7)]
    colours = [
        c
        for s in ("src", "g", "shape", "rb", "poi")
        for c in recorded.static[f"/signals/{s}/y"]["SeriesLines:colors"]
    ]
    assert len(colours) == 11 and len(set(colours[:10])) == 10  # the palette has ten colours


def test_the_beam_is_drawn_at_the_display_rate_with_exaggerated_deflection(run) -> None:
    results, recorded, _ = run
    np.testing.assert_array_equal(recorded.times["/beam/shape"], nanoseconds(FRAMES))
    strips = recorded.values("/beam/shape", "LineStrips3D:strips")
    assert strips.shape == (FRAMES.size, 1, 7, 3)  # one strip of 7 points a frame
    np.testing.assert_allclose(strips[:, 0, :, 0], np.broadcast_to(R, (FRAMES.size, 7)), rtol=1e-7)
    np.testing.assert_allclose(
        strips[:, 0, :, 1], 1e4 * results["shape.y"][FRAMES], rtol=1e-6, atol=1e-9
    )
    assert np.all(strips[:, 0, :, 2] == 0.0)
    rest = recorded.static["/beam/rest"]["LineStrips3D:strips"]
    assert rest == [[[0.0, 0.0, 0.0], [pytest.approx(0.6), 0.0, 0.0]]]


def test_points_sit_on_the_beam_without_the_rigid_motion(run) -> None:
    results, recorded, _ = run
    poi = recorded.values("/beam/points/POI", "Points3D:positions")
    assert poi.shape == (FRAMES.size, 1, 3)
    np.testing.assert_allclose(poi[:, 0, 0], results["poi.y"][FRAMES], rtol=1e-6, atol=1e-7)
    deflection = 1e4 * (results["g.y"][FRAMES] - results["rb.y"][FRAMES])
    np.testing.assert_allclose(poi[:, 0, 1], deflection, rtol=1e-6, atol=1e-5)
    sensors = recorded.values("/beam/points/sensors.y", "Points3D:positions")
    assert sensors.shape == (FRAMES.size, 2, 3)
    np.testing.assert_allclose(
        sensors[:, :, 0], np.broadcast_to([0.0, 0.6], (FRAMES.size, 2)), atol=1e-7
    )
    expected = 1e4 * (np.array([1.0, 2.0]) - results["rb.y"][FRAMES, None])
    np.testing.assert_allclose(sensors[:, :, 1], expected, rtol=1e-6)
    assert recorded.static["/beam/points/sensors.y"]["Points3D:labels"] == [
        "sensors.y[0]",
        "sensors.y[1]",
    ]
    assert recorded.static["/beam/points/POI"]["Points3D:labels"] == ["POI"]


def test_the_rigid_body_moves_at_true_scale_on_its_track(run) -> None:
    results, recorded, _ = run
    body = recorded.values("/rigid/body", "Points3D:positions")
    np.testing.assert_allclose(body[:, 0, 1], results["rb.y"][FRAMES], rtol=1e-6, atol=1e-9)
    assert np.all(body[:, 0, [0, 2]] == 0.0)
    track = np.array(recorded.static["/rigid/track"]["LineStrips3D:strips"][0])
    np.testing.assert_allclose(track[:, 1], [0.0, results["rb.y"][FRAMES].max()], rtol=1e-6)


def view_names(blueprint: Recorded) -> dict[str, str]:
    """Display name -> kind of each view in a blueprint."""
    return {
        values["ViewBlueprint:display_name"][0]: values["ViewBlueprint:class_identifier"][0]
        for values in blueprint.static.values()
        if "ViewBlueprint:display_name" in values
    }


def test_the_blueprint_lays_out_plots_and_the_beam_on_sim_time(run) -> None:
    _, _, blueprint = run
    assert view_names(blueprint) == {
        "src": "TimeSeries",
        "g": "TimeSeries",
        "shape": "TimeSeries",
        "rb": "TimeSeries",
        "poi": "TimeSeries",
        "sensors": "TimeSeries",
        "beam: r [m] across, deflection [m] x 10000 up, rigid motion removed": "3D",
        "rigid-body position rb.y [m] (true scale)": "3D",
    }
    assert blueprint.static["/time_panel"]["TimePanelBlueprint:timeline"] == ["sim_time"]


def test_chosen_signals_and_panels(system: System, tmp_path: Path) -> None:
    path = tmp_path / "r.rrd"
    recording = RerunRecording(
        path, signals=["g.y", "shape.y"], panels={"errors": ["g.y"], "shapes": ["shape.y"]}
    )
    system.run(samples=100, loggers=[recording])
    recorded = read_rrd(path)
    assert set(recorded.times) == {"/signals/g/y", "/signals/shape/y"}
    views = view_names(read_rrd(path, blueprint=True))
    assert views == {"errors": "TimeSeries", "shapes": "TimeSeries"}


def test_beam_frames_are_never_further_apart_than_one_over_the_rate(
    system: System, tmp_path: Path
) -> None:
    for rate_hz, stride in ((600.0, 1), (400.0, 2), (50.0, 20)):  # 1 / (rate Ts): 1.7, 2.5, 20
        path = tmp_path / f"beam{rate_hz:g}.rrd"
        beam = BeamView("shape.y", R, 1e3, rate_hz=rate_hz)
        system.run(samples=100, loggers=[RerunRecording(path, signals=[], beam=beam)])
        times = read_rrd(path).times["/beam/shape"]
        np.testing.assert_array_equal(times, nanoseconds(np.arange(0, 100, stride)))


def test_the_beam_alone_without_rigid_motion(system: System, tmp_path: Path) -> None:
    path = tmp_path / "beam.rrd"
    beam = BeamView("shape.y", R, 1e3, points=[BeamPoints("g.y", "poi.y")], rate_hz=1e6)
    results = system.run(samples=100, loggers=[RerunRecording(path, signals=[], beam=beam)])
    recorded = read_rrd(path)
    assert set(recorded.times) == {"/beam/shape", "/beam/points/g.y"}  # every sample drawn
    poi = recorded.values("/beam/points/g.y", "Points3D:positions")
    np.testing.assert_allclose(poi[:, 0, 1], 1e3 * results["g.y"], rtol=1e-6)  # as given
    views = view_names(read_rrd(path, blueprint=True))
    assert views == {"beam: r [m] across, deflection [m] x 1000 up": "3D"}


def view_contents(blueprint: Recorded) -> dict[str, list[str]]:
    """Display name -> the entities each view shows (its '+ /path' queries)."""
    contents = {}
    for path, values in blueprint.static.items():
        if "ViewBlueprint:display_name" in values:
            queries = blueprint.static[f"{path}/ViewContents"]["ViewContents:query"]
            contents[values["ViewBlueprint:display_name"][0]] = [
                q.removeprefix("+ ") for q in queries
            ]
    return contents


def test_titled_signals_are_entities_and_plots_of_their_own(system: System, tmp_path: Path) -> None:
    path = tmp_path / "titled.rrd"
    titles = {"g.y": "gain output [m]"}
    results = system.run(
        samples=100, loggers=[RerunRecording(path, signals=["g.y", "shape.y"], titles=titles)]
    )
    recorded = read_rrd(path)
    entity = "/signals/gain\\ output\\ \\[m\\]"  # rerun's escaping of spaces and brackets
    assert set(recorded.times) == {entity, "/signals/shape/y"}
    np.testing.assert_array_equal(recorded.values(entity, SCALARS)[:, 0], results["g.y"])
    assert recorded.static[entity]["SeriesLines:names"] == ["g.y"]  # the signal it is
    contents = view_contents(read_rrd(path, blueprint=True))
    assert contents == {"gain output [m]": [entity], "shape": ["/signals/shape/y"]}


def test_declared_components_must_match_the_output(
    system: System, tmp_path: Path, monkeypatch
) -> None:
    constant = type(system.blocks["sensors"])  # a 2-wide output declaring one component
    monkeypatch.setattr(constant, "components", {"y": (("position", "m"),)})
    with pytest.raises(LtvffError, match="declares 1 components for its 2-wide 'y'") as info:
        system.run(samples=10, loggers=[RerunRecording(tmp_path / "r.rrd")])
    assert info.value.key == "components"


def test_synthetic_chunks_of_scalar_and_vector_signals(system: System, tmp_path: Path) -> None:
    path = tmp_path / "synthetic.rrd"
    recording = RerunRecording(path, signals=["src.y", "shape.y"])
    recording.start(system, 300)
    rng = np.random.default_rng(0)
    sent = []
    for first in (0, 100, 200):  # chunks as the engine hands them: (n,) and (n, width) views
        block = rng.standard_normal((100, 8))
        t = np.arange(first, first + 100) * Ts
        recording.chunk(t, {"src.y": block[:, 0], "shape.y": block[:, 1:]})
        sent.append(block)
    recording.finish()
    recording.finish()  # a second finish does nothing
    recorded = read_rrd(path)
    block = np.concatenate(sent)
    np.testing.assert_array_equal(recorded.values("/signals/src/y", SCALARS)[:, 0], block[:, 0])
    np.testing.assert_array_equal(recorded.values("/signals/shape/y", SCALARS), block[:, 1:])
    np.testing.assert_array_equal(recorded.times["/signals/src/y"], nanoseconds(np.arange(300)))


def test_two_recordings_of_one_run_coexist(system: System, tmp_path: Path) -> None:
    first, second = tmp_path / "a.rrd", tmp_path / "b.rrd"
    loggers = [RerunRecording(first, signals=["src.y"]), RerunRecording(second, signals=["g.y"])]
    system.run(samples=500, loggers=loggers)
    assert set(read_rrd(first).times) == {"/signals/src/y"}
    assert set(read_rrd(second).times) == {"/signals/g/y"}
    assert len(read_rrd(second).times["/signals/g/y"]) == 500


def test_a_simulator_records_every_advance_until_closed(system: System, tmp_path: Path) -> None:
    """One recording of a stepped session: two advances around a parameter change."""
    path = tmp_path / "session.rrd"
    with system.simulator(loggers=[RerunRecording(path, signals=["g.y"])]) as simulator:
        simulator.advance(3000)
        simulator.set_param("g.gain", -4.0)
        simulator.advance_to(7.5)  # to sample 7500
        assert not path.exists()  # published when the session closes
    results = simulator.results()
    recorded = read_rrd(path)
    np.testing.assert_array_equal(recorded.times["/signals/g/y"], nanoseconds(np.arange(7500)))
    np.testing.assert_array_equal(recorded.values("/signals/g/y", SCALARS)[:, 0], results["g.y"])
    source = np.sin(2 * np.pi * 3.0 * np.arange(7500) * Ts)
    np.testing.assert_allclose(results["g.y"][:3000], -2.0 * source[:3000], atol=1e-12)
    np.testing.assert_allclose(results["g.y"][3000:], -4.0 * source[3000:], atol=1e-12)
    simulator.close()  # closing again does nothing


def test_a_failed_flush_whose_sink_rerun_never_closes_does_not_hold_the_run(
    system: System, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """rerun may wait without end for a sink whose flush failed (seen once with a full disk):
    the recording says what failed within CLOSE_TIMEOUT_S, leaves no file, and takes the stream
    out of rerun's exit flush, which would wait for it too."""
    from ltvff.recording import logger as recording_logger

    released, unregistered, raised = threading.Event(), [], []

    def failed_flush(self: rr.RecordingStream, *, timeout_sec: float) -> None:
        raise RuntimeError("Failed to write: Input/output error")

    monkeypatch.setattr(rr.RecordingStream, "flush", failed_flush)
    monkeypatch.setattr(rr, "disconnect", lambda recording=None: released.wait())
    monkeypatch.setattr(rr, "unregister_shutdown", lambda: unregistered.append(True))
    monkeypatch.setattr(recording_logger, "CLOSE_TIMEOUT_S", 0.2)

    def record() -> None:
        with pytest.raises(OSError) as error:
            system.run(samples=100, loggers=[RerunRecording(tmp_path / "r.rrd")])
        raised.append(error.value)

    running = threading.Thread(target=record, daemon=True)
    running.start()
    running.join(60.0)
    released.set()
    assert not running.is_alive(), "the recording waited for the sink rerun did not close"
    assert "rerun could not write the recording (Failed to write" in str(raised[0])
    assert unregistered == [True]
    assert list(tmp_path.iterdir()) == []


def test_a_failed_session_publishes_its_recording(tmp_path: Path) -> None:
    path = tmp_path / "session.rrd"
    simulator = diverging().build(Ts=Ts).simulator(loggers=[RerunRecording(path, signals=["q.y"])])
    simulator.advance(200)
    with pytest.raises(SimulationError):
        simulator.advance(800)
    assert len(read_rrd(path).times["/signals/q/y"]) == 500


def diverging() -> Diagram:
    """1 / x with x zero at t = 0.5 s."""
    d = Diagram("diverging")
    d.add("one", "constant", value=1.0)
    d.add("x", "ramp", slope=1.0, initial=-0.5)
    d.add("q", "product", ops="*/")
    d.connect("one.y", "q.u1")
    d.connect("x.y", "q.u2")
    return d


def test_a_failed_run_keeps_what_it_recorded(tmp_path: Path) -> None:
    path = tmp_path / "r.rrd"
    with pytest.raises(SimulationError):
        diverging().build(Ts=Ts).run(t_end=1.0, loggers=[RerunRecording(path, signals=["q.y"])])
    assert len(read_rrd(path).times["/signals/q/y"]) == 500


def beam(**changes) -> BeamView:
    return BeamView(**({"shape": "shape.y", "positions": R, "exaggeration": 1e4} | changes))


@pytest.mark.parametrize(
    ("options", "key"),
    [
        ({"signals": ["nope.y"]}, "signals"),
        ({"signals": ["shape.y"], "panels": {"errors": ["shape.y", "rb.y"]}}, "panels.errors"),
        ({"signals": ["g.y"], "titles": {"src.y": "source [m]"}}, "titles"),
        ({"titles": {"src.y": "sine [m]", "g.y": "sine [m]"}}, "titles"),
        ({"beam": beam(shape="nope.y")}, "beam.shape"),
        ({"beam": beam(positions=R[:-1])}, "beam.positions"),
        ({"beam": beam(exaggeration=0.0)}, "beam.exaggeration"),
        ({"beam": beam(rate_hz=-1.0)}, "beam.rate_hz"),
        ({"beam": beam(rigid="shape.y")}, "beam.rigid"),
        ({"beam": beam(points=[BeamPoints("sensors.y", [0.1])])}, "beam.points[0].positions"),
        ({"beam": beam(points=[BeamPoints("g.y", "shape.y")])}, "beam.points[0].positions"),
        ({"beam": beam(points=[BeamPoints("no.y", "poi.y")])}, "beam.points[0].signal"),
    ],
)
def test_bad_configurations_are_named_before_the_run(
    system: System, tmp_path: Path, options: dict, key: str
) -> None:
    with pytest.raises(LtvffError) as info:
        system.run(samples=10, loggers=[RerunRecording(tmp_path / "r.rrd", **options)])
    assert info.value.key == key
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_outputs_must_be_given_once_and_a_recording_records_one_run(
    system: System, tmp_path: Path
) -> None:
    with pytest.raises(LtvffError) as info:
        RerunRecording()
    assert info.value.key == "path"
    with pytest.raises(LtvffError) as info:
        RerunRecording(spawn=True, connect="rerun+http://127.0.0.1:9876/proxy")
    assert info.value.key == "connect"
    recording = RerunRecording(tmp_path / "r.rrd")
    system.run(samples=10, loggers=[recording])
    with pytest.raises(LtvffError, match="one run"):
        system.run(samples=10, loggers=[recording])


@pytest.fixture(scope="module")
def paper(tmp_path_factory) -> tuple[Results, Recorded, Recorded]:
    """The paper scenario recorded as `ltvff run` records it (3400 samples at Ts = 0.1 ms)."""
    spec = load_scenario()
    system = spec.build()
    path = tmp_path_factory.mktemp("paper") / "recording.rrd"
    recording = recording_factory(path, resolve_study(study_settings(spec), system))()
    results = system.run(t_end=spec.sim()["t_end"], loggers=[recording], progress=False)
    return results, read_rrd(path), read_rrd(path, blueprint=True)


def escaped(name: str) -> str:
    """An entity path part as rerun escapes it (spaces, brackets, slashes, commas)."""
    return "".join("\\" + c if c in " []/^," else c for c in name)


SETPOINT = (
    "position [m]",
    "velocity [m/s]",
    "acceleration [m/s^2]",
    "jerk [m/s^3]",
    "snap [m/s^4]",
)


def test_the_setpoint_is_one_plot_per_component_with_its_unit(paper) -> None:
    results, recorded, blueprint = paper
    contents = view_contents(blueprint)
    for i, component in enumerate(SETPOINT):
        entity = f"/signals/setpoint/{escaped(component)}"
        np.testing.assert_array_equal(
            recorded.values(entity, SCALARS)[:, 0], results["setpoint.ref"][:, i]
        )
        assert recorded.static[entity]["SeriesLines:names"] == [f"setpoint.ref[{i}]"]
        assert contents[f"setpoint {component}"] == [entity]  # a plot of its own
    assert not any(e.startswith("/signals/setpoint/ref") for e in recorded.times)


def test_the_beam_is_drawn_every_sample_with_the_poi_moving_along(paper) -> None:
    results, recorded, _ = paper
    every = np.rint(results.t * 1e9).astype(np.int64)
    assert results.samples == 3400
    for entity in ("/beam/shape", "/beam/points/POI", "/rigid/body"):
        np.testing.assert_array_equal(recorded.times[entity], every)
    poi = recorded.values("/beam/points/POI", "Points3D:positions")[:, 0]
    np.testing.assert_allclose(poi[:, 0], results["poi.r_p"], rtol=1e-6, atol=1e-7)  # r along x
    assert np.ptp(poi[:, 0]) > 0.15  # r_p = 0.1 + ... sweeps along the beam
    deflection = 2e5 * (results["plant.y"] - results["plant.y_rb"])
    np.testing.assert_allclose(poi[:, 1], deflection, rtol=1e-5, atol=1e-6)


def test_the_study_signals_are_named_for_what_they_are_with_units(paper) -> None:
    results, recorded, blueprint = paper
    titles = {
        "err.y": "tracking error e [m]",
        "ff.u": "feedforward force u_ff [N]",
        "fb.u": "force fb.u [N]",
        "poi.r_p": "POI position on the beam r_p [m]",
        "plant.y": "displacement at the POI y [m]",
        "plant.y_rb": "rigid-body position y_rb [m]",
        "plant.y_sensors": "displacement at the sensors y_sensors [m]",
        "plant.shape": "beam deflection without rigid motion [m]",
    }
    contents = view_contents(blueprint)
    for name, title in titles.items():
        entity = f"/signals/{escaped(title)}"
        values = recorded.values(entity, SCALARS)
        np.testing.assert_array_equal(values, results[name].reshape(results.samples, -1))
        assert contents[title] == [entity]
    assert set(recorded.times) == {
        *(f"/signals/{escaped(t)}" for t in titles.values()),
        *(f"/signals/setpoint/{escaped(c)}" for c in SETPOINT),
        "/beam/shape", "/beam/points/POI", "/beam/points/sensors", "/rigid/body",
    }  # fmt: skip
    assert set(view_names(blueprint)) == {
        *titles.values(),
        *(f"setpoint {c}" for c in SETPOINT),
        "beam: r [m] across, deflection [m] x 200000 up, rigid motion removed",
        "rigid-body position plant.y_rb [m] (true scale)",
    }


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def proxy(tmp_path: Path) -> Iterator[tuple[int, Path]]:
    """A rerun gRPC proxy on a free port saving what it receives (stands in for a viewer)."""
    executable = shutil.which("rerun")
    if executable is None:
        pytest.skip("the rerun command is not installed")
    port, saved = free_port(), tmp_path / "received.rrd"
    server = subprocess.Popen(  # a session of its own: `rerun` is a wrapper around the binary
        [executable, "--serve-grpc", "--port", str(port), "--save", str(saved)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.1)
        yield port, saved
    finally:
        os.killpg(server.pid, signal.SIGTERM)  # the wrapper and the binary it started
        server.wait(timeout=10)


def received_rows(saved: Path, entity: str, expected: int) -> int:
    """Rows of `entity` the proxy has saved, waiting (up to 20 s) for `expected` of them."""
    deadline, rows = time.monotonic() + 20, 0
    while time.monotonic() < deadline and rows < expected:
        time.sleep(0.2)
        if saved.exists():
            rows = len(read_rrd(saved).times.get(entity, []))
    return rows


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_connect_streams_to_a_running_viewer(system: System, proxy) -> None:
    port, saved = proxy
    recording = RerunRecording(connect=f"rerun+http://127.0.0.1:{port}/proxy", signals=["src.y"])
    system.run(samples=5000, loggers=[recording])
    assert received_rows(saved, "/signals/src/y", 5000) == 5000


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_spawn_starts_a_viewer_and_streams_to_it(system: System, proxy, monkeypatch) -> None:
    port, saved = proxy
    spawned = []
    # the proxy stands in for the viewer that spawn would start
    monkeypatch.setattr(rr.RecordingStream, "spawn", lambda self, **kw: spawned.append(kw))
    system.run(samples=2000, loggers=[RerunRecording(spawn=True, spawn_port=port, signals=["g.y"])])
    assert spawned == [{"port": port, "connect": False}]
    assert received_rows(saved, "/signals/g/y", 2000) == 2000


RECORDED_AS_THE_RECORDER_DOES = """
import sys, warnings
warnings.simplefilter("error")  # rerun warns when a conversion fails
from ltvff.job_recording import recording_factory, warm_up
warm_up()  # as the recording's process warms up: pandas refused
from ltvff.scenario import load_scenario
from ltvff.settings import study_settings
from ltvff.study import resolve_study
spec = load_scenario()
system = spec.build()
recording = recording_factory(sys.argv[1], resolve_study(study_settings(spec), system))()
system.run(t_end=spec.sim()["t_end"], loggers=[recording], progress=False)
print("pandas" in sys.modules)
"""


def test_the_recording_process_makes_the_same_recording_without_pandas(paper, tmp_path) -> None:
    """The recording's process refuses pandas (pyarrow would import it, 0.3 s, to ask whether
    each name rerun converts is a pandas object): its recording is the one made here."""
    path = tmp_path / "recording.rrd"
    done = subprocess.run(
        [sys.executable, "-c", RECORDED_AS_THE_RECORDER_DOES, str(path)],
        capture_output=True,
        text=True,
        env={**os.environ, "RUST_LOG": "off"},
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["False"]
    _, recorded, blueprint = paper
    again, blueprint_again = read_rrd(path), read_rrd(path, blueprint=True)
    assert again.times.keys() == recorded.times.keys()
    for entity, times in recorded.times.items():
        np.testing.assert_array_equal(again.times[entity], times)
        assert again.rows[entity].keys() == recorded.rows[entity].keys()
        for component, rows in recorded.rows[entity].items():
            assert again.rows[entity][component] == rows, (entity, component)

    def timeless(static: dict[str, dict[str, object]]) -> dict[str, dict[str, object]]:
        """The static values but when the recording was made."""
        return {
            entity: {k: v for k, v in values.items() if k != "RecordingInfo:start_time"}
            for entity, values in static.items()
        }

    assert timeless(again.static) == timeless(recorded.static)
    assert view_names(blueprint_again) == view_names(blueprint)
    assert view_contents(blueprint_again) == view_contents(blueprint)
