"""A built diagram (System: validated, scheduled, compiled, immutable) and its Simulator.

The System is the description; a Simulator holds the numbers of one run (signals, states,
parameter arrays) and advances in chunks, so one System serves any number of runs:

    sim = system.simulator()
    sim.advance(1000)               # or sim.advance_to(0.1)
    sim.signal("plant.y"); sim.state("plant")
    sim.set_param("fb.gain", 2.0)   # same shape: no rebuild, no recompile
    sim.advance_to(0.2)
    results = sim.results()
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import importlib.metadata
import math
import platform
import time
import warnings
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

from . import sampling
from .block import Block
from .codegen import generate_source, skipped_outputs
from .errors import BuildError, LtvffError, SimulationError
from .flatten import flatten
from .layout import (
    BlockLayout,
    Layout,
    bind_block,
    check_same_structure,
    lay_out,
    prepare_block,
    rebind,
)
from .linearize import LiftedMap, LinearModel, lifted, linearize
from .loggers import Logger, default_progress
from .loop_cache import load_loop
from .memory import FLOAT_BYTES, require
from .results import Results
from .schedule import output_calls
from .wiring import FlatDiagram, Wiring

if TYPE_CHECKING:
    from .diagram import Diagram

DEFAULT_CHUNK = 4096


def _check_sample_time(Ts: Any) -> float:
    if isinstance(Ts, bool) or not isinstance(Ts, int | float | np.floating | np.integer):
        raise BuildError(f"the sample time must be a positive number of seconds, got {Ts!r}", "Ts")
    if not (math.isfinite(Ts) and Ts > 0):
        raise BuildError(f"the sample time must be a positive number of seconds, got {Ts!r}", "Ts")
    return float(Ts)


def _check_mode(mode: Any) -> str:
    if mode not in ("compiled", "python"):
        raise BuildError(f"mode must be 'compiled' or 'python', got {mode!r}", "mode")
    return str(mode)


@functools.cache
def versions() -> dict[str, str]:
    """Versions of Python and the packages that decide the numbers."""
    found = {"python": platform.python_version()}
    for package in ("ltvff", "numpy", "scipy", "numba"):
        try:
            found[package] = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            found[package] = "not installed"
    return found


class System:
    """A validated, scheduled and compiled diagram at base sample time Ts; immutable.

    `spec` is the spec data the diagram was read from or written as, for the results'
    metadata (None when it has none). Public attributes are read-only: `layout` (the bound
    blocks and where their numbers live), `calls` (the output kernels' order, as indices of
    layout.block_layouts), `source` and `loop` (the generated loop and its chunk function).
    """

    def __init__(
        self,
        diagram: Diagram | FlatDiagram,
        Ts: float,
        mode: str = "compiled",
        log: Sequence[str] | None = None,
        spec: dict[str, Any] | None = None,
        t_end: float | None = None,
    ) -> None:
        started = time.perf_counter()
        self.Ts = _check_sample_time(Ts)
        self.mode = _check_mode(mode)
        self.name = diagram.name
        self.spec = spec
        flat = diagram if isinstance(diagram, FlatDiagram) else flatten(diagram)
        calls = output_calls(flat)
        self.t_end = t_end
        with _recording_warnings() as caught:
            self.layout: Layout = lay_out(flat, self.Ts, t_end)
        self.build_warnings: tuple[warnings.WarningMessage, ...] = tuple(caught)
        self.blocks: Mapping[str, Block] = self.layout.blocks
        self.signals: Mapping[str, slice] = self.layout.signals
        self.states: Mapping[str, slice] = self.layout.states
        index = {b.path: i for i, b in enumerate(self.layout.block_layouts)}
        self.calls: tuple[int, ...] = tuple(index[path] for path in calls)
        self._generate_loop(log)
        self.build_s = time.perf_counter() - started
        self._warnings_of: dict[tuple[str, ...], Counter[tuple[type, str]]] = {}
        self.compile_s = 0.0
        if mode == "compiled":
            self._compile_now()

    def _generate_loop(self, log: Sequence[str] | None) -> None:
        """The signals logged (`log` as sim.log names them; None: every output) and the loop
        that computes what a block reads or the log records, loaded in the system's mode."""
        self.logged: tuple[str, ...] = tuple(self._resolve_log(log))
        if self.t_end is not None:
            self.require_log_memory(self.samples_for(self.t_end), "sim.t_end")
        logged = [(self.signals[name].start, self.signals[name].stop) for name in self.logged]
        self.source = generate_source(
            self.layout.block_layouts,
            self.calls,
            self.layout.n_signals,
            self.layout.x0.shape[0],
            logged,
        )
        self.skipped: frozenset[str] = skipped_outputs(self.layout.block_layouts, logged)
        self.loop, self.digest, self.loop_reused = load_loop(
            self.source, self.layout.block_layouts, self.mode == "python", self.name
        )

    def logging(self, log: Sequence[str], mode: str = "compiled") -> System:
        """This system logging only `log` (names as sim.log takes them), its bound blocks and
        their arrays shared, its loop generated for that log in `mode`: the outputs that no
        block reads and `log` leaves out are not computed (a sweep logs what it measures)."""
        started = time.perf_counter()
        derived = copy.copy(self)
        derived.mode = _check_mode(mode)
        derived._generate_loop(log)
        derived._warnings_of = {}
        derived.build_s = self.build_s + time.perf_counter() - started
        derived.compile_s = 0.0
        if mode == "compiled":
            derived._compile_now()
        return derived

    def compiled(self) -> System:
        """This system with its loop compiled (or loaded from the cache): itself when it is;
        for a system built with mode="python" (checked without a compile), a copy sharing its
        layout, as a compiled build of the same diagram gives it."""
        if self.mode == "compiled":
            return self
        started = time.perf_counter()
        derived = copy.copy(self)
        derived.mode = "compiled"
        derived.loop, derived.digest, derived.loop_reused = load_loop(
            self.source, self.layout.block_layouts, False, self.name
        )
        derived._warnings_of = {}
        derived.build_s = self.build_s + time.perf_counter() - started
        derived._compile_now()
        return derived

    def _compile_now(self) -> None:
        """Compile the loop (or load it from the cache) now, not in the first run: compile_s."""
        compiling = time.perf_counter()
        self.simulator().advance(0)
        self.compile_s = time.perf_counter() - compiling

    def skipped_signal(self, name: str) -> bool:
        """Whether signal `name` (an output or an exported alias of one) is an optional output
        the loop skips (see Block.optional_outputs)."""
        where = self.signals[name]
        return any(self.signals[skipped] == where for skipped in self.skipped)

    def source_of(self, path: str, port: str) -> str:
        """The output 'block.port' that drives input `port` of leaf block `path`."""
        if (path, port) not in self.layout.flat.sources:
            raise BuildError(f"no input {port!r} of a block {path!r} in this system", path)
        return ".".join(self.layout.flat.sources[(path, port)])

    def wiring(self, path: str) -> Wiring:
        """What block `path` may look at in this diagram (its drivers, Ts, t_end)."""
        return Wiring(self.layout.flat, path, self.Ts, self.t_end)

    def with_values(self, values: Mapping[str, Any], spec: dict[str, Any] | None = None) -> System:
        """This system with parameters 'block.param' set to `values`, as a rebuild of the
        changed diagram gives it, its compiled loop shared: the blocks bound again, their
        kernel arrays and initial state derived again, the build's warnings emitted again, and
        `spec` (the data these values come from) in the results' metadata.

        Bound again are the changed blocks, the blocks they drive whose bind is their own, and
        the blocks whose bind returned a new block (it holds what it read, as a feedforward
        holds its setpoint); a block whose bind returned itself (its arrays are its own) keeps
        the checks and warnings of its build: a PID's loop check is not run again when only the
        feedforward changes. A structural parameter, the rate, or a value that changes a
        block's ports, state, kernels or array shapes is refused (BuildError): rebuild for it.
        """
        started = time.perf_counter()
        declared = dict(self.layout.flat.blocks)
        changed = _changed_blocks(declared, values)
        declared.update(changed)
        paths = self._bound_again(changed)
        kept = self._warnings_without(paths)
        _emit(kept)
        with _recording_warnings() as caught:
            derived = self._rederived(declared, paths, _first_keys(values))
        derived.build_warnings = (*kept, *caught)
        derived.spec = spec
        derived.build_s = time.perf_counter() - started
        return derived

    def _bound_again(self, changed: Mapping[str, Block]) -> tuple[str, ...]:
        """The blocks `with_values` binds again when `changed` replace theirs (layout order)."""
        layout = self.layout
        driven = {
            path for (path, _), (source, _) in layout.flat.sources.items() if source in changed
        }

        def again(path: str) -> bool:
            if path in changed:
                return True
            if type(layout.flat.blocks[path]).bind is Block.bind:
                return False  # it reads nothing but its own values
            return path in driven or layout.blocks[path] is not layout.flat.blocks[path]

        return tuple(b.path for b in layout.block_layouts if again(b.path))

    def _rederived(
        self, declared: dict[str, Block], paths: Sequence[str], keys: Mapping[str, str]
    ) -> System:
        """A copy of this system with the blocks at `paths` of `declared` bound and prepared
        again; a BuildError keyed by the block's key in `keys` (else its path) if one of them
        would change the structure the loop was compiled for."""
        layout = self.layout
        flat = dataclasses.replace(layout.flat, blocks=declared)
        bound = dict(layout.blocks)
        arrays = list(layout.kernel_arrays)
        x0 = layout.x0.copy()
        index = {b.path: b for b in layout.block_layouts}
        for path in paths:
            block_layout = index[path]
            bound[path] = bind_block(flat, path, self.Ts, self.t_end)
            prepared, kernels, state = prepare_block(path, bound[path], self.Ts)
            key = keys.get(path, path)
            check_same_structure(layout, block_layout, bound[path], prepared, key)
            _check_same_kernels(layout.blocks[path], bound[path], block_layout, kernels, key)
            for slot, array in zip(block_layout.param_slots, prepared.values(), strict=True):
                arrays[slot] = array
            x0[slice(*block_layout.state)] = state
        derived = copy.copy(self)
        derived.layout = dataclasses.replace(
            layout,
            flat=flat,
            blocks=MappingProxyType(bound),
            kernel_arrays=tuple(arrays),
            x0=x0,
        )
        derived.blocks = derived.layout.blocks
        derived.loop_reused = True
        derived.compile_s = 0.0
        derived._warnings_of = {}
        return derived

    def _warnings_without(self, paths: tuple[str, ...]) -> list[warnings.WarningMessage]:
        """The build's warnings less those of binding and preparing the blocks at `paths`
        (found by doing it again, once per set of paths)."""
        if paths not in self._warnings_of:
            with warnings.catch_warnings(record=True) as caught:
                self._rederived(dict(self.layout.flat.blocks), paths, {})
            self._warnings_of[paths] = Counter(_warning_key(w) for w in caught)
        theirs = Counter(self._warnings_of[paths])
        kept = []
        for found in self.build_warnings:
            if theirs[_warning_key(found)] > 0:
                theirs[_warning_key(found)] -= 1
            else:
                kept.append(found)
        return kept

    def require_log_memory(self, samples: int, key: str) -> None:
        """Refuse a run whose logged signals would not fit in memory, naming `key`."""
        width = sum(self.signals[name].stop - self.signals[name].start for name in self.logged)
        require(
            float(samples) * width * FLOAT_BYTES,
            key,
            f"logging {width} values at each of {samples:.4g} samples (t_end / Ts = "
            f"{samples:.4g}; log fewer signals with sim.log, or run shorter)",
        )

    def _resolve_log(self, log: Sequence[str] | None) -> list[str]:
        leaf_outputs = self.layout.leaf_outputs()
        if log is None:
            return leaf_outputs
        chosen: list[str] = []
        for name in log:
            if name in self.signals:
                matches = [name]
            else:
                matches = [s for s in leaf_outputs if s.startswith(f"{name}.")]
            if not matches:
                raise BuildError(
                    f"cannot log {name!r}: no such signal or block; signals: "
                    + ", ".join(self.signals),
                    "log",
                )
            chosen += [m for m in matches if m not in chosen]
        return chosen

    # --- running ----------------------------------------------------------------------------

    def samples_for(self, t_end: float) -> int:
        """Number of samples of a run of t_end > 0 seconds: those k >= 0 with k Ts < t_end, a
        t_end within a relative 1e-9 of a multiple of Ts counting as that multiple."""
        return sampling.samples_for(t_end, self.Ts)

    def simulator(self, chunk: int = DEFAULT_CHUNK, loggers: Iterable[Logger] = ()) -> Simulator:
        """A fresh simulation of this system at t = 0; `loggers` record every advance of it
        (one recording of a session) until `close()`."""
        return Simulator(self, chunk, loggers=loggers)

    def run(
        self,
        t_end: float | None = None,
        samples: int | None = None,
        loggers: Iterable[Logger] = (),
        progress: bool | None = None,
        keep: bool = True,
        chunk: int = DEFAULT_CHUNK,
    ) -> Results:
        """Run from t = 0 for `samples`, or the samples_for(t_end) of the run up to `t_end`
        (given, else the system's own), and return the results.

        keep=False hands chunks to the loggers only, for runs too long to hold in memory.
        """
        if samples is not None and t_end is not None:
            raise BuildError("give t_end or samples, not both", "samples")
        if samples is None:
            if t_end is None and self.t_end is None:
                raise BuildError("give t_end or samples (this system has no t_end)", "t_end")
            samples = self.samples_for(self.t_end if t_end is None else t_end)
        sim = Simulator(self, chunk, keep=keep)
        sim.advance(samples, loggers=[*loggers, *default_progress(progress)])
        return sim.results()

    def linearize(
        self,
        inputs: str | Sequence[str],
        outputs: str | Sequence[str],
        t: float = 0.0,
        states: str = "connecting",
        step: float | None = None,
    ) -> LinearModel:
        """The sampled state-space model (dt = Ts) from `inputs` (input ports, or signals to
        which a perturbation is added) to the signals `outputs`, frozen at time t of the run
        from t = 0; see blocks.linearize."""
        return linearize(self, inputs, outputs, t, states, step)

    def lifted(
        self,
        input: str,
        output: str,
        t_end: float | None = None,
        step: float | None = None,
        compiled: bool | None = None,
    ) -> LiftedMap:
        """The lifted map y = y0 + J u of the run up to t_end from a perturbation u of `input`
        along the run to `output`; see blocks.linearize."""
        return lifted(self, input, output, t_end, step, compiled)

    def metadata(self) -> dict[str, Any]:
        """What Results carry besides the arrays."""
        return {
            "system": self.name,
            "Ts": self.Ts,
            "mode": self.mode,
            "spec": self.spec,
            "versions": versions(),
            "digest": self.digest,
            "timing": {"build_s": self.build_s, "compile_s": self.compile_s},
        }


