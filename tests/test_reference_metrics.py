"""Every variant of the paper scenario and of benchmarks/scenarios/ gives the metrics recorded
in tests/reference/metrics.json, to the digits `ltvff` prints (4 significant), and within 1e-9
relative (an error at rounding level, below 1e-12 m, only stays there): speed work must not
move a number unless a deliberate change of numerics says so
(then the reference is written again, `python -m tests.test_reference_metrics`, and the
commit says why and by how much). The reference was recorded before that work, at 4396f00+.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from ltvff.jobs import measure
from ltvff.scenario import load_scenario
from ltvff.settings import study_settings
from ltvff.variants import variants

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "tests" / "reference" / "metrics.json"
ROUNDING_LEVEL = 1e-12  # m: an error below it is rounding (ff_optimal's on an exact model)
SCENARIOS = sorted(
    p for p in (ROOT / "benchmarks" / "scenarios").glob("*.toml") if p.stem != "paper_1e6"
)  # paper_1e6 (1e6 samples per variant) is the speed scenario; its loop is paper's


def measured(path: Path) -> dict[str, dict[str, float] | str]:
    """Metrics of every variant of the scenario at `path`, or the error that stopped it."""
    spec = load_scenario(path)
    found: dict[str, dict[str, float] | str] = {}
    for name, variant in variants(spec).items():
        outcome = measure(variant.spec, study_settings(variant.spec))
        found[name] = outcome.error if outcome.error else dict(outcome.metrics)
    return found


def printed(value: float) -> str:
    """A metric in nm as the command line prints it."""
    return f"{value * 1e9:.4g}"


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_every_variant_gives_the_recorded_metrics(path: Path) -> None:
    reference = json.loads(REFERENCE.read_text())[path.stem]
    now = measured(path)
    assert sorted(now) == sorted(reference)
    for variant, metrics in reference.items():
        if isinstance(metrics, str):
            assert now[variant] == metrics
            continue
        for key, value in metrics.items():
            got = now[variant][key]
            if value < ROUNDING_LEVEL:  # the optimum on an exact model: its digits are rounding
                assert got < ROUNDING_LEVEL, (variant, key)
                continue
            assert printed(got) == printed(value), (variant, key)
            assert got == pytest.approx(value, rel=1e-9, abs=1e-21), (variant, key)


if __name__ == "__main__":
    document = {path.stem: measured(path) for path in SCENARIOS}
    REFERENCE.write_text(json.dumps(document, indent=1, sort_keys=True) + "\n")
    sys.stdout.write(f"wrote {REFERENCE}\n")
