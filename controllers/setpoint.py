"""Snap-limited (4th-order) point-to-point setpoints (docs/model.md section 6.1).

After Lambrechts, Boerlage and Steinbuch, "Trajectory planning and feedforward design for
electromechanical motion systems", Control Engineering Practice 13(2), 2005. The profile has
piecewise-constant snap in 15 phases, +s 0 -s 0 -s 0 +s | constant velocity | mirror, set by
four durations: t_s (constant snap), t_j (constant jerk), t_a (constant acceleration) and t_v
(constant velocity). With snap s the peaks it reaches are

    J = s t_s,  A = J (t_s + t_j),  V = A (2 t_s + t_j + t_a),  h = V (4 t_s + 2 t_j + t_a + t_v),

all proportional to s. The planner takes each duration in turn, from t_s up, as the largest one
that keeps every peak within its bound with the durations above it still zero (the paper's
sequence of checks): t_s is the least of j/s, (a/s)^(1/2), (v/(2s))^(1/3) and (h/(8s))^(1/4);
t_j the least of the roots of A = a, V = v and h = 2 V (2 t_s + t_j) (a cubic); t_a of V = v
and h = V (2 (2 t_s + t_j) + t_a); t_v completes the distance. In a short move the distance
(or a low velocity or acceleration bound) binds early and the durations above it stay zero, so
a phase of constant jerk, acceleration or velocity lasts only where that bound is reached.
With a sample time Ts each duration is rounded up to whole samples and s lowered (which lowers
J, A and V with it) so that the bounds still hold and the distance is exact.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cached_property

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from blocks.loop_cache import kernel_helper

FloatArray = NDArray[np.float64]
PhaseTable = tuple[FloatArray, FloatArray, FloatArray]

# Snap signs of the acceleration part (phases 1-7); the deceleration part is its negative.
_ACCELERATION_SIGNS = (1.0, 0.0, -1.0, 0.0, -1.0, 0.0, 1.0)
_PHASE_SIGNS = np.array([*_ACCELERATION_SIGNS, 0.0, *(-x for x in _ACCELERATION_SIGNS)])
# 0 where a component of [p, v, a, j] vanishes exactly at a phase start: the jerk of the
# constant-acceleration phases (0-based 3, 7, 11) and the acceleration of the cruise (7). The
# propagation leaves rounding residue there, which a long constant phase would integrate.
_EXACT_ZEROS = np.ones((_PHASE_SIGNS.size, 4))
_EXACT_ZEROS[[3, 7, 11], 3] = 0.0
_EXACT_ZEROS[7, 2] = 0.0
# Tolerance on t / Ts before rounding up, so that exact multiples stay exact.
_SAMPLE_TOLERANCE = 1e-9
# Relative size below which a computed duration is rounding residue, and zero.
_NEGLIGIBLE = 1e-12
_NEWTON_ITERATIONS = 100


@kernel_helper
def advance_state(
    p0: float, v0: float, a0: float, j0: float, snap: float, dt: float
) -> tuple[float, float, float, float]:
    """Position, velocity, acceleration and jerk after dt from [p, v, a, j] at constant snap."""
    p = p0 + dt * (v0 + dt * (a0 / 2.0 + dt * (j0 / 6.0 + dt * snap / 24.0)))
    v = v0 + dt * (a0 + dt * (j0 / 2.0 + dt * snap / 6.0))
    a = a0 + dt * (j0 + dt * snap / 2.0)
    return p, v, a, j0 + dt * snap


# Inlined into the calling kernel (no call boundary: no reference counts on its arrays).
inline = numba.njit(inline="always", error_model="numpy")


@kernel_helper
def phase_row(t: float, times: FloatArray, start: int) -> int:
    """The row of a phase table holding time t (the last with times[k] <= t, clipped to the
    table), searched from row `start`: a few steps when t moved little since `start` was found.

    Any start in the table gives the same row, so a kernel may keep the last one it found
    without trusting it (a restarted run, a re-run chunk and a new simulator just search
    farther)."""
    clipped = min(max(t, times[0]), times[-1])
    k = min(max(start, 0), times.shape[0] - 1)
    while k + 1 < times.shape[0] and times[k + 1] <= clipped:
        k += 1
    while k > 0 and times[k] > clipped:
        k -= 1
    return k


@inline
def bisected_row(t: float, times: FloatArray) -> int:
    """The row of a phase table holding time t, by bisection (for callers that keep none)."""
    return np.searchsorted(times, min(max(t, times[0]), times[-1]), side="right") - 1


@kernel_helper
def phase_state_in(
    t: float, times: FloatArray, states: FloatArray, snaps: FloatArray, k: int
) -> tuple[float, float, float, float, float]:
    """[p, v, a, j, snap] at time t in row k of the phase table (the row holding t)."""
    clipped = min(max(t, times[0]), times[-1])
    snap = 0.0 if t < times[0] else snaps[k]
    p, v, a, j = advance_state(
        states[k, 0], states[k, 1], states[k, 2], states[k, 3], snap, clipped - times[k]
    )
    return p, v, a, j, snap


@inline
def phase_acceleration_in(
    t: float, times: FloatArray, states: FloatArray, snaps: FloatArray, k: int
) -> float:
    """The acceleration of phase_state_in alone (the same arithmetic): what the inverses read."""
    clipped = min(max(t, times[0]), times[-1])
    snap = 0.0 if t < times[0] else snaps[k]
    dt = clipped - times[k]
    return states[k, 2] + dt * (states[k, 3] + dt * snap / 2.0)


@numba.njit(cache=True, error_model="numpy")
def phase_state(
    t: float, times: FloatArray, states: FloatArray, snaps: FloatArray
) -> tuple[float, float, float, float, float]:
    """[p, v, a, j, snap] at time t from a table of constant-snap phases, found by bisection.

    Row k of the table is a phase starting at times[k] (non-decreasing) in state
    states[k] = [p, v, a, j] with snap snaps[k]; the last row is the final rest state.
    Before the first start the first state holds, with zero snap; snap is right-continuous.
    Kernels keep the row they found (phase_row) and call phase_state_in.
    """
    return phase_state_in(t, times, states, snaps, bisected_row(t, times))


@numba.njit(cache=True, error_model="numpy")
def _evaluate_into(
    t: FloatArray, times: FloatArray, states: FloatArray, snaps: FloatArray, out: FloatArray
) -> None:
    """out[:, i] = phase_state(t[i]) for a 1-D array of times."""
    for i in range(t.shape[0]):
        out[0, i], out[1, i], out[2, i], out[3, i], out[4, i] = phase_state(
            t[i], times, states, snaps
        )


def evaluate_phase(
    t: ArrayLike, phase_start_times: FloatArray, start_states: FloatArray, snaps: FloatArray
) -> FloatArray:
    """[p, v, a, j, snap] at times t, shape (5, *t.shape): phase_state at every time."""
    t = np.asarray(t, dtype=float)
    out = np.empty((5, t.size))
    _evaluate_into(t.ravel(), phase_start_times, start_states, snaps, out)
    return out.reshape((5, *t.shape))


class _PhaseTableEvaluator:
    """Shared evaluate() of anything that exposes a phase table."""

    phase_table: PhaseTable

    def evaluate(self, t: ArrayLike) -> FloatArray:
        """[position, velocity, acceleration, jerk, snap] at times t, shape (5, *t.shape)."""
        return evaluate_phase(t, *self.phase_table)


def _read_only(starts: FloatArray, states: FloatArray, snaps: FloatArray) -> PhaseTable:
    """A phase table of read-only arrays, so that a cached one cannot be altered."""
    for array in (starts, states, snaps):
        array.setflags(write=False)
    return starts, states, snaps


@dataclass(frozen=True)
class SnapProfile(_PhaseTableEvaluator):
    """One symmetric snap-limited move of `distance` starting at rest at t0.

    v, a, j and s are the peaks the profile reaches (the bounds, or lower where a short move or
    the rounding to samples keeps it below them).
    """

    distance: float
    t0: float
    t_s: float
    t_j: float
    t_a: float
    t_v: float
    v: float
    a: float
    j: float
    s: float

    @property
    def phase_durations(self) -> FloatArray:
        """Durations of the 15 phases in order (zero-length phases included)."""
        accel = [self.t_s, self.t_j, self.t_s, self.t_a, self.t_s, self.t_j, self.t_s]
        return np.array([*accel, self.t_v, *accel])

    @property
    def phase_offsets(self) -> FloatArray:
        """Start times of the 15 phases and the end, relative to t0: the one source of timing."""
        return np.concatenate([[0.0], np.cumsum(self.phase_durations)])

    @property
    def duration(self) -> float:
        """Total duration of the move."""
        return float(self.phase_offsets[-1])

    @property
    def end_time(self) -> float:
        """Absolute time at which the move is back at rest."""
        return self.t0 + self.duration

    @property
    def scan_interval(self) -> tuple[float, float]:
        """(start, end) absolute times of the constant-velocity phase, the scanning interval."""
        start, end = self.t0 + self.phase_offsets[7:9]
        return float(start), float(end)

    @cached_property
    def phase_table(self) -> PhaseTable:
        """(start times, start states [p, v, a, j], snaps) of the 15 phases plus the final rest."""
        durations = self.phase_durations
        snaps = np.append(_PHASE_SIGNS * self.s, 0.0)
        states = np.zeros((durations.size + 1, 4))
        for k, dt in enumerate(durations[:-1]):
            states[k + 1] = np.array(advance_state(*states[k], snaps[k], dt)) * _EXACT_ZEROS[k + 1]
        # The end state is rest at the target by construction; integration matches it to rounding.
        states[-1] = (self.distance, 0.0, 0.0, 0.0)
        starts = self.t0 + self.phase_offsets
        return _read_only(starts, states, snaps)


def _accelerating_time(durations: Sequence[float]) -> float:
    """Duration 4 t_s + 2 t_j + t_a of the acceleration part (phases 1-7)."""
    return 4.0 * durations[0] + 2.0 * durations[1] + durations[2]


def _unit_peaks(durations: Sequence[float]) -> FloatArray:
    """Peak jerk, acceleration, velocity and distance per unit snap for (t_s, t_j, t_a, t_v)."""
    t_s, t_j, t_a, t_v = durations
    acceleration = t_s * (t_s + t_j)
    velocity = acceleration * (2.0 * t_s + t_j + t_a)
    return np.array([t_s, acceleration, velocity, velocity * (_accelerating_time(durations) + t_v)])


def _quadratic_root(p: float, q: float, r: float) -> float:
    """The larger root x of (x + p)(x + q) = r, in a form free of cancellation."""
    return (r - p * q) / ((p + q) / 2.0 + math.sqrt(((p - q) / 2.0) ** 2 + r))


def _cubic_root(t_s: float, c: float) -> float:
    """The root x >= -t_s of (t_s + x)(2 t_s + x)^2 = c, by Newton from the right (convex)."""
    x = math.cbrt(c)
    for _ in range(_NEWTON_ITERATIONS):
        step = ((t_s + x) * (2.0 * t_s + x) ** 2 - c) / ((2.0 * t_s + x) * (4.0 * t_s + 3.0 * x))
        if not step > 0.0:
            break
        x -= step
    return x


def _solve_t_s(s: float, limits: FloatArray, _: Sequence[float]) -> float:
    """Largest t_s with the other durations zero: J = s t_s, A = J t_s, V = 2 A t_s, h = 4 V t_s."""
    j, a, v, h = limits
    return min(j / s, math.sqrt(a / s), math.cbrt(v / (2.0 * s)), (h / (8.0 * s)) ** 0.25)


def _solve_t_j(s: float, limits: FloatArray, durations: Sequence[float]) -> float:
    """Largest t_j given t_s: A = J (t_s + t_j), V = A (2 t_s + t_j), h = 2 V (2 t_s + t_j)."""
    _, a, v, h = limits
    t_s = durations[0]
    jerk = s * t_s
    return min(
        a / jerk - t_s,
        _quadratic_root(t_s, 2.0 * t_s, v / jerk),
        _cubic_root(t_s, h / (2.0 * jerk)),
    )


def _solve_t_a(s: float, limits: FloatArray, durations: Sequence[float]) -> float:
    """Largest t_a given t_s, t_j: with b = 2 t_s + t_j, V = A (b + t_a), h = V (2 b + t_a)."""
    _, _, v, h = limits
    t_s, t_j = durations[:2]
    acceleration = s * t_s * (t_s + t_j)
    b = 2.0 * t_s + t_j
    return min(v / acceleration - b, _quadratic_root(b, 2.0 * b, h / acceleration))


def _solve_t_v(s: float, limits: FloatArray, durations: Sequence[float]) -> float:
    """t_v that completes the distance at the peak velocity V: h = V (4 t_s + 2 t_j + t_a + t_v)."""
    velocity = s * _unit_peaks(durations)[2]
    return limits[3] / velocity - _accelerating_time(durations)


_DURATION_SOLVERS = (_solve_t_s, _solve_t_j, _solve_t_a, _solve_t_v)


def _quantise(duration: float, elapsed: float, Ts: float | None) -> float:
    """The duration rounded up to whole samples if Ts is given, and zero if it is only residue.

    Residue: a duration below _NEGLIGIBLE times the time elapsed before the phase, the rounding
    error of a bound that is already met when the phase is absent. A phase that is not residue
    lasts one sample at least, however short beside Ts (the first, t_s, has no time elapsed
    before it: rounded to none, it left no snap phase and the plan divided by zero).
    """
    if duration <= _NEGLIGIBLE * elapsed:
        return 0.0
    if Ts is None:
        return float(duration)
    return max(1, math.ceil(duration / Ts - _SAMPLE_TOLERANCE)) * Ts


def _check_positive(name: str, value: float) -> float:
    """value as a float, or ValueError naming the argument if it is not positive and finite."""
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return value


def _check_finite(name: str, value: float) -> float:
    """value as a float, or ValueError naming the argument if it is not finite."""
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


def plan_snap_profile(
    distance: float,
    v_max: float,
    a_max: float,
    j_max: float,
    s_max: float,
    t0: float = 0.0,
    Ts: float | None = None,
) -> SnapProfile:
    """The time-optimal symmetric snap-limited move of `distance` within the given bounds.

    With Ts, every phase lasts a whole number of samples and the peaks are lowered to keep the
    bounds and the exact distance (the paper's discrete-time version).
    """
    distance = _check_positive("distance", distance)
    # In the order of _unit_peaks: jerk, acceleration, velocity, distance.
    limits = np.array(
        [
            _check_positive("j_max", j_max),
            _check_positive("a_max", a_max),
            _check_positive("v_max", v_max),
            distance,
        ]
    )
    s = _check_positive("s_max", s_max)
    t0 = _check_finite("t0", t0)
    if Ts is not None:
        Ts = _check_positive("Ts", Ts)
    durations = [0.0, 0.0, 0.0, 0.0]
    for level, solve in enumerate(_DURATION_SOLVERS):
        elapsed = _accelerating_time(durations)
        durations[level] = _quantise(solve(s, limits, durations), elapsed, Ts)
        s = min(s, *(limits / _unit_peaks(durations)).tolist())
    peaks = _unit_peaks(durations)
    s = distance / float(peaks[3])  # distance exact: lowers s only by the last rounding
    j, a, v, _ = (s * peaks).tolist()
    return SnapProfile(distance, t0, *durations, v=v, a=a, j=j, s=s)


@dataclass(frozen=True)
class ScanSequence(_PhaseTableEvaluator):
    """Back-and-forth moves: profile k runs forward for even k and backward for odd k."""

    profiles: tuple[SnapProfile, ...]

    @property
    def directions(self) -> FloatArray:
        """+1 for the forward moves, -1 for the backward ones."""
        return np.where(np.arange(len(self.profiles)) % 2 == 0, 1.0, -1.0)

    @property
    def end_time(self) -> float:
        """Absolute time at which the last move is back at rest."""
        return self.profiles[-1].end_time

    @property
    def scan_intervals(self) -> list[tuple[float, float]]:
        """(start, end) absolute times of the constant-velocity phase of every move."""
        return [profile.scan_interval for profile in self.profiles]

    @cached_property
    def phase_table(self) -> PhaseTable:
        """The moves' phase tables in sequence, mirrored for the backward moves and offset.

        Each move's final rest row is the dwell phase up to the next move's start.
        """
        tables = [profile.phase_table for profile in self.profiles]
        distances = np.array([profile.distance for profile in self.profiles])
        offsets = np.concatenate([[0.0], np.cumsum(self.directions * distances)[:-1]])
        states = [
            sign * table[1] + [offset, 0.0, 0.0, 0.0]
            for sign, offset, table in zip(self.directions, offsets, tables, strict=True)
        ]
        snaps = [sign * table[2] for sign, table in zip(self.directions, tables, strict=True)]
        starts = np.concatenate([table[0] for table in tables])
        return _read_only(starts, np.concatenate(states), np.concatenate(snaps))


def plan_scan_sequence(
    distance: float,
    v_max: float,
    a_max: float,
    j_max: float,
    s_max: float,
    n_moves: int,
    dwell: float,
    t0: float = 0.0,
    Ts: float | None = None,
) -> ScanSequence:
    """n_moves alternating moves of +distance and -distance, each after a dwell at rest.

    Every move is the same plan_snap_profile; each starts `dwell` after the previous one ends.
    """
    if isinstance(n_moves, bool) or not isinstance(n_moves, int | np.integer) or n_moves < 1:
        raise ValueError(f"n_moves must be a positive integer, got {n_moves!r}")
    dwell = _check_finite("dwell", dwell)
    if dwell < 0.0:
        raise ValueError(f"dwell must be non-negative, got {dwell!r}")
    moves = [plan_snap_profile(distance, v_max, a_max, j_max, s_max, t0=t0, Ts=Ts)]
    while len(moves) < n_moves:
        moves.append(replace(moves[-1], t0=moves[-1].end_time + dwell))
    return ScanSequence(tuple(moves))