class Simulator:
    """The numbers of one run of a System: signals, states, parameters, the sample reached."""

    def __init__(
        self,
        system: System,
        chunk: int = DEFAULT_CHUNK,
        keep: bool = True,
        loggers: Iterable[Logger] = (),
    ) -> None:
        if not (isinstance(chunk, int) and chunk > 0):
            raise BuildError(f"chunk must be a positive integer, got {chunk!r}", "chunk")
        self.system = system
        self.chunk = chunk
        self.keep = keep
        self.k = 0
        self.run_s = 0.0
        self._sig = np.zeros(max(system.layout.n_signals, 1))
        self._state = system.layout.x0.copy()
        memos = system.layout.memo_slots  # shared by every run (Block.memo_params)
        self._params = tuple(
            a if slot in memos else a.copy() for slot, a in enumerate(system.layout.kernel_arrays)
        )
        self._log_slices = [system.signals[name] for name in system.logged]
        width = sum(s.stop - s.start for s in self._log_slices)
        self._log_buffer = np.zeros((0 if keep else chunk, width))
        self._store = np.zeros((0, width))  # everything logged so far, when keep
        self._failed: SimulationError | None = None
        self._blocks = dict(system.layout.flat.blocks)  # as declared, with set_param's changes
        self._session = list(loggers)  # started at the first advance, finished by close()
        self._session_started: list[Logger] = []

    @property
    def time(self) -> float:
        """Time of the next sample to compute."""
        return self.k * self.system.Ts

    def advance(self, samples: int, loggers: Iterable[Logger] = ()) -> None:
        """Compute the next `samples` samples, handing each chunk to the loggers of this call
        (started and finished around it) and to the simulator's own (see close())."""
        if self._failed is not None:
            raise self._failed
        if not (isinstance(samples, int | np.integer) and samples >= 0):
            raise BuildError(f"samples must be a non-negative integer, got {samples!r}")
        self._start_session()
        started: list[Logger] = []
        try:
            for logger in loggers:
                logger.start(self.system, int(samples))
                started.append(logger)
            self._advance(int(samples), [*self._session_started, *started])
        except SimulationError:
            self.close()  # nothing more can come: the session's recordings are complete
            raise
        finally:
            for logger in started:
                logger.finish()

    def _start_session(self) -> None:
        """Start the simulator's own loggers once, before its first chunk (samples unknown: 0)."""
        while self._session:
            logger = self._session.pop(0)
            logger.start(self.system, 0)
            self._session_started.append(logger)

    def close(self) -> None:
        """Finish the simulator's own loggers (a recording of every advance is complete);
        closing twice does nothing."""
        started, self._session_started, self._session = self._session_started, [], []
        for logger in started:
            logger.finish()

    def __enter__(self) -> Simulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def advance_to(self, t: float, loggers: Iterable[Logger] = ()) -> None:
        """Compute every sample before time `t` not computed yet: the first
        samples_before(t) of the run (k Ts < t, a t within a relative 1e-9 of a multiple of
        Ts counting as that multiple), as System.run(t_end=t) does."""
        target = sampling.samples_before(t, self.system.Ts)
        self.advance(max(target - self.k, 0), loggers)

    def _advance(self, samples: int, loggers: list[Logger]) -> None:
        self._reserve(samples)
        if samples == 0:  # still call once: compiles (or loads) the loop
            self._chunk(0, strict=False)
        remaining = samples
        while remaining > 0:
            n = min(remaining, self.chunk)
            saved = self._sig.copy(), self._state.copy()
            status, i = self._chunk(n, strict=False)
            if status == 3:
                # a NaN/Inf arose in this chunk: redo it checking every sample, to say where
                self._sig[:], self._state[:] = saved
                status, i = self._chunk(n, strict=True)
            done = i + 1 if status == 2 else (i if status == 1 else n)
            self._deliver(done, loggers)
            self.k += done
            remaining -= n
            if status:
                self._failed = self._numerical_error(status, self.k - (status == 2))
                raise self._failed

    def _reserve(self, samples: int) -> None:
        """Room in the results store for `samples` more samples (one allocation per run)."""
        rows = self._store.shape[0]
        if self.keep and self.k + samples > rows:
            self.system.require_log_memory(self.k + samples, "samples")
            grown = np.empty((max(self.k + samples, 2 * rows), self._store.shape[1]))
            grown[: self.k] = self._store[: self.k]
            self._store = grown

    def _log_target(self, n: int) -> np.ndarray:
        return self._store[self.k : self.k + n] if self.keep else self._log_buffer[:n]

    def _chunk(self, n: int, strict: bool) -> tuple[int, int]:
        """Run the compiled loop over the next n samples: (status, index) as codegen says."""
        started = time.perf_counter()
        try:
            return self.system.loop(
                self.k, n, self.system.Ts, self._sig, self._state, self._params,
                self._log_target(n), strict,
            )  # fmt: skip
        except ArithmeticError as exc:  # a kernel jitted without error_model="numpy"
            self._failed = SimulationError(
                f"a kernel raised {type(exc).__name__} ({exc}) in samples {self.k} to "
                f"{self.k + n - 1}; decorate kernels with @blocks.kernel to get the exact "
                "sample and port",
                results=self.results(),
            )
            raise self._failed from None
        finally:
            self.run_s += time.perf_counter() - started

    def _deliver(self, done: int, loggers: list[Logger]) -> None:
        if done == 0 or not loggers:
            return
        block = self._log_target(done) if self.keep else self._log_buffer[:done].copy()
        block = block.view()
        block.setflags(write=False)  # loggers read; the results store must stay intact
        t = np.arange(self.k, self.k + done) * self.system.Ts
        signals = self._split(block)
        for logger in loggers:
            logger.chunk(t, signals)

    def _split(self, block: np.ndarray) -> dict[str, np.ndarray]:
        signals, column = {}, 0
        for name, s in zip(self.system.logged, self._log_slices, strict=True):
            width = s.stop - s.start
            part = block[:, column : column + width]
            signals[name] = part[:, 0] if width == 1 else part
            column += width
        return signals

    def _numerical_error(self, status: int, k: int) -> SimulationError:
        where = f"at sample {k} (t = {k * self.system.Ts:.6g} s)"
        culprit = self._first_non_finite(status)
        message = (
            f"non-finite {culprit} {where}; the {self.k} samples before it are kept "
            f"in the error's results"
        )
        return SimulationError(message, culprit.split(" ")[-1], results=self.results())

    def _first_non_finite(self, status: int) -> str:
        system = self.system
        if status == 1:
            for i in dict.fromkeys(system.calls):
                block = system.layout.block_layouts[i]
                for port, a, b in block.outputs:
                    if not np.all(np.isfinite(self._sig[a:b])):
                        return f"output {block.path}.{port}"
        for path, s in system.states.items():
            if not np.all(np.isfinite(self._state[s])):
                return f"state of block {path}"
        return "value"

    # --- inspecting and changing --------------------------------------------------------------

    def signal(self, name: str) -> np.ndarray:
        """The value of output 'block.port' at the last computed sample."""
        if name not in self.system.signals:
            raise BuildError(f"no signal {name!r}; signals: {', '.join(self.system.signals)}")
        if self.system.skipped_signal(name):
            raise BuildError(
                f"signal {name!r} is not computed: no block reads it and it is not logged "
                "(log it, sim.log, to have it computed)",
                name,
            )
        return self._sig[self.system.signals[name]].copy()

    def buffers(self) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
        """Copies of the signal vector, the state vector and the kernel arrays now, for code
        that runs the system's samples its own way (blocks.linearize)."""
        return self._sig.copy(), self._state.copy(), tuple(a.copy() for a in self._params)

    def state(self, block: str) -> np.ndarray:
        """The state vector of `block` now (after the last update)."""
        if block not in self.system.states:
            valid = ", ".join(self.system.states) or "none"
            raise BuildError(f"no block with state named {block!r}; blocks with state: {valid}")
        return self._state[self.system.states[block]].copy()

    def set_param(self, name: str, value: Any) -> None:
        """Change parameter 'block.param' for the samples to come (same shape: no recompiling).

        Blocks that look at their drivers when bound (feedforward reading its setpoint and
        POI) are bound again, so that they follow the change; all or nothing is changed. A
        structural parameter (see Param.structural) or the rate is refused: rebuild for it."""
        changed = _changed_blocks(self._blocks, {name: value})
        path = next(iter(changed))
        blocks = {**self._blocks, **changed}
        params, memos = list(self._params), self.system.layout.memo_slots
        for slot, new in rebind(self.system.layout, blocks, path, name):
            if slot in memos:
                params[slot] = new  # shared, and possibly of another shape: replaced
            else:
                params[slot][...] = new
        self._params = tuple(params)
        self._blocks = blocks

    def results(self) -> Results:
        """Everything logged so far, with metadata and timings."""
        columns = self._store[: self.k] if self.keep else self._store[:0]
        meta = self.system.metadata()
        meta["timing"]["run_s"] = self.run_s
        meta["samples"] = int(columns.shape[0])
        return Results(np.arange(columns.shape[0]) * self.system.Ts, self._split(columns), meta)


