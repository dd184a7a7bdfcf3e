"""The study's metrics against independent computations: brute-force windows, closed forms."""

from __future__ import annotations

import json

import numpy as np
import pytest

from blocks import LtvffError
from ltvff.metrics import (
    METRIC_KEYS,
    comparison_document,
    error_metrics,
    metrics_document,
    moving_mean_std,
    write_json,
)

Ts = 1e-4
TIMING = {"build_s": 0.5, "compile_s": 2.0, "run_s": 0.1}


def times(samples: int) -> np.ndarray:
    return np.arange(samples) * Ts


def brute_force(e: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean and population std of each window, one window at a time."""
    windows = [e[k : k + n] for k in range(e.shape[0] - n + 1)]
    return np.array([np.mean(w) for w in windows]), np.array([np.std(w) for w in windows])


@pytest.mark.parametrize("n", [1, 2, 7, 100])
def test_moving_mean_and_std_match_brute_force_on_random_signals(n: int) -> None:
    rng = np.random.default_rng(n)
    e = rng.standard_normal(1000) * 1e-8 + np.linspace(0.0, 3e-8, 1000)
    scale = np.sqrt(np.mean((e - np.mean(e)) ** 2))
    mean, std = moving_mean_std(e, n)
    expected_mean, expected_std = brute_force(e, n)
    np.testing.assert_allclose(mean, expected_mean, rtol=0, atol=1e-14 * scale)
    np.testing.assert_allclose(std, expected_std, rtol=1e-9, atol=1e-14 * scale)


def numpy_moving_mean_std(e: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The same block-restarted prefix sums by NumPy's cumsum (ltvff's before they were
    compiled): the numbers must not move by a bit."""
    centre = float(np.mean(e))
    x = e - centre
    blocks = -(-x.shape[0] // n) + 1
    padded = np.zeros((2, blocks * n))
    padded[0, : x.shape[0]], padded[1, : x.shape[0]] = x, x * x
    prefix = np.zeros((2, blocks, n + 1))
    np.cumsum(padded.reshape(2, blocks, n), axis=2, out=prefix[:, :, 1:])
    sums = prefix[:, :-1, n:] - prefix[:, :-1, :n]
    sums += prefix[:, 1:, :n]
    mean, variance = sums.reshape(2, -1)[:, : x.shape[0] - n + 1] / n
    variance = np.maximum(variance - mean * mean, 0.0)
    return mean + centre, np.sqrt(variance)


def test_moving_mean_and_std_are_numpys_prefix_sums_to_the_bit() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        length = int(rng.integers(1, 3000))
        n = int(rng.integers(1, length + 1))
        offset = rng.choice([0.0, 1e3, -5.0])
        e = offset + rng.standard_normal(length) * 10.0 ** float(rng.integers(-12, 3))
        for ours, numpys in zip(moving_mean_std(e, n), numpy_moving_mean_std(e, n), strict=True):
            np.testing.assert_array_equal(ours, numpys)


def test_rounding_stays_local_over_long_drifting_signals() -> None:
    rng = np.random.default_rng(3)
    k = np.arange(200_000)
    e = 1e-8 * np.sin(2e-3 * k) + 1e-10 * rng.standard_normal(k.shape[0])  # drift 100 x noise
    mean, std = moving_mean_std(e, 100)
    windows = np.lib.stride_tricks.sliding_window_view(e, 100)
    np.testing.assert_allclose(mean, np.mean(windows, axis=1), rtol=0, atol=1e-22)
    np.testing.assert_allclose(std, np.std(windows, axis=1), rtol=1e-9)


def test_single_sample_windows_have_no_spread() -> None:
    e = np.random.default_rng(4).standard_normal(1000)
    mean, std = moving_mean_std(e, 1)
    np.testing.assert_allclose(mean, e, rtol=1e-15, atol=1e-15)
    assert np.all(std == 0.0)


def test_metrics_match_brute_force_over_the_scan_and_the_run() -> None:
    rng = np.random.default_rng(1)
    t = times(5000)
    e = rng.standard_normal(5000) * 1e-9
    e[100] = 5e-8  # outside the scan: only max_abs_e sees it
    got = error_metrics(t, e, (0.1, 0.4), T_w=0.01)
    scan = e[1000:4000]
    mean, std = brute_force(scan, 100)
    assert list(got) == list(METRIC_KEYS)
    assert got["scan_max_abs_e"] == np.max(np.abs(scan))
    assert got["scan_rms_e"] == pytest.approx(np.sqrt(np.mean(scan**2)), rel=1e-12)
    assert got["scan_max_abs_ma"] == pytest.approx(np.max(np.abs(mean)), rel=1e-9)
    assert got["scan_max_msd"] == pytest.approx(np.max(std), rel=1e-9)
    assert got["max_abs_e"] == 5e-8
    assert all(isinstance(v, float) for v in got.values())


def test_a_sine_over_whole_periods_has_rms_a_over_root_two_and_zero_ma() -> None:
    amplitude, period_samples = 3e-9, 100  # the window T_w = 10 ms is one period
    t = times(10_000)
    e = amplitude * np.sin(2 * np.pi * np.arange(10_000) / period_samples + 0.3)
    got = error_metrics(t, e, (0.2, 0.7), T_w=period_samples * Ts)  # 50 whole periods
    assert got["scan_rms_e"] == pytest.approx(amplitude / np.sqrt(2), rel=1e-12)
    assert got["scan_max_abs_ma"] < 1e-14 * amplitude
    assert got["scan_max_msd"] == pytest.approx(amplitude / np.sqrt(2), rel=1e-9)
    assert got["scan_max_abs_e"] == pytest.approx(amplitude, rel=1e-3)


@pytest.mark.parametrize("n", [10, 100, 333])
def test_a_ramp_has_msd_c_ts_root_of_n_squared_minus_one_over_twelve(n: int) -> None:
    slope = 2e-6  # e = c t [m/s]
    t = times(4000)
    got = error_metrics(t, slope * t, (0.05, 0.35), T_w=n * Ts)
    assert got["scan_max_msd"] == pytest.approx(slope * Ts * np.sqrt((n**2 - 1) / 12), rel=1e-8)
    # the last window lying wholly inside [0.05, 0.35) ends at sample 3499
    assert got["scan_max_abs_ma"] == pytest.approx(slope * Ts * (3499 - (n - 1) / 2), rel=1e-12)


def test_windows_lie_wholly_inside_the_interval() -> None:
    t = times(3000)
    e = np.zeros(3000)
    e[999] = e[2000] = 1.0  # the samples just before and just after [0.1, 0.2)
    got = error_metrics(t, e, (0.1, 0.2), T_w=0.01)
    assert got["scan_max_abs_e"] == got["scan_max_abs_ma"] == got["scan_max_msd"] == 0.0
    assert got["max_abs_e"] == 1.0
    e[1000] = 1.0  # the first sample inside: one window sees it
    got = error_metrics(t, e, (0.1, 0.2), T_w=0.01)
    assert got["scan_max_abs_ma"] == pytest.approx(0.01)
    assert got["scan_max_msd"] == pytest.approx(np.sqrt(0.01 * 0.99))


def test_a_large_offset_does_not_cancel_the_msd_of_tiny_noise() -> None:
    rng = np.random.default_rng(2)
    e = 1e3 + 1e-9 * rng.standard_normal(3000)
    got = error_metrics(times(3000), e, (0.0, 0.3), T_w=0.01)
    _, std = brute_force(e, 100)
    assert got["scan_max_msd"] == pytest.approx(np.max(std), rel=1e-6)
    # np.std's own mean is off by ~1e-13 here; without the (exact) offset it is exact
    _, std = brute_force(e - 1e3, 100)
    assert got["scan_max_msd"] == pytest.approx(np.max(std), rel=1e-14)
    assert got["scan_max_abs_ma"] == pytest.approx(1e3, rel=1e-12)


def test_the_scan_may_end_at_the_end_of_the_run() -> None:
    got = error_metrics(times(1000), np.ones(1000), (0.05, 0.1), T_w=0.01)
    assert got["scan_max_abs_ma"] == pytest.approx(1.0) and got["scan_max_msd"] < 1e-7


@pytest.mark.parametrize(
    ("interval", "T_w", "key", "words"),
    [
        ((0.05, 0.2), 0.01, "scan_interval", "outside the run"),
        ((-0.01, 0.05), 0.01, "scan_interval", "outside the run"),
        ((0.05, 0.05), 0.01, "scan_interval", "t0 < t1"),
        ((0.05,), 0.01, "scan_interval", "t0 < t1"),
        ("ab", 0.01, "scan_interval", "t0 < t1"),
        ((0.05, 0.055), 0.01, "scan_interval", "fewer than the window"),
        ((0.0, 0.1), 0.00015, "T_w", "positive multiple of Ts"),
        ((0.0, 0.1), 0.0, "T_w", "positive multiple of Ts"),
        ((0.0, 0.1), -0.01, "T_w", "positive multiple of Ts"),
        ((0.0, 0.1), float("nan"), "T_w", "positive multiple of Ts"),
        ((0.0, 0.1), True, "T_w", "positive multiple of Ts"),
    ],
)
def test_bad_intervals_and_windows_are_named(interval, T_w, key: str, words: str) -> None:
    with pytest.raises(LtvffError, match=words) as info:
        error_metrics(times(1000), np.zeros(1000), interval, T_w=T_w)
    assert info.value.key == key


@pytest.mark.parametrize(
    ("t", "e", "key"),
    [
        (times(1000), np.zeros(999), "e"),
        (times(1000), np.zeros((1000, 2)), "e"),
        (times(1000), np.full(1000, np.nan), "e"),
        (times(1000)[::-1], np.zeros(1000), "t"),
        (np.r_[times(500), times(500) + 1.0], np.zeros(1000), "t"),
        (times(1), np.zeros(1), "t"),
    ],
)
def test_bad_signals_are_named(t: np.ndarray, e: np.ndarray, key: str) -> None:
    with pytest.raises(LtvffError) as info:
        error_metrics(t, e, (0.0, 0.05))
    assert info.value.key == key


HEAD = ["scenario", "samples", "Ts", "scan_interval", "timing"]


def sample_metrics(scale: float = 1.0) -> dict[str, float]:
    return {k: scale * (i + 1) * 1e-9 for i, k in enumerate(METRIC_KEYS)}


def test_metrics_document_has_the_schema_of_the_issue(tmp_path) -> None:
    document = metrics_document(
        "paper", np.int64(3400), 1e-4, (0.04, 0.24), TIMING | {"other": 1.0}, sample_metrics()
    )
    path = write_json(tmp_path / "out" / "metrics.json", document)
    read = json.loads(path.read_text())
    assert read == document
    assert list(read) == [*HEAD, "overrides", "variant", "versions", "units", "metrics"]
    assert read["overrides"] == [] and read["variant"] is None
    assert read["units"] == {**dict.fromkeys(METRIC_KEYS, "m"), **dict.fromkeys(HEAD[2:], "s")}
    assert read["samples"] == 3400 and read["scan_interval"] == [0.04, 0.24]
    assert read["timing"] == TIMING
    assert list(read["metrics"]) == list(METRIC_KEYS)
    assert [p.name for p in path.parent.iterdir()] == ["metrics.json"]  # no temporary left


def test_comparison_document_has_the_header_and_every_variant(tmp_path) -> None:
    variants = {"none": sample_metrics(10.0), "resonant_ltv": sample_metrics()}
    document = comparison_document("paper", 3400, 1e-4, (0.04, 0.24), TIMING, variants)
    read = json.loads(write_json(tmp_path / "comparison.json", document).read_text())
    assert list(read) == [*HEAD, "overrides", "variant", "versions", "units", "variants"]
    assert read["variants"] == variants


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"metrics": {"scan_max_abs_e": 1.0}}, "metrics"),
        ({"metrics": sample_metrics() | {"extra": 1.0}}, "metrics"),
        ({"metrics": sample_metrics() | {"max_abs_e": float("inf")}}, "metrics.max_abs_e"),
        ({"timing": {"build_s": 1.0, "run_s": 1.0}}, "timing"),
        ({"samples": -1}, "samples"),
        ({"samples": 2.5}, "samples"),
        ({"Ts": 0.0}, "Ts"),
        ({"scan_interval": (0.3, 0.1)}, "scan_interval"),
    ],
)
def test_bad_documents_are_named(change: dict, key: str) -> None:
    arguments = {
        "scenario": "paper",
        "samples": 10,
        "Ts": 1e-4,
        "scan_interval": (0.0, 1e-3),
        "timing": TIMING,
        "metrics": sample_metrics(),
    } | change
    with pytest.raises(LtvffError) as info:
        metrics_document(**arguments)
    assert info.value.key == key


def test_comparison_needs_variants_with_every_metric() -> None:
    with pytest.raises(LtvffError) as info:
        comparison_document("paper", 10, 1e-4, (0.0, 1e-3), TIMING, {})
    assert info.value.key == "variants"
    with pytest.raises(LtvffError) as info:
        comparison_document("paper", 10, 1e-4, (0.0, 1e-3), TIMING, {"acc": {}})
    assert info.value.key == "variants.acc"


def test_write_json_replaces_atomically_and_leaves_nothing_on_failure(tmp_path) -> None:
    path = write_json(tmp_path / "m.json", {"a": 1})
    write_json(path, {"a": 2})
    assert json.loads(path.read_text()) == {"a": 2}
    with pytest.raises(ValueError):
        write_json(path, {"a": float("nan")})  # not JSON: the old file stays
    assert json.loads(path.read_text()) == {"a": 2}
    assert [p.name for p in tmp_path.iterdir()] == ["m.json"]
