"""`ltvff learn`: its files, trial 0 against `ltvff run`, the learning law's monotone
convergence on a plant equal to its model, the replaying spec, bad input and a stopped trial."""

from __future__ import annotations

import contextlib
import io
import itertools
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from blocks import Results, SimulationError
from ltvff.cli import EXIT_BAD_INPUT, EXIT_NUMERICAL, EXIT_OK, main
from ltvff.learning import Learner
from tests.test_cli import SHORT

PAPER = [arg for arg in SHORT if arg != "--no-rerun"]  # the paper's move shortened: 1500 samples
METRICS = ("scan_max_abs_e", "scan_rms_e", "scan_max_abs_ma", "scan_max_msd", "max_abs_e")
DOCUMENT = ("scenario", "trials", "settings", "samples", "Ts", "scan_interval", "stopped")


def _main(args: list[str]) -> tuple[int, str]:
    """Exit code and stdout of `ltvff ARGS` (module fixtures have no capsys)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(args)
    return code, out.getvalue()


@pytest.fixture(scope="module")
def learned(tmp_path_factory) -> tuple[Path, str]:
    """Three learning trials on the paper's loop, whose plant is the learning model."""
    out = tmp_path_factory.mktemp("learn")
    code, printed = _main(["learn", *PAPER, "--trials", "3", "--out", str(out)])
    assert code == EXIT_OK
    return out, printed


@pytest.fixture(scope="module")
def unfiltered(tmp_path_factory) -> Path:
    """Three trials of the plain norm-optimal law (no robustness filter), a larger input weight
    so that the error falls over several trials, not to rounding in one."""
    out = tmp_path_factory.mktemp("unfiltered")
    law = ["--set", "learning.robustness_hz=0", "--set", "learning.step_weight=1e-16"]
    code, _ = _main(["learn", *SHORT, *law, "--trials", "3", "--out", str(out)])
    assert code == EXIT_OK
    return out


def _document(folder: Path) -> dict:
    return json.loads((folder / "learning.json").read_text())


def test_learning_json_has_every_trial_and_the_run(learned):
    out, printed = learned
    document = _document(out)
    assert tuple(document) == DOCUMENT
    assert [trial["trial"] for trial in document["trials"]] == [0, 1, 2, 3]
    assert all(tuple(trial) == ("trial", *METRICS) for trial in document["trials"])
    assert (document["samples"], document["Ts"], document["stopped"]) == (1500, 1e-4, None)
    assert document["settings"]["trials"] == 3 and document["settings"]["robustness_hz"] == 500.0
    lines = [line for line in printed.splitlines() if line.startswith("trial ")]
    last = document["trials"][-1]["scan_max_abs_e"]
    assert len(lines) == 4 and lines[-1].startswith(f"trial 3: scan max |e| = {last * 1e9:.4g} nm")
    for name in ("spec.toml", "learned.npz", "learned.toml", "learning.png", "learning.rrd"):
        assert (out / name).stat().st_size > 0


def test_trial_0_is_the_run_of_the_spec(learned, tmp_path):
    assert main(["run", *SHORT, "--out", str(tmp_path)]) == EXIT_OK
    run = json.loads((tmp_path / "metrics.json").read_text())["metrics"]
    trial = _document(learned[0])["trials"][0]
    assert {key: trial[key] for key in METRICS} == run


def test_the_filtered_law_settles_at_once_on_the_model_plant(learned):
    """On a plant equal to its model the first step removes what the filter lets it, and the
    filtered law then stays where it is (it never rises: the learned part is filtered again each
    trial, and nothing is left to learn below the cutoff). "Stays" to the rounding of the
    lifted solve each trial goes through: ~1e-8 of the error (a law that drifts rises by tens
    of percent within a few trials)."""
    scan_max = np.array([trial["scan_max_abs_e"] for trial in _document(learned[0])["trials"]])
    assert scan_max[1] < 0.2 * scan_max[0]
    assert np.all(np.diff(scan_max[1:]) <= 1e-6 * scan_max[1])


