"""The LTV inverses' memo (Block.memo_params): the reference and C along the POI at every stage
time, kept by the kernels for the runs that share the drivers. A run reading it computes the
numbers of a run computing every stage, to the bit, whatever filled it and however the run is
chunked; a memo is never read by a run of other drivers, a model of another beam, other
substeps or another advance."""

from __future__ import annotations

import threading
from collections.abc import Sequence

import numpy as np
import pytest

from blocks import Results, System
from controllers import drivers
from ltvff.study import load_scenario

SHORT = ["blocks.setpoint.distance=0.01", "sim.t_end=0.15"]
SAMPLES = 1500
COMPARED = ("ff.u", "err.y", "plant.y")
LAWS = {
    "resonant": [],
    "printed_k1": ['blocks.ff.k1_form="printed"'],
    "compliance_inverse": ['blocks.ff.type="ff_compliance_ltv"'],
    "resonant_at_rate_2": ["blocks.ff.rate=2"],  # a row per sample of the block's own
}


def built(overrides: Sequence[str] = ()) -> System:
    return load_scenario(None, [*SHORT, *overrides]).build()


def memo_of(system: System) -> np.ndarray:
    (slot,) = system.layout.memo_slots
    return system.layout.kernel_arrays[slot]


def ran(system: System) -> Results:
    return system.run(samples=SAMPLES, progress=False)


def assert_same_run(a: Results, b: Results) -> None:
    for signal in COMPARED:
        np.testing.assert_array_equal(a[signal], b[signal], err_msg=signal)


@pytest.fixture
def without_memos(monkeypatch: pytest.MonkeyPatch):
    """Systems built inside compute every stage: memos of no rows."""

    def build(overrides: Sequence[str] = ()) -> System:
        with monkeypatch.context() as patch:
            patch.setattr(drivers, "MEMO_BYTES", 0)
            system = built(overrides)
        assert memo_of(system).shape[0] == 0
        return system

    return build


@pytest.mark.parametrize("substeps", [1, 4])
@pytest.mark.parametrize("law", LAWS)
def test_a_run_reading_the_memo_is_a_run_computing_every_stage(
    law: str, substeps: int, without_memos
) -> None:
    overrides = [*LAWS[law], f"blocks.ff.substeps={substeps}"]
    system = built(overrides)
    memo = memo_of(system)
    assert memo.shape[1:] == (1 + 2 * substeps, 5) and np.isnan(memo).all()
    first = ran(system)
    assert np.isfinite(memo[:-1, :, 0]).all()  # every stage of the run kept (a row per sample)
    second = ran(system)
    computed = ran(without_memos(overrides))
    assert_same_run(first, computed)
    assert_same_run(second, computed)


def test_a_run_reads_what_the_memo_holds() -> None:
    """C doubled in the memo (its times kept) changes the next run: the kernels read it."""
    system = built()
    first = ran(system)
    memo_of(system)[:, :, 2] *= 2.0
    assert not np.allclose(ran(system)["ff.u"], first["ff.u"])


def test_the_runs_of_a_sweep_share_the_memo_and_match_fresh_builds() -> None:
    base = built()
    ran(base)
    for values in ({"ff.omega_s": 2500.0}, {"ff.zeta_s": 0.3}):
        swept = base.with_values(values)
        assert memo_of(swept) is memo_of(base)
        overrides = [f"blocks.{key}={value!r}" for key, value in values.items()]
        assert_same_run(ran(swept), ran(built(overrides)))


@pytest.mark.parametrize(
    "values",
    [
        {"poi.r0": 0.12},  # other drivers
        {"setpoint.distance": 0.012},
        {"ff.E": 2.04e10},  # the inverse's model of another beam
        {"ff.advance": 0.0},
    ],
)
def test_a_memo_is_never_read_by_a_run_it_was_not_kept_for(values, without_memos) -> None:
    base = built()
    ran(base)
    changed = base.with_values(values)
    assert memo_of(changed) is not memo_of(base)
    overrides = [f"blocks.{key}={value!r}" for key, value in values.items()]
    assert_same_run(ran(changed), ran(without_memos(overrides)))


def test_other_substeps_have_a_memo_of_their_own_even_mid_run(without_memos) -> None:
    """set_param to 2 substeps hands the simulator a memo of another shape, replaced."""
    simulator = built(["blocks.ff.substeps=4"]).simulator()
    simulator.advance(700)
    simulator.set_param("ff.substeps", 2)
    simulator.advance(SAMPLES - 700)
    reference = without_memos(["blocks.ff.substeps=4"]).simulator()
    reference.advance(700)
    reference.set_param("ff.substeps", 2)
    reference.advance(SAMPLES - 700)
    assert_same_run(simulator.results(), reference.results())


def test_chunks_a_short_memo_and_threads_change_nothing(monkeypatch, without_memos) -> None:
    """Runs in chunks of odd sizes, with a memo holding only the first 1000 samples, four at
    a time in threads sharing it: the numbers of one run computing every stage."""
    computed = ran(without_memos())
    monkeypatch.setattr(drivers, "MEMO_BYTES", 1000 * 9 * 5 * 8)  # 1000 samples of 4 substeps
    system = built()
    assert memo_of(system).shape[0] == 1000

    def chunked(chunk: int) -> Results:
        simulator = system.simulator(chunk=chunk)
        simulator.advance(SAMPLES)
        return simulator.results()

    found: list[Results] = []
    threads = [threading.Thread(target=lambda c=c: found.append(chunked(c))) for c in (7, 333)]
    threads += [threading.Thread(target=lambda: found.append(ran(system))) for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert len(found) == 4
    for results in found:
        assert_same_run(results, computed)
