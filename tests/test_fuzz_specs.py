"""Whatever a spec holds, `ltvff check` and a short `ltvff run` end in success, exit 2 (bad
input) or exit 3 (a numerical stop), with one line on stderr: never a traceback or a hang.

Hypothesis mutates the shipped scenario, with a [sweep] added: it deletes keys, sets them to
values of every type, sign and size, adds unknown keys, in every section ([sim], [study],
[blocks.*], [variants.*], [sweep], connect). Runs are short and uncompiled (no numba compile per
example); each example has a time limit, so a hang fails it.
"""

from __future__ import annotations

import copy
import os
import signal
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from matplotlib.figure import Figure

from ltvff import figures
from ltvff.cli import EXIT_BAD_INPUT, EXIT_NUMERICAL, EXIT_OK, main
from ltvff.study import packaged_scenario

SECONDS_PER_EXAMPLE = 60
BASE: dict[str, Any] = tomllib.loads(packaged_scenario().read_text())
BASE["sim"]["t_end"] = 0.02  # 200 samples: runs stay short, uncompiled
BASE["study"] |= {"scan_interval": [0.005, 0.015], "T_w": 0.002}
BASE["sweep"] = {
    "grid": {"blocks.ff.zeta_s": [0.1, 0.2]},
    "variants": ["snap_lti", "resonant_ltv"],
    "metric": "scan_max_abs_e",
}
MAX_RUN_SAMPLES = 2000  # longer fuzzed runs are only checked

ODD_NUMBERS = [0, -1, 1, 2**31, 2**63, 2**64, 10**30, -(10**30), 10**400, 1e300, -1e300, 1e-300]
ODD_TEXT = [
    "", "nope", "x:y", ".x:y", "os:system", "numpy:sin", "math:sin", "err.y", "plant", "+-",
    "ff_none", "ff_acceleration", "modal_beam", "printed", "plant.y -> err.u2", "../../x", "/abs",
]  # fmt: skip
scalars = st.one_of(
    st.integers(-3, 12),
    st.sampled_from(ODD_NUMBERS),
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from(ODD_TEXT),
    st.text(max_size=6),
    st.booleans(),
)
values = st.recursive(
    scalars,
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=3)
    ),
    max_leaves=6,
)


def _paths(table: dict[str, Any], prefix: tuple[str, ...] = ()) -> Iterator[tuple[str, ...]]:
    for key, value in table.items():
        yield (*prefix, key)
        if isinstance(value, dict):
            yield from _paths(value, (*prefix, key))


def _tables(table: dict[str, Any], prefix: tuple[str, ...] = ()) -> Iterator[tuple[str, ...]]:
    yield prefix
    for key, value in table.items():
        if isinstance(value, dict):
            yield from _tables(value, (*prefix, key))


def _node(data: dict[str, Any], path: tuple[str, ...]) -> dict[str, Any]:
    for part in path:
        data = data[part]
    return data


@st.composite
def mutated_specs(draw: st.DrawFn) -> dict[str, Any]:
    """The base scenario with one to four mutations: delete, set, or add an unknown key."""
    data = copy.deepcopy(BASE)
    for _ in range(draw(st.integers(1, 4))):
        action = draw(st.sampled_from(["delete", "set", "set", "add"]))
        if action == "add":
            table = draw(st.sampled_from(list(_tables(data))))
            key = draw(st.sampled_from(["x", "nope", "type", "rate", "T_w", "grid"]) | st.text())
            _node(data, table)[key] = draw(values)
            continue
        paths = list(_paths(data))
        if not paths:
            break
        *parent, key = draw(st.sampled_from(paths))
        if action == "delete":
            del _node(data, tuple(parent))[key]
        else:
            _node(data, tuple(parent))[key] = draw(values)
    return data


class _Hang(Exception):
    """An example took longer than SECONDS_PER_EXAMPLE."""


def _on_alarm(signum: int, frame: object) -> None:
    raise _Hang(f"no outcome within {SECONDS_PER_EXAMPLE} s")


def _outcome(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """Exit code and stderr of `ltvff ARGS` in this process; any exception fails the test."""
    previous = signal.signal(signal.SIGALRM, _on_alarm)
    signal.alarm(SECONDS_PER_EXAMPLE)
    try:
        code = main(args)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    return code, capsys.readouterr().err


def _assert_one_line_outcome(code: int, err: str, args: list[str]) -> None:
    assert code in (EXIT_OK, EXIT_BAD_INPUT, EXIT_NUMERICAL), (code, err)
    assert "Traceback" not in err, err
    if code != EXIT_OK:
        last = err.rstrip("\n").split("\n")[-1]
        assert last.startswith(("ltvff: error: ", "ltvff: run stopped: ")), (args, err)


@settings(
    max_examples=int(os.environ.get("LTVFF_FUZZ_EXAMPLES", "40")),
    deadline=None,
    derandomize=bool(os.environ.get("CI")),  # the same examples on every CI run
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(data=mutated_specs())
def test_any_spec_ends_in_success_or_one_line(data, tmp_path, capsys) -> None:
    spec = tmp_path / "fuzzed.toml"
    try:
        spec.write_text(tomli_w.dumps(data))
    except (TypeError, ValueError):  # not expressible as TOML: no user can write it either
        return
    commands = [["check", str(spec)]]
    if _short(data):
        out = ["--out", str(tmp_path / "o"), "--force"]  # one folder for every example
        commands.append(["run", str(spec), "--python", "--no-rerun", *out])
    for args in commands:
        code, err = _outcome(args, capsys)
        _assert_one_line_outcome(code, err, args)


def _short(data: dict[str, Any]) -> bool:
    """Whether a run of the spec is short enough to try uncompiled in every example."""
    sim = data.get("sim")
    Ts, t_end = (sim.get(k) if isinstance(sim, dict) else None for k in ("Ts", "t_end"))
    numbers = all(isinstance(v, int | float) and not isinstance(v, bool) for v in (Ts, t_end))
    return numbers and Ts > 0 and 0 < t_end < MAX_RUN_SAMPLES * Ts  # type: ignore[operator]


@pytest.fixture(autouse=True)
def _figures_not_rendered(monkeypatch: pytest.MonkeyPatch) -> None:
    """Figures are made but not rendered (4 s of matplotlib layout per run, nothing fuzzed)."""

    def touch(figure: Figure, target: object) -> None:
        if isinstance(target, str | Path):
            Path(target).touch()

    monkeypatch.setattr(figures, "write_png", touch)


def test_the_unmutated_base_checks_and_runs(tmp_path, capsys) -> None:
    """The property above is not vacuous: the base spec itself succeeds."""
    spec = Path(tmp_path / "base.toml")
    spec.write_text(tomli_w.dumps(BASE))
    assert _short(BASE)
    assert _outcome(["check", str(spec)], capsys)[0] == EXIT_OK
    args = ["run", str(spec), "--python", "--no-rerun", "--out", str(tmp_path / "o")]
    code, err = _outcome(args, capsys)
    assert code == EXIT_OK, err
    assert (tmp_path / "o" / "metrics.json").exists()
