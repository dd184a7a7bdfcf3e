"""The figures say what they show: log |e| of every variant, a zoom that zooms the value too,
SI units sized to the data, the Bode plot's input, output and Nyquist frequency, units on sweep
axes, paper names only for the paper's study, and a plain diagram's logged signals."""

from __future__ import annotations

import io
from functools import partial
from pathlib import Path
from typing import Any

import matplotlib as mpl
import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.image import imread

from blocks import Results
from ltvff import drawing, figure_panels, figures
from ltvff.bode import bode_response
from ltvff.cli import EXIT_OK, main
from ltvff.drawing import FigureTask
from ltvff.scenario import load_scenario, packaged_scenario
from ltvff.settings import StudySettings, paper_study
from ltvff.sweep.figure_plan import axis_units
from ltvff.sweep.figures import sweep_figure
from ltvff.sweep.job import SweepResult
from ltvff.sweep.plan import GridAxis, SweepPlan
from ltvff.variants import variants
from plants.modes_blocks import ModalBeam

T = np.linspace(0.0, 0.3, 3001)
SCAN = (0.1, 0.2)
INSIDE = (SCAN[0] <= T) & (SCAN[1] >= T)


def _error(peak: float, inside: float) -> np.ndarray:
    """An error of `peak` [m] outside the scan and a small positive ripple about `inside` in it."""
    return np.where(INSIDE, inside * (1.5 + 0.5 * np.sin(200 * T)), peak * np.sin(40 * T))


def _pixels(figure: Figure, png: Any = figure_panels.write_png) -> np.ndarray:
    """The figure's PNG decoded: its pixels (RGBA)."""
    target = io.BytesIO()
    png(figure, target)
    return imread(io.BytesIO(target.getvalue()))


def _started_ahead() -> dict[figure_panels.Panels, tuple[str, tuple[Any, ...]]]:
    """A drawing (name, arguments) for each panels a figure is made ahead of: linear, shared
    and log axes with their minor ticks."""
    variants = {"none": _error(24e-6, 2e-6), "best": _error(0.4e-9, 0.3e-10)}
    reference = np.column_stack([np.sin(k + 40 * T) for k in range(5)])
    bode = bode_response(ModalBeam(n_modes=3), (0.0, 0.2), 1e-4)
    return {
        figure_panels.TRACKING: ("tracking_error", (T, variants, SCAN, "Tracking error e")),
        figures.SETPOINT: ("setpoint", (T, reference, SCAN, "setpoint")),
        figures.ONE_PANEL: ("compliance_over_trajectory", (T, 0.3 * T, 1e-9 * (1 + T), "C")),
        figures.BODE: ("bode", (bode, "plant")),
        figures.ERROR_ALL: ("error_all", (T, variants, SCAN, "e")),
    }


def test_a_figure_made_ahead_is_drawn_to_the_same_pixels() -> None:
    """What the drawing worker makes while it waits changes no pixel of any figure."""
    started = _started_ahead()
    assert set(started) == set(figure_panels.AHEAD)
    for panels, (name, args) in started.items():
        made = figure_panels.make_ahead(panels)
        drawn = figures.DRAWINGS[name](*args)
        assert drawn is made, name
        fresh = figures.DRAWINGS[name](*args)
        assert fresh is not made, name
        assert np.array_equal(_pixels(drawn), _pixels(fresh)), name


