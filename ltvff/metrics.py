"""The study's error metrics (max |e|, RMS, MA, MSD) and the metrics.json / comparison.json files.

MA and MSD are the mean and the population standard deviation of e over every window of
n = T_w / Ts samples lying wholly inside the scanning interval, from window sums in O(N):
running sums restarted every n samples (a window spans two such blocks), so rounding stays
local to the window, of d = e - mean(e over the interval), so an offset stays out of
mean(d^2) - mean(d)^2, where it would cancel catastrophically. The variance of a window is
then accurate to about eps (mean(d^2) / variance) over its neighbourhood: 1e-9 of noise on
an offset of 1e3 keeps its MSD to ~1e-15, a drift 100 times the noise to ~1e-11.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numba
import numpy as np

from blocks import LtvffError
from blocks.files import write_text_atomic
from blocks.system import versions

DEFAULT_T_W = 0.01
METRIC_KEYS = ("scan_max_abs_e", "scan_rms_e", "scan_max_abs_ma", "scan_max_msd", "max_abs_e")
TIMING_KEYS = ("build_s", "compile_s", "run_s")
METRIC_UNIT = "m"  # every metric is a displacement, stored in SI metres
UNITS = {**dict.fromkeys(METRIC_KEYS, METRIC_UNIT), "Ts": "s", "scan_interval": "s", "timing": "s"}
_SAMPLE_TOLERANCE = 1e-9  # of a sample: how far a time may sit off the grid and count as on it
_RATIO_TOLERANCE = 1e-6  # relative: how far T_w / Ts may sit off an integer


def _sample_time(t: np.ndarray) -> float:
    """Ts of a uniformly spaced time vector (from its ends: the least rounding)."""
    if t.ndim != 1 or t.shape[0] < 2 or not np.isfinite(t).all():
        raise LtvffError("must be a finite 1-D time vector of at least two samples", "t")
    Ts = float(t[-1] - t[0]) / (t.shape[0] - 1)
    # np.allclose(np.diff(t), Ts, rtol=_RATIO_TOLERANCE, atol=0) for finite times, without the
    # overhead that made it a quarter of the metrics' time
    off = t[1:] - t[:-1]
    off -= Ts
    if not (Ts > 0 and (np.abs(off, out=off) <= _RATIO_TOLERANCE * Ts).all()):
        raise LtvffError("must be uniformly spaced and increasing", "t")
    return Ts


def window_samples(T_w: float, Ts: float) -> int:
    """n = T_w / Ts, which must be a positive integer within rounding."""
    number = isinstance(T_w, int | float) and not isinstance(T_w, bool)
    ratio = T_w / Ts if number and math.isfinite(T_w) else math.nan
    n = round(ratio) if math.isfinite(ratio) else 0
    if n < 1 or abs(ratio - n) > _RATIO_TOLERANCE * n:
        raise LtvffError(f"must be a positive multiple of Ts = {Ts:g} s, got {T_w!r}", "T_w")
    return n


def _interval(scan_interval: tuple[float, float]) -> tuple[float, float]:
    """[t0, t1] as floats, two finite times with t0 < t1."""
    try:
        times = [float(v) for v in scan_interval]
    except (TypeError, ValueError):
        times = []
    if not (len(times) == 2 and all(map(math.isfinite, times)) and times[0] < times[1]):
        raise LtvffError(f"must be two times t0 < t1, got {scan_interval!r}", "scan_interval")
    return times[0], times[1]


def _scan_samples(scan_interval: tuple[float, float], t: np.ndarray, Ts: float) -> slice:
    """The samples t0 <= t_k < t1 (the engine's convention for t_end), inside the run."""
    t0, t1 = _interval(scan_interval)
    end = t[0] + t.shape[0] * Ts
    if t0 < t[0] - _SAMPLE_TOLERANCE * Ts or t1 > end + _SAMPLE_TOLERANCE * Ts:
        raise LtvffError(
            f"[{t0:g}, {t1:g}] s lies outside the run [{t[0]:g}, {end:g}] s", "scan_interval"
        )
    first, stop = (max(0, math.ceil((v - t[0]) / Ts - _SAMPLE_TOLERANCE)) for v in (t0, t1))
    return slice(first, min(stop, t.shape[0]))


@numba.njit(cache=True, error_model="numpy")
def _window_moments(d: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean and mean square of every window of n consecutive samples of d (len(d) - n + 1 of
    each), in O(N): prefix sums restarted every n samples, window b n + o the tail of block b
    from o plus the head of block b + 1 up to o, each summed over fewer than n samples (a last
    block of zeros completes the last windows)."""
    length = d.shape[0]
    blocks = -(-length // n) + 1
    prefix = np.zeros((2, blocks, n + 1))
    for b in range(blocks):
        for i in range(n):
            k = b * n + i
            v = d[k] if k < length else 0.0
            if i == 0:  # the first term as it is, as cumsum's (0.0 + -0.0 would be +0.0)
                prefix[0, b, 1], prefix[1, b, 1] = v, v * v
            else:
                prefix[0, b, i + 1] = prefix[0, b, i] + v
                prefix[1, b, i + 1] = prefix[1, b, i] + v * v
    windows = length - n + 1
    mean, square = np.empty(windows), np.empty(windows)
    for j in range(windows):
        b, o = j // n, j % n
        mean[j] = ((prefix[0, b, n] - prefix[0, b, o]) + prefix[0, b + 1, o]) / n
        square[j] = ((prefix[1, b, n] - prefix[1, b, o]) + prefix[1, b + 1, o]) / n
    return mean, square


def moving_mean_std(e: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean and population standard deviation of every window of n samples of e, in O(N)."""
    centre = float(np.mean(e))
    mean, variance = _window_moments(e - centre, n)
    variance -= mean * mean
    np.maximum(variance, 0.0, out=variance)
    mean += centre
    return mean, np.sqrt(variance, out=variance)


def error_metrics(
    t: np.ndarray,
    e: np.ndarray,
    scan_interval: tuple[float, float],
    T_w: float = DEFAULT_T_W,
) -> dict[str, float]:
    """The study's metrics: over the scan, max |e|, RMS e, max |MA|, max MSD; max |e| overall.

    t: uniformly spaced sample times [s]; e: the error, one value per sample; scan_interval:
    [t0, t1) in seconds; T_w: the MA/MSD window [s], a positive multiple of Ts.
    """
    t = np.asarray(t, dtype=np.float64)
    e = np.ascontiguousarray(e, dtype=np.float64)  # a logged column is strided: slower to read
    Ts = _sample_time(t)
    if e.shape != t.shape:
        raise LtvffError(f"must be a 1-D array like t {t.shape}, got shape {e.shape}", "e")
    if not np.isfinite(e).all():
        raise LtvffError("has non-finite values", "e")
    n = window_samples(T_w, Ts)
    samples = _scan_samples(scan_interval, t, Ts)
    scan = e[samples]
    if scan.shape[0] < n:
        raise LtvffError(
            f"holds {scan.shape[0]} samples, fewer than the window T_w = {T_w:g} s ({n} samples)",
            "scan_interval",
        )
    ma, msd = moving_mean_std(scan, n)
    size = np.abs(e)
    return {
        "scan_max_abs_e": float(size[samples].max()),
        "scan_rms_e": math.sqrt((scan * scan).mean()),
        "scan_max_abs_ma": float(np.abs(ma, out=ma).max()),
        "scan_max_msd": float(msd.max()),
        "max_abs_e": float(size.max()),
    }


def _exactly(keys: tuple[str, ...], values: Mapping[str, Any], key: str) -> dict[str, float]:
    """`values` as finite floats, with exactly `keys` (the file format is an interface)."""
    if set(values) != set(keys):
        raise LtvffError(
            f"must have exactly the keys {', '.join(keys)}; got {', '.join(values) or 'none'}", key
        )
    floats = {k: float(values[k]) for k in keys}
    for k, value in floats.items():
        if not math.isfinite(value):
            raise LtvffError(f"must be finite, got {value!r}", f"{key}.{k}")
    return floats


def _header(
    scenario: str,
    samples: int,
    Ts: float,
    scan_interval: tuple[float, float],
    timing: Mapping[str, float],
) -> dict[str, Any]:
    """What metrics.json and comparison.json begin with; timing beyond the three keys is ignored."""
    if not (isinstance(samples, int | np.integer) and samples >= 0):
        raise LtvffError(f"must be a non-negative integer, got {samples!r}", "samples")
    if not (math.isfinite(Ts) and Ts > 0):
        raise LtvffError(f"must be a positive number of seconds, got {Ts!r}", "Ts")
    known = {k: timing[k] for k in TIMING_KEYS if k in timing}
    return {
        "scenario": str(scenario),
        "samples": int(samples),
        "Ts": float(Ts),
        "scan_interval": list(_interval(scan_interval)),
        "timing": _exactly(TIMING_KEYS, known, "timing"),
    }


def provenance(
    overrides: Sequence[Mapping[str, Any]] = (), variant: str | None = None
) -> dict[str, Any]:
    """How a document's numbers were made: the overrides (--set, with what each was not
    applied to), the variant (None: the spec itself), the versions that decide the numbers,
    and the unit of every quantity (metrics in SI metres, times in seconds)."""
    return {
        "overrides": [dict(note) for note in overrides],
        "variant": variant,
        "versions": versions(),
        "units": UNITS,
    }


def metrics_document(
    scenario: str,
    samples: int,
    Ts: float,
    scan_interval: tuple[float, float],
    timing: Mapping[str, float],
    metrics: Mapping[str, float],
    overrides: Sequence[Mapping[str, Any]] = (),
    variant: str | None = None,
) -> dict[str, Any]:
    """The metrics.json document of one run (timing as Results.metadata["timing"] holds it),
    with its provenance: the overrides and the variant it ran."""
    return (
        _header(scenario, samples, Ts, scan_interval, timing)
        | provenance(overrides, variant)
        | {"metrics": _exactly(METRIC_KEYS, metrics, "metrics")}
    )


def comparison_document(
    scenario: str,
    samples: int,
    Ts: float,
    scan_interval: tuple[float, float],
    timing: Mapping[str, float],
    variants: Mapping[str, Mapping[str, float]],
    overrides: Sequence[Mapping[str, Any]] = (),
) -> dict[str, Any]:
    """The comparison.json document: the metrics.json header, its provenance (variant None:
    every variant ran) and the metrics of every variant."""
    if not variants:
        raise LtvffError("needs at least one variant", "variants")
    return (
        _header(scenario, samples, Ts, scan_interval, timing)
        | provenance(overrides)
        | {
            "variants": {
                str(name): _exactly(METRIC_KEYS, values, f"variants.{name}")
                for name, values in variants.items()
            }
        }
    )


def write_json(path: str | os.PathLike[str], document: Mapping[str, Any]) -> Path:
    """Write `document` to `path` atomically (temporary file beside it, then os.replace)."""
    return write_text_atomic(path, json.dumps(document, indent=2, allow_nan=False) + "\n")