def test_the_plain_law_contracts_the_error_on_the_model_plant(unfiltered):
    """e_{j+1} = r (J J^T + r I)^-1 e_j, a symmetric map with eigenvalues in (0, 1]: the error
    norm falls, and <e_j, e_{j+1}> >= |e_{j+1}|^2."""
    errors = np.load(unfiltered / "learned.npz")["errors"]
    assert errors.shape == (4, 1500)
    for before, after in itertools.pairwise(errors):
        assert np.linalg.norm(after) < np.linalg.norm(before)
        assert before @ after >= (after @ after) * (1 - 1e-9)
    scan_max = [trial["scan_max_abs_e"] for trial in _document(unfiltered)["trials"]]
    assert np.all(np.diff(scan_max) < 0)


def test_learned_toml_replays_the_last_trial_exactly(learned, tmp_path):
    out = learned[0]
    assert main(["run", str(out / "learned.toml"), "--no-rerun", "--out", str(tmp_path)]) == 0
    replay, saved = Results.load(tmp_path / "results.npz"), np.load(out / "learned.npz")
    np.testing.assert_array_equal(replay["err.y"], saved["errors"][-1])
    np.testing.assert_array_equal(replay["ff.y"], saved["force"])
    np.testing.assert_array_equal(saved["forces"][-1], saved["force"])


def _series(path: Path, timeline: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each entity's (times, values) on `timeline` in an .rrd."""
    found = {}
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        if timeline in batch.schema.names and "Scalars:scalars" in batch.schema.names:
            times = batch.column(timeline).cast(pa.int64()).to_numpy()
            values = np.concatenate(batch.column("Scalars:scalars").to_pylist())
            found[chunk.entity_path] = (times, values)
    return found


def test_recording_has_each_trial_and_the_metrics_per_trial(learned):
    out = learned[0]
    saved, document = np.load(out / "learned.npz"), _document(out)
    on_time = _series(out / "learning.rrd", "sim_time")
    for trial in range(4):
        times, error = on_time[f"/trials/{trial:02d}/error"]
        np.testing.assert_array_equal(times, np.rint(saved["t"] * 1e9))
        np.testing.assert_array_equal(error, saved["errors"][trial])
        np.testing.assert_array_equal(
            on_time[f"/trials/{trial:02d}/force"][1], saved["forces"][trial]
        )
    trials, scan_max = _series(out / "learning.rrd", "trial")["/metrics/scan_max_e"]
    np.testing.assert_array_equal(trials, [0, 1, 2, 3])
    expected = [trial["scan_max_abs_e"] * 1e9 for trial in document["trials"]]
    np.testing.assert_allclose(scan_max, expected, rtol=1e-15)


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["--set", "learning.nope=1"], "learning.nope: unknown key 'nope'"),
        (["--set", "learning.model={E = -1.0}"], "learning.model.E: must be > 0"),
        (["stage_demo"], "study: learning needs a [study]"),
    ],
)
def test_bad_input_exits_2_naming_the_key(args, named, tmp_path, capsys):
    assert main(["learn", *args, "--out", str(tmp_path)]) == EXIT_BAD_INPUT
    error = capsys.readouterr().err.strip().splitlines()
    assert named in error[-1] and "Traceback" not in error[-1]
    assert not any(tmp_path.iterdir())  # refused before the folder is written


def test_a_trial_that_stops_keeps_the_trials_before(tmp_path, monkeypatch, capsys):
    trial = Learner.trial

    def stopping(self, number, force):
        if number == 2:
            raise SimulationError("non-finite value in err.y at sample 9")
        return trial(self, number, force)

    monkeypatch.setattr(Learner, "trial", stopping)
    assert main(["learn", *SHORT, "--out", str(tmp_path)]) == EXIT_NUMERICAL
    document = _document(tmp_path)
    assert len(document["trials"]) == 2
    assert document["stopped"] == "trial 2: non-finite value in err.y at sample 9"
    assert np.load(tmp_path / "learned.npz")["forces"].shape == (2, 1500)
    assert (tmp_path / "learning.png").exists() and "run stopped" in capsys.readouterr().err


def test_check_says_what_learning_will_do_and_refuses_a_bad_key(capsys):
    mismatch = str(Path(__file__).resolve().parents[1] / "benchmarks/scenarios/paper_mismatch.toml")
    assert main(["check", mismatch]) == EXIT_OK
    assert "learning: 20 trials replacing ff, robustness filter 500 Hz" in capsys.readouterr().out
    assert main(["check", mismatch, "--set", "learning.robustness_hz=-1"]) == EXIT_BAD_INPUT
    assert "learning.robustness_hz: must be >= 0" in capsys.readouterr().err