def test_a_figure_made_ahead_stops_between_steps_when_a_drawing_waits() -> None:
    """Making a figure ahead looks at whether a drawing waits between steps of a few ticks and
    stops there; the figure kept with the ticks made so far draws the same pixels."""
    name, args = _started_ahead()[figures.BODE]
    fresh = _pixels(figures.DRAWINGS[name](*args))
    steps = len(list(figure_panels._tick_steps(figure_panels._panels(figures.BODE)[1], 50)))
    assert steps == 2 * (1 + 1 + 5)  # per axis: 12 major x, 12 major y, minor 12, 24, 36, 48, 50
    for allowed in (0, 1, 9, steps):
        looks = iter([False] * allowed + [True])
        made = figure_panels.make_ahead(figures.BODE, looks.__next__)
        assert next(looks, None) is (True if allowed == steps else None), allowed  # looked
        minor = [len(ax.xaxis.minorTicks) == 50 for ax in made.axes]
        assert minor == [allowed >= steps // 2, allowed == steps], allowed
        drawn = figures.DRAWINGS[name](*args)
        assert drawn is made, allowed
        assert np.array_equal(_pixels(drawn), fresh), allowed


def test_a_figure_made_ahead_under_other_rc_params_is_not_used() -> None:
    """Ticks take their style from the rcParams when they are made: a figure made before
    the rcParams changed is never drawn."""
    _, args = _started_ahead()[figure_panels.TRACKING]
    made = figure_panels.make_ahead(figure_panels.TRACKING)
    with mpl.rc_context({"ytick.labelsize": 14}):
        assert figures.tracking_error(*args) is not made
    assert figures.tracking_error(*args) is not made  # and it was dropped


def test_the_drawer_makes_ahead_only_the_figures_not_made_yet(monkeypatch) -> None:
    """A drawer forked from a process that made the figures ahead (the warm server) makes
    none again; one taken by a drawing is made again."""
    from ltvff import drawing

    monkeypatch.setattr(figure_panels, "_MADE", {})
    for panels in figure_panels.AHEAD:
        figure_panels.make_ahead(panels)
    assert figure_panels.missing_ahead() == []
    made: list[figure_panels.Panels] = []
    monkeypatch.setattr(figure_panels, "make_ahead", lambda panels, asked: made.append(panels))

    class Silent:
        def poll(self) -> bool:
            return False

    drawing._prepare_until_asked(Silent(), True)  # type: ignore[arg-type]
    assert made == []
    figure_panels.new_figure(figure_panels.BODE)  # taken by a drawing
    drawing._prepare_until_asked(Silent(), True)  # type: ignore[arg-type]
    assert made == [figure_panels.BODE]


def test_warming_up_is_done_once_in_a_process_and_its_forks(monkeypatch) -> None:
    drawn: list[object] = []
    figures.warm_up()
    assert figures.warmed_up()
    monkeypatch.setattr(figures, "write_png", lambda figure, target: drawn.append(figure))
    figures.warm_up()
    assert drawn == []
    for warm in figures.WARM_UPS:
        warm.cache_clear()
    assert not figures.warmed_up()
    figures.warm_up()
    assert len(drawn) == len(figures.WARM_UPS) == 2
    assert figures.warmed_up()


def test_warming_up_stops_between_its_steps_when_a_drawing_waits(monkeypatch) -> None:
    drawn: list[object] = []
    monkeypatch.setattr(figures, "write_png", lambda figure, target: drawn.append(figure))
    for warm in figures.WARM_UPS:
        warm.cache_clear()
    looks = iter([False, True])
    figures.warm_up(looks.__next__)
    assert len(drawn) == 1 and next(looks, None) is None  # one step, then it stopped
    figures.warm_up(lambda: True)
    assert len(drawn) == 1 and not figures.warmed_up()
    figures.warm_up()
    assert len(drawn) == 2 and figures.warmed_up()
    for warm in figures.WARM_UPS:
        warm.cache_clear()  # this process warm again, for the tests after


def test_the_drawer_makes_the_figures_ahead_before_it_warms_up(monkeypatch) -> None:
    """The figures drawings start from are made first, error.png's first (steps of ~10 ms that
    a new design's drawing interrupts at once), then the warm-up; a drawing that arrives stops
    the worker's preparation."""
    monkeypatch.setattr(figure_panels, "_MADE", {})
    done: list[object] = []
    monkeypatch.setattr(figure_panels, "make_ahead", lambda panels, asked: done.append(panels))
    monkeypatch.setattr(figures, "warm_up", lambda asked: done.append("warm-up"))

    class Silent:
        def poll(self) -> bool:
            return False

    drawing._prepare_until_asked(Silent(), True)  # type: ignore[arg-type]
    assert done == [*figure_panels.AHEAD, "warm-up"]
    assert figure_panels.AHEAD[0] == figure_panels.TRACKING  # error.png's
    done.clear()
    drawing._prepare_until_asked(Silent(), False)  # type: ignore[arg-type]
    assert done == ["warm-up"]

    class Asked:
        def poll(self) -> bool:
            return True

    done.clear()
    monkeypatch.setattr(figures, "warm_up", lambda asked: done.append(asked()))
    drawing._prepare_until_asked(Asked(), True)  # type: ignore[arg-type]
    assert done == []  # no figure made, no warm-up
    drawing._prepare_until_asked(Asked(), False)  # type: ignore[arg-type]
    assert done == [True]  # the warm-up told to stop


def _sweep_line() -> Figure | None:
    """A sweep's figure of one grid axis (ltvff.sweep draws it with ltvff.figures.draw)."""
    plan = SweepPlan(grid=(GridAxis("blocks.ff.omega_s", (1800.0, 2600.0)),))
    rows = [
        {"status": "ok", "blocks.ff.omega_s": w, "scan_max_abs_e": e}
        for w, e in ((1800.0, 1e-9), (2600.0, 2e-9))
    ]
    return sweep_figure(SweepResult(plan, rows, Path(".")), {})


def test_write_png_draws_what_savefig_draws() -> None:
    """The layout run once before savefig gives savefig's own constrained layout, pixel for
    pixel (the figure's size in pixels included), colour bars and twin axes too."""
    signals = {"a.y": np.sin(40 * T), "wide.y": np.outer(T, np.arange(30.0))}
    kinds = [partial(figures.DRAWINGS[name], *args) for name, args in _started_ahead().values()]
    kinds += [
        partial(figures.logged_signals, Results(T, signals), "Logged signals of demo"),
        partial(figures.learning_curve, np.arange(1, 6), {"e": 0.1 ** np.arange(5)}, "ILC"),
        _sweep_line,
    ]
    for kind in kinds:
        saved = _pixels(kind(), lambda f, t: f.savefig(t, dpi=figure_panels.DPI))
        assert np.array_equal(_pixels(kind()), saved), kind


def test_error_all_shows_variants_1e5_apart_on_log_axes() -> None:
    errors = {"none": _error(24e-6, 2e-6), "best": _error(0.4e-9, 0.3e-10)}
    figure = figures.error_all(T, errors, SCAN, "err.y")
    whole, zoom = figure.axes[:2]
    assert whole.get_title() == "Tracking error of every variant"
    assert whole.get_yscale() == zoom.get_yscale() == "log"
    assert "[nm]" in whole.get_ylabel() and "|err.y|" in whole.get_ylabel()
    low, high = whole.get_ylim()
    assert low < 0.4 and high > 24e3  # the best variant's peak [nm] and the worst's are in view
    assert zoom.get_xlim() == SCAN
    low, high = zoom.get_ylim()
    assert low < 0.3e-1 * 1.0 and high >= 2e3 * 2  # both variants' scan values [nm]
    assert [line.get_label() for line in whole.get_lines()] == ["none", "best"]


def test_the_zoom_panel_zooms_the_value_onto_the_scan_data() -> None:
    error = _error(24e-6, 1e-9)  # 24 um outside the scan, 0.5 to 2 nm inside
    figure = figures.tracking_error(T, {"run": error}, SCAN, "Tracking error err.y of run")
    zoom = figure.axes[1]
    inside = error[INSIDE] * 1e6  # in um, the unit of the 24 um peak
    low, high = zoom.get_ylim()
    span = inside.max() - inside.min()
    assert low < inside.min() and high > inside.max()  # every scan value shown
    assert (high - low) <= 1.5 * span  # and little more: the margin, not the whole move
    assert zoom.get_xlim() == SCAN and "[µm]" in zoom.get_ylabel()


def test_units_follow_the_size_of_the_error() -> None:
    """A 2 m error reads in m, never as 2e9 nm; 0.3 nm in nm, 24 um in um."""
    figure = figures.tracking_error(T, {"user": _error(2.0, 0.2)}, SCAN, "Tracking error e")
    assert figure.axes[0].get_ylabel() == "error e [m]"
    assert max(abs(v) for v in figure.axes[0].get_ylim()) < 10
    assert figures.si_scale(0.3e-9, "m") == (1e9, "nm")
    assert figures.si_scale(24e-6, "m") == pytest.approx((1e6, "µm"))
    assert figures.si_scale(0.02, "m") == (1e3, "mm")


def test_bode_says_input_output_and_marks_nyquist() -> None:
    Ts = 1e-4
    figure = figures.plant_bode(ModalBeam(n_modes=3), (0.0, 0.2), Ts, "plant")
    magnitude, phase = figure.axes
    title = magnitude.get_title()
    assert "force u [N]" in title and "POI position y(r_p) [m]" in title
    for ax in (magnitude, phase):
        marks = [line.get_xdata()[0] for line in ax.get_lines() if len(line.get_xdata()) == 2]
        assert 1 / (2 * Ts) in marks  # a vertical line at the Nyquist frequency
        assert ax.get_xlim()[1] > 1 / (2 * Ts)
    assert any("Nyquist" in text.get_text() for text in magnitude.texts)


def test_sweep_axes_carry_the_units_of_the_keys_and_nm() -> None:
    spec = load_scenario()
    keys = [
        "blocks.ff.omega_s",
        "blocks.ff.zeta_s",
        "blocks.plant.E",
        "blocks.fb.crossover_hz",
        "blocks.ff.advance",
        "sim.Ts",
    ]
    units = axis_units([v.spec for v in variants(spec).values()], keys)
    assert units == {
        "blocks.ff.omega_s": "rad/s",
        "blocks.plant.E": "Pa",
        "blocks.fb.crossover_hz": "Hz",
        "blocks.ff.advance": "s",
        "sim.Ts": "s",
    }  # zeta_s is a ratio: no unit, and no wrong one
    plan = SweepPlan(grid=(GridAxis("blocks.ff.omega_s", (1800.0, 2600.0)),))
    rows = [
        {"status": "ok", "blocks.ff.omega_s": w, "scan_max_abs_e": e}
        for w, e in ((1800.0, 1e-9), (2600.0, 2e-9))
    ]
    figure = sweep_figure(SweepResult(plan, rows, Path(".")), units)
    assert figure is not None
    assert figure.axes[0].get_xlabel() == "blocks.ff.omega_s [rad/s]"
    assert figure.axes[0].get_ylabel() == "scan_max_abs_e [nm]"


def test_paper_names_only_with_plant_setpoint_and_feedforward() -> None:
    base = StudySettings("err.y", "ff.u", "setpoint", None, 0.01, "plant", 1.0)
    assert paper_study(base)
    for missing in ("feedforward", "setpoint", "plant"):
        settings = StudySettings(**{**base.__dict__, missing: None})
        assert not paper_study(settings), missing


def test_logged_signals_draws_a_panel_per_signal() -> None:
    t = np.arange(5) * 0.1
    signals = {"a.y": t.copy(), "b.y": np.ones((5, 2)), "wide.y": np.zeros((5, 30))}
    figure = figures.logged_signals(Results(t, signals), "Logged signals of demo")
    panels = [ax for ax in figure.axes if ax.get_ylabel() and "colorbar" not in ax.get_label()]
    assert [ax.get_ylabel() for ax in panels[:2]] == ["a.y", "b.y"]
    assert len(panels[1].get_lines()) == 2 and panels[2].images  # wide: an image of its columns
    assert panels[0].get_title() == "Logged signals of demo"
    assert panels[2].get_xlabel() == "time [s]"


@pytest.fixture
def saved(monkeypatch: pytest.MonkeyPatch) -> dict[str, Figure]:
    """The figures a job draws, by file name (still written; drawn in this process, each one:
    none copied from the figures kept by an earlier run of the tests)."""
    found: dict[str, Figure] = {}
    figure_of = figures.figure_of
    monkeypatch.setattr(drawing, "PROCESSES", 0)
    monkeypatch.setenv("LTVFF_FIGURE_CACHE", "0")

    def keep(task: FigureTask) -> Figure:
        found[task.path.name] = figure_of(task)
        return found[task.path.name]

    monkeypatch.setattr(figures, "figure_of", keep)
    return found


def test_run_without_a_study_writes_signals_png(tmp_path, saved) -> None:
    args = ["run", "stage_demo", "--set", "sim.t_end=0.05", "--no-rerun", "--out", str(tmp_path)]
    assert main(args) == EXIT_OK
    assert (tmp_path / "signals.png").stat().st_size > 0
    assert list(saved) == ["signals.png"]
    assert saved["signals.png"].axes[-1].get_xlabel() == "time [s]"


def test_a_user_study_gets_figures_titled_for_it_in_its_units(tmp_path, saved) -> None:
    """A sine stage with a [study] (no beam, no setpoint): error.png alone, titled for its
    error, in m for an error of about 1 m."""
    spec = tmp_path / "stage.toml"
    text = packaged_scenario("stage_demo.toml").read_text().replace("t_end = 1.0", "t_end = 0.3")
    text = text.replace("amplitude = 1e-3", "amplitude = 25.0")  # error peak about 1 m
    spec.write_text(text + '\n[study]\nerror = "err.y"\nscan_interval = [0.1, 0.2]\n')
    assert main(["run", str(spec), "--no-rerun", "--out", str(tmp_path / "out")]) == EXIT_OK
    assert list(saved) == ["error.png"]
    whole = saved["error.png"].axes[0]
    assert whole.get_title() == "Tracking error err.y of stage_demo"
    assert whole.get_ylabel() == "error err.y [m]"