def _refuse_structural(block: Block, param: str, name: str) -> None:
    """A BuildError keyed `name` when parameter `param` of `block` sizes what the compiled
    loop holds (its ports, state or kernels; the rate sets when the block runs)."""
    declared = block.declared_params().get(param)
    if param == "rate" or (declared is not None and declared.structural):
        raise BuildError(
            f"parameter {param!r} is structural (it changes the block's ports/state/kernels): "
            "rebuild the diagram",
            name,
        )


def _changed_blocks(declared: Mapping[str, Block], values: Mapping[str, Any]) -> dict[str, Block]:
    """The blocks of `declared` with `values` ('block.param') set, by path; a BuildError keyed
    by the value's name for an unknown block, a structural parameter or a refused value."""
    grouped: dict[str, dict[str, Any]] = {}
    for name, value in values.items():
        path, _, param = name.rpartition(".")
        if path not in declared:
            raise BuildError(f"no block {path!r}; blocks: {', '.join(declared)}", name)
        _refuse_structural(declared[path], param, name)
        grouped.setdefault(path, {})[param] = value
    changed = {}
    for path, params in grouped.items():
        try:
            changed[path] = declared[path].with_values(**params)
        except LtvffError as exc:
            raise exc.at(path) from None
    return changed


def _first_keys(values: Mapping[str, Any]) -> dict[str, str]:
    """The first name 'block.param' of `values` of each block, by block."""
    keys: dict[str, str] = {}
    for name in values:
        keys.setdefault(name.rpartition(".")[0], name)
    return keys


