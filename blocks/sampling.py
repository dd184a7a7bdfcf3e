"""The one rule that turns a time into a number of samples, for every run length and target.

The samples before time t are those k = 0, 1, ... with k Ts < t. A t within a relative 1e-9
of a multiple of Ts counts as that multiple, so that the float error of t / Ts never adds or
drops a sample: at Ts = 1e-3, t_end = 4.001 is 4001 samples (4.001 / 1e-3 = 4001.0000000000005),
t = 0.0025 gives 3 samples (t = 0, 1, 2 ms) and 0.0035 gives 4. From 5e8 samples on, where
1e-9 of t is half a sample or more, the count is t / Ts to the nearest integer.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from typing import Any

from .errors import BuildError

RELATIVE_TOLERANCE = 1e-9  # how near t / Ts may be to an integer to count as one
MAX_SAMPLES = 2**53  # beyond it, t / Ts no longer tells consecutive integers apart


def samples_before(t: float, Ts: float, key: str = "t") -> int:
    """How many samples k >= 0 have k Ts < t, for a time t >= 0 (0 before t = 0)."""
    return _count(seconds(t, key, positive=False), Ts, key)


def samples_for(t_end: float, Ts: float, key: str = "t_end") -> int:
    """The number of samples of a run of length t_end > 0: those before t_end (at least 1)."""
    return _count(seconds(t_end, key), Ts, key)


def spec_samples(sim: Mapping[str, Any]) -> int:
    """The samples of the run a spec's checked [sim] table asks for (what `ltvff run`, compare
    and sweeps run): a BuildError keyed sim.t_end when t_end is missing or too many samples."""
    if "t_end" not in sim:
        raise BuildError("missing: the run length in seconds, e.g. t_end = 0.34", "sim.t_end")
    return samples_for(sim["t_end"], sim["Ts"], "sim.t_end")


def seconds(t: object, key: str, positive: bool = True) -> float:
    """t as a float, or a BuildError naming `key` unless it is a finite number > 0 (>= 0)."""
    try:
        seconds = float(t) if isinstance(t, numbers.Real) and not isinstance(t, bool) else math.nan
    except OverflowError:  # an int beyond any float: no run length
        seconds = math.nan
    if not (math.isfinite(seconds) and (seconds > 0 if positive else seconds >= 0)):
        valid = "a positive" if positive else "a non-negative"
        raise BuildError(f"must be {valid} number of seconds, got {t!r}", key)
    return seconds


def _count(t: float, Ts: float, key: str) -> int:
    """The samples before t by the rule above; a BuildError beyond MAX_SAMPLES of them."""
    ratio = t / Ts
    if not ratio < MAX_SAMPLES:
        raise BuildError(
            f"{t!r} s at Ts = {Ts!r} s is {ratio:.3g} samples, more than the {MAX_SAMPLES} "
            "that can be counted exactly",
            key,
        )
    nearest = math.floor(ratio + 0.5)
    return nearest if abs(ratio - nearest) <= RELATIVE_TOLERANCE * ratio else math.ceil(ratio)
