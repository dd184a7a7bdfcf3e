"""Sizes are refused before anything is allocated, naming the key, the need and what is there."""

from __future__ import annotations

import pytest

from blocks import BuildError, Diagram, memory
from blocks.memory import (
    LIMIT_ENV,
    UNCHECKED_BYTES,
    SizeError,
    format_bytes,
    memory_limit,
    parse_size,
    require,
)
from ltvff.cli import EXIT_BAD_INPUT, main
from ltvff.study import packaged_scenario

PAPER = str(packaged_scenario())


def _refused(capsys: pytest.CaptureFixture[str], args: list[str]) -> str:
    assert main(args) == EXIT_BAD_INPUT
    error = capsys.readouterr().err
    assert "Traceback" not in error and error.count("\n") == 1, error
    return error


@pytest.mark.parametrize(
    ("text", "size"),
    [("1024", 1024), ("1e9", 10**9), ("8G", 8 * 2**30), ("512MiB", 512 * 2**20), ("1.5k", 1536)],
)
def test_sizes_read_with_binary_units(text: str, size: int) -> None:
    assert parse_size(text) == size


def test_a_bad_limit_names_the_variable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(LIMIT_ENV, "lots")
    with pytest.raises(BuildError, match=LIMIT_ENV):
        memory_limit()


def test_the_limit_is_the_variable_or_what_the_machine_has(monkeypatch) -> None:
    monkeypatch.delenv(LIMIT_ENV, raising=False)
    assert 2**20 < memory_limit() < 2**63 - 1
    monkeypatch.setenv(LIMIT_ENV, "3M")
    assert memory_limit() == 3 * 2**20
    require(3 * 2**20, "k", "exactly the limit")
    with pytest.raises(SizeError, match=r"^k: a thing would need 3\.5 MiB, and 3 MiB is avail"):
        require(3.5 * 2**20, "k", "a thing")
    assert format_bytes(7.1 * 2**50) == "7.1 PiB"


def test_a_bad_limit_in_the_environment_is_named_by_itself_at_the_cli(capsys, monkeypatch):
    """The variable is read at the first size checked, inside some block's check: the error
    names the variable, not that block."""
    monkeypatch.setenv(LIMIT_ENV, "lots")
    error = _refused(capsys, ["check", PAPER])
    assert error.startswith(f"ltvff: error: {LIMIT_ENV}: must be a size like 64G"), error


def test_a_small_size_is_checked_against_the_variable_only(monkeypatch) -> None:
    """Up to UNCHECKED_BYTES the available memory is not read, beyond it it is; the variable
    limits every size."""
    monkeypatch.delenv(LIMIT_ENV, raising=False)
    monkeypatch.setattr(memory, "available_bytes", lambda: UNCHECKED_BYTES // 2)
    require(UNCHECKED_BYTES, "k", "a small thing")
    with pytest.raises(SizeError, match=r"^k: a larger thing would need 1 MiB"):
        require(UNCHECKED_BYTES + 1, "k", "a larger thing")
    monkeypatch.setenv(LIMIT_ENV, "1K")
    with pytest.raises(SizeError, match=r"^k: a small thing would need 2 KiB, and 1 KiB"):
        require(2048, "k", "a small thing")


def test_a_run_beyond_memory_is_refused_naming_t_end(capsys) -> None:
    """1e16 samples: the feedforward's check grid would take 568 PiB; nothing is allocated."""
    error = _refused(capsys, ["check", PAPER, "--set", "sim.t_end=1e12"])
    assert "sim.t_end:" in error and "PiB" in error and "LTVFF_MEMORY_LIMIT" in error


def test_a_tiny_sample_time_is_refused_naming_t_end_and_the_count(capsys) -> None:
    error = _refused(capsys, ["check", PAPER, "--set", "sim.Ts=1e-300"])
    assert "sim.t_end:" in error and "3.4e+299 samples at 1e-300 s" in error


def test_a_log_beyond_memory_is_refused_at_build_and_at_run(monkeypatch) -> None:
    diagram = Diagram()
    diagram.add("r", "ramp")
    monkeypatch.setenv(LIMIT_ENV, "1M")
    with pytest.raises(SizeError, match=r"^sim\.t_end: logging 1 values at each of 2e\+05"):
        diagram.build(1e-3, t_end=200.0, mode="python")
    system = diagram.build(1e-3, mode="python")
    with pytest.raises(SizeError, match=r"^samples: logging 1 values"):
        system.run(samples=200_000)
    assert system.run(samples=100_000).samples == 100_000  # 0.8 MB: within the limit


def test_states_beyond_memory_are_refused_naming_the_block(monkeypatch) -> None:
    diagram = Diagram()
    diagram.add("r", "ramp")
    diagram.add("line", "delay", samples=10**6)
    diagram.connect("r.y", "line.u")
    monkeypatch.setenv(LIMIT_ENV, "16M")  # three copies of 1e6 states are 24 MB
    with pytest.raises(SizeError, match=r"^line: the signals and states of 2 blocks would need"):
        diagram.build(1e-3, mode="python")


def test_modes_beyond_memory_are_refused_naming_n_modes(capsys, monkeypatch) -> None:
    """The PID's stability check of the loop holds dense (2 n_modes + 5)^2 matrices."""
    monkeypatch.setenv(LIMIT_ENV, "64M")
    error = _refused(capsys, ["check", PAPER, "--set", "blocks.plant.n_modes=500"])
    assert "blocks.plant.n_modes: fb: checking the sampled loop around plant (1006 states)" in error


def test_modes_beyond_precision_are_refused_by_their_bound(capsys) -> None:
    error = _refused(capsys, ["check", PAPER, "--set", "blocks.plant.n_modes=10000"])
    assert "blocks.plant.n_modes:" in error and "1000" in error


def test_fd_intervals_beyond_memory_are_refused(capsys, monkeypatch) -> None:
    monkeypatch.setenv(LIMIT_ENV, "1G")
    plant = 'blocks.plant={type="fd_beam", n_intervals=20000}'
    error = _refused(capsys, ["check", PAPER, "--set", plant])
    assert "blocks.plant.n_intervals: the exact integrator's 20001 x 20001 mode matrices" in error


def test_a_billion_point_grid_is_refused_before_it_is_made(capsys, tmp_path) -> None:
    grid = "blocks.ff.omega_s=1000:2000:1000000000"
    error = _refused(capsys, ["sweep", "--grid", grid, "--out", str(tmp_path)])
    assert "--grid blocks.ff.omega_s: 1000000000 grid values is beyond" in error