def _check_same_kernels(
    built: Block,
    bound: Block,
    block_layout: BlockLayout,
    kernels: tuple[Callable[..., None], Callable[..., None] | None],
    key: str,
) -> None:
    """A BuildError keyed `key` unless the rebound block has the kernels the loop was compiled
    with and the direct feedthrough it was scheduled with."""
    compiled = (block_layout.output_kernel, block_layout.update_kernel)
    if kernels != compiled or bound.direct_feedthrough() != built.direct_feedthrough():
        raise BuildError(
            "this change alters the block's kernels or feedthrough: rebuild the diagram", key
        )


@contextmanager
def _recording_warnings() -> Iterator[list[warnings.WarningMessage]]:
    """The warnings raised inside (under the filters in force), kept in the list it gives
    and shown as they would have been once it ends."""
    with warnings.catch_warnings(record=True) as caught:
        try:
            yield caught
        finally:
            shown = list(caught)
    for found in shown:
        warnings.showwarning(found.message, found.category, found.filename, found.lineno)


def _warning_key(found: warnings.WarningMessage) -> tuple[type, str]:
    return found.category, str(found.message)


def _emit(found: Iterable[warnings.WarningMessage]) -> None:
    """Warn again, through the filters in force, with each warning's own place."""
    for warning in found:
        warnings.warn_explicit(warning.message, warning.category, warning.filename, warning.lineno)
