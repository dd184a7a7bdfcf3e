"""`ltvff bode`: the written responses against scipy's exact ZOH, the paper loop's margins
against controllers.margins on the analytic sampled loop, and bad names refused in one line."""

from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pytest
import scipy.signal

from controllers.margins import discrete_plants, frequency_grid, margins_at
from controllers.pid import loop_shaped_pid, tustin
from controllers.poi import poi_position
from ltvff.cli import EXIT_BAD_INPUT, EXIT_OK, main
from plants.parameters import BeamParameters

TS = 1e-3
NUM, DEN = [400.0], [1.0, 4.0, 400.0]  # omega_n = 20 rad/s, zeta = 0.1, unit static gain
OSCILLATOR = f"""connect = ["src.y -> osc.u"]
[sim]
name = "oscillator"
Ts = {TS}
t_end = 0.1
[blocks.src]
type = "sine"
frequency_hz = 5.0
[blocks.osc]
type = "lti"
num = {NUM}
den = {DEN}
"""
PAPER_TS = 1e-4


@pytest.fixture(scope="module")
def oscillator(tmp_path_factory):
    """The spec file of a sine driving a damped oscillator."""
    path = tmp_path_factory.mktemp("spec") / "oscillator.toml"
    path.write_text(OSCILLATOR)
    return path


def _bode(args: list[str], out) -> tuple[dict, list[str]]:
    """Run `ltvff bode` into `out`; its bode.json and printed lines."""
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert main(["bode", *args, "--out", str(out)]) == EXIT_OK
    assert (out / "bode.png").stat().st_size > 0
    return json.loads((out / "bode.json").read_text()), printed.getvalue().splitlines()


@pytest.fixture(scope="module")
def paper_loop(tmp_path_factory):
    """`ltvff bode --loop fb.u` of the paper scenario at its default times."""
    return _bode(["--loop", "fb.u"], tmp_path_factory.mktemp("paper"))


def test_the_response_is_the_exact_zoh_of_the_lti_block(oscillator, tmp_path):
    """Against scipy's ZOH of the oscillator in state-space form, C (zI - A)^-1 B + D (its
    transfer-function form loses 3e-10 relative at Nyquist, where |G| is 7e-8; measured here:
    1e-15)."""
    document, printed = _bode([str(oscillator), "--input", "osc.u", "--output", "osc.y"], tmp_path)
    assert document["dt"] == TS and document["exact"] is True
    assert [m["t"] for m in document["models"]] == pytest.approx([0.0, 0.05, 0.099])
    assert len(printed) == 4 and "2 states, exact" in printed[0]
    continuous = scipy.signal.tf2ss(NUM, DEN)
    A, B, C, D, _ = scipy.signal.cont2discrete(continuous, TS, method="zoh")
    for model in document["models"]:
        f = np.array(model["frequency_hz"])
        assert f[0] == pytest.approx(1.0) and f[-1] == pytest.approx(0.5 / TS)
        z = np.exp(2j * np.pi * f * TS)
        expected = np.array([(C @ np.linalg.solve(zk * np.eye(2) - A, B) + D)[0, 0] for zk in z])
        magnitude = np.array(model["magnitude"])[0, 0]
        phase = np.radians(model["phase_deg"][0][0])
        np.testing.assert_allclose(magnitude, np.abs(expected), rtol=1e-9)
        np.testing.assert_allclose(magnitude * np.exp(1j * phase), expected, rtol=1e-9)


def test_the_paper_loop_has_the_margins_of_the_analytic_sampled_loop(paper_loop):
    """The engine's loop gain at fb.u against controllers.margins on C(z) P(z, r_p(t)) built
    from the paper's values: both refine each crossing with brentq (1e-10 rad/s) on loops
    equal to rounding, so they agree to ~1e-10 (measured); 1e-8 relative, 1e-6 deg and dB
    still tell the loop at r_p(0.15) from that at r_p(0.34), 1e-4 apart."""
    document, printed = paper_loop
    params = BeamParameters()
    controller = tustin(loop_shaped_pid(params.mass), PAPER_TS)
    assert document["loop"] == "fb.u" and len(document["margins"]) == len(printed) - 1 == 3
    for found, line in zip(document["margins"], printed, strict=False):
        r_p = float(poi_position(found["t"]))
        plant = discrete_plants(params, 5, [r_p], PAPER_TS)[0]
        expected = margins_at(plant, controller, PAPER_TS, r_p, frequency_grid(PAPER_TS))
        assert found["crossover_hz"] == pytest.approx(100.0, rel=0.1)
        assert found["stable"] and found["phase_margin_deg"] > 0.0
        assert found["crossover_hz"] == pytest.approx(expected.crossover_hz, rel=1e-8)
        assert found["phase_margin_deg"] == pytest.approx(expected.phase_margin_deg, abs=1e-6)
        assert found["gain_margin_hz"] == pytest.approx(expected.gain_margin_hz, rel=1e-8)
        gain_margin_db = 20.0 * math.log10(expected.gain_margin)
        assert found["gain_margin_db"] == pytest.approx(gain_margin_db, abs=1e-6)
        assert found["spectral_radius"] == pytest.approx(expected.spectral_radius, abs=1e-12)
        assert f"phase margin {found['phase_margin_deg']:.3g} deg" in line


def test_the_loop_gain_is_one_over_the_sensitivity_minus_one(paper_loop):
    """The written L against 1/S - 1 of the written model S = (A, B, C, D) of fb.u to fb.u, to
    the precision 1/S - 1 keeps: relative to |1/S| (it cancels where |L| << 1)."""
    document, _ = paper_loop
    for model in document["models"]:
        A, B, C, D = (np.array(model[name]) for name in "ABCD")
        z = np.exp(2j * np.pi * np.array(model["frequency_hz"]) * PAPER_TS)
        S = np.array([(C @ np.linalg.solve(zk * np.eye(len(A)) - A, B) + D)[0, 0] for zk in z])
        loop = model["loop_gain"]
        written = np.array(loop["magnitude"][0][0]) * np.exp(
            1j * np.radians(loop["phase_deg"][0][0])
        )
        error = np.abs(written - (1.0 / S - 1.0)) / np.abs(1.0 / S)
        assert error.max() < 1e-9


@pytest.mark.parametrize(
    ("names", "flag", "listed"),
    [
        (["--input", "nope.u", "--output", "osc.y"], "--input", "input ports: osc.u"),
        (["--input", "osc.u", "--output", "osc.x"], "--output", "signals: src.y, osc.y"),
        (["--loop", "nope.y"], "--loop", "signals: src.y, osc.y"),
    ],
)
def test_a_bad_name_exits_2_naming_it_and_the_valid_ones(
    oscillator, names, flag, listed, tmp_path, capsys
):
    assert main(["bode", str(oscillator), *names, "--out", str(tmp_path)]) == EXIT_BAD_INPUT
    error = capsys.readouterr().err.strip()
    bad = names[names.index(flag) + 1]
    assert error.startswith(f"ltvff: error: {flag}: no ") and repr(bad) in error
    assert listed in error and "Traceback" not in error and len(error.splitlines()) == 1
