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

import functools
import importlib.metadata
import math
import platform
import time
from collections.abc import Iterable, Mapping, Sequence
from types import MappingProxyType
from typing import Any

import numpy as np

from . import sampling
from .block import Block, refused_as_build_error
from .codegen import BlockLayout, generate_source, load_loop
from .diagram import Diagram
from .errors import BuildError, LtvffError, SimulationError
from .memory import FLOAT_BYTES, require
from .progress import Logger, default_progress
from .results import Results
from .schedule import flatten, output_calls
from .wiring import FlatDiagram, Wiring

DEFAULT_CHUNK = 4096
MAX_VALUES = 2**27  # per state vector or port: 1 GiB of float64


def _check_sample_time(Ts: Any) -> float:
    if isinstance(Ts, bool) or not isinstance(Ts, int | float | np.floating | np.integer):
        raise BuildError(f"the sample time must be a positive number of seconds, got {Ts!r}", "Ts")
    if not (math.isfinite(Ts) and Ts > 0):
        raise BuildError(f"the sample time must be a positive number of seconds, got {Ts!r}", "Ts")
    return float(Ts)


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


def _spec_of(diagram: Diagram, Ts: float, log: Sequence[str] | None) -> dict[str, Any] | None:
    """The spec of a Python-built diagram for the results' metadata, when it has one."""
    from .spec import diagram_to_spec

    try:
        return diagram_to_spec(diagram, Ts, log=list(log) if log is not None else None).data
    except LtvffError:
        return None  # e.g. an unregistered block type: the metadata says so by None


class System:
    """A validated, scheduled and compiled diagram at base sample time Ts; immutable."""

    def __init__(
        self,
        diagram: Diagram,
        Ts: float,
        mode: str = "compiled",
        log: Sequence[str] | None = None,
        spec: dict[str, Any] | None = None,
        t_end: float | None = None,
    ) -> None:
        started = time.perf_counter()
        self.Ts = _check_sample_time(Ts)
        if mode not in ("compiled", "python"):
            raise BuildError(f"mode must be 'compiled' or 'python', got {mode!r}", "mode")
        self.mode = mode
        self.name = diagram.name
        self.spec = spec if spec is not None else _spec_of(diagram, Ts, log)
        flat = flatten(diagram)
        calls = output_calls(flat)
        self._flat = flat
        self.t_end = t_end
        self.blocks: Mapping[str, Block] = MappingProxyType(
            {path: self._bind(path, block) for path, block in flat.blocks.items()}
        )
        self._layouts, self._params, self._x0 = self._lay_out(flat)
        self.signals: Mapping[str, slice] = MappingProxyType(self._signal_slices())
        self.states: Mapping[str, slice] = MappingProxyType(
            {b.path: slice(*b.state) for b in self._layouts if b.state[1] > b.state[0]}
        )
        self.logged: tuple[str, ...] = tuple(self._resolve_log(log))
        if t_end is not None:
            self._require_log_memory(self.samples_for(t_end), "sim.t_end")
        index = {b.path: i for i, b in enumerate(self._layouts)}
        self._calls = [index[path] for path in calls]
        n_sig = max((b for _, a, b in self._all_outputs()), default=0)
        logged = [(self.signals[name].start, self.signals[name].stop) for name in self.logged]
        self.source = generate_source(self._layouts, self._calls, n_sig, self._x0.shape[0], logged)
        self._n_sig = n_sig
        self._run_chunk, self.digest, self.loop_reused = load_loop(
            self.source, self._layouts, mode == "python"
        )
        self.build_s = time.perf_counter() - started
        compiling = time.perf_counter()
        self.simulator().advance(0)  # compile now (or load from cache), not in the first run
        self.compile_s = time.perf_counter() - compiling

    def _bind(self, path: str, block: Block) -> Block:
        try:
            with refused_as_build_error("its inputs and the run"):
                bound = block.bind(self.wiring(path))
        except LtvffError as exc:
            raise exc.at(path) from None
        if not isinstance(bound, type(block)):
            raise BuildError(f"bind() must return a {type(block).__name__}, got {bound!r}", path)
        return bound

    def source_of(self, path: str, port: str) -> str:
        """The output 'block.port' that drives input `port` of leaf block `path`."""
        if (path, port) not in self._flat.sources:
            raise BuildError(f"no input {port!r} of a block {path!r} in this system", path)
        return ".".join(self._flat.sources[(path, port)])

    def wiring(self, path: str) -> Wiring:
        """What block `path` may look at in this diagram (its drivers, Ts, t_end)."""
        return Wiring(self._flat, path, self.Ts, self.t_end)

    # --- layout -----------------------------------------------------------------------------

    def _require_layout_memory(self) -> None:
        """Refuse, naming the largest block, signals and states beyond the memory limit (a
        simulator holds three copies of each: its own, the start of a chunk, the initial one)."""
        sizes = {
            path: block.n_states() + sum(block.output_widths().values())
            for path, block in self.blocks.items()
        }
        total = 3 * FLOAT_BYTES * sum(sizes.values())
        largest = max(sizes, key=sizes.__getitem__, default="")
        require(total, largest, f"the signals and states of {len(sizes)} blocks")

    def _require_log_memory(self, samples: int, key: str) -> None:
        """Refuse a run whose logged signals would not fit in memory, naming `key`."""
        width = sum(self.signals[name].stop - self.signals[name].start for name in self.logged)
        require(
            float(samples) * width * FLOAT_BYTES,
            key,
            f"logging {width} values at each of {samples:.4g} samples (t_end / Ts = "
            f"{samples:.4g}; log fewer signals with sim.log, or run shorter)",
        )

    def _lay_out(self, flat: FlatDiagram) -> tuple[list[BlockLayout], list[np.ndarray], np.ndarray]:
        self._require_layout_memory()
        out_offset: dict[tuple[str, str], tuple[int, int]] = {}
        position = 0
        for path, block in self.blocks.items():
            for port, width in block.output_widths().items():
                out_offset[(path, port)] = (position, position + width)
                position += width
        layouts, params, states = [], [], []
        state_position = 0
        for path, block in self.blocks.items():
            sizes = {"state": block.n_states(), **block.output_widths(), **block.input_widths()}
            for what, size in sizes.items():
                if size > MAX_VALUES:
                    raise BuildError(
                        f"{what} of {size} values is beyond the engine's limit of {MAX_VALUES}",
                        path,
                    )
            try:
                with refused_as_build_error(f"its arrays at dt = {block.rate * self.Ts:g} s"):
                    arrays = block.kernel_params(block.rate * self.Ts)
                    output_kernel, update_kernel = block.kernels()
                    x0 = np.asarray(block.initial_state(), dtype=np.float64).ravel()
            except LtvffError as exc:
                raise exc.at(path) from None
            if x0.shape[0] != block.n_states():
                raise BuildError(
                    f"initial state has {x0.shape[0]} entries, the block "
                    f"declares {block.n_states()}",
                    path,
                )
            slots = tuple(range(len(params), len(params) + len(arrays)))
            params += list(arrays.values())
            layouts.append(
                BlockLayout(
                    path=path,
                    rate=block.rate,
                    param_names=tuple(arrays),
                    param_slots=slots,
                    inputs=tuple(
                        (p, *out_offset[flat.sources[(path, p)]]) for p in block.input_widths()
                    ),
                    outputs=tuple((p, *out_offset[(path, p)]) for p in block.output_widths()),
                    state=(state_position, state_position + x0.shape[0]),
                    output_kernel=output_kernel,
                    update_kernel=update_kernel,
                )
            )
            states.append(x0)
            state_position += x0.shape[0]
        x0_all = np.concatenate(states) if states else np.zeros(0)
        return layouts, params, x0_all

    def _all_outputs(self) -> Iterable[tuple[str, int, int]]:
        for block in self._layouts:
            for port, a, b in block.outputs:
                yield f"{block.path}.{port}", a, b

    def _signal_slices(self) -> dict[str, slice]:
        found = {name: slice(a, b) for name, a, b in self._all_outputs()}
        for alias, (path, port) in self._flat.aliases.items():
            found.setdefault(alias, found[f"{path}.{port}"])
        return found

    def _resolve_log(self, log: Sequence[str] | None) -> list[str]:
        leaf_outputs = [name for name, _, _ in self._all_outputs()]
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

    def metadata(self) -> dict[str, Any]:
        """What Results carry besides the arrays."""
        return {
            "system": self.name,
            "Ts": self.Ts,
            "mode": self.mode,
            "spec": self.spec,
            "versions": versions(),
            "digest": self.digest,
            "timing": {"build_s": self.build_s, "compile_s": getattr(self, "compile_s", 0.0)},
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
        self._sig = np.zeros(max(system._n_sig, 1))
        self._state = system._x0.copy()
        self._params = tuple(a.copy() for a in system._params)
        self._log_slices = [system.signals[name] for name in system.logged]
        width = sum(s.stop - s.start for s in self._log_slices)
        self._log_buffer = np.zeros((0 if keep else chunk, width))
        self._store = np.zeros((0, width))  # everything logged so far, when keep
        self._failed: SimulationError | None = None
        self._blocks = dict(system._flat.blocks)  # as declared, with set_param's changes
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
            self.system._require_log_memory(self.k + samples, "samples")
            grown = np.empty((max(self.k + samples, 2 * rows), self._store.shape[1]))
            grown[: self.k] = self._store[: self.k]
            self._store = grown

    def _log_target(self, n: int) -> np.ndarray:
        return self._store[self.k : self.k + n] if self.keep else self._log_buffer[:n]

    def _chunk(self, n: int, strict: bool) -> tuple[int, int]:
        """Run the compiled loop over the next n samples: (status, index) as codegen says."""
        started = time.perf_counter()
        try:
            return self.system._run_chunk(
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
            for i in dict.fromkeys(system._calls):
                for port, a, b in system._layouts[i].outputs:
                    if not np.all(np.isfinite(self._sig[a:b])):
                        return f"output {system._layouts[i].path}.{port}"
        for path, s in system.states.items():
            if not np.all(np.isfinite(self._state[s])):
                return f"state of block {path}"
        return "value"

    # --- inspecting and changing --------------------------------------------------------------

    def signal(self, name: str) -> np.ndarray:
        """The value of output 'block.port' at the last computed sample."""
        if name not in self.system.signals:
            raise BuildError(f"no signal {name!r}; signals: {', '.join(self.system.signals)}")
        return self._sig[self.system.signals[name]].copy()

    def state(self, block: str) -> np.ndarray:
        """The state vector of `block` now (after the last update)."""
        if block not in self.system.states:
            valid = ", ".join(self.system.states) or "none"
            raise BuildError(f"no block with state named {block!r}; blocks with state: {valid}")
        return self._state[self.system.states[block]].copy()

    def set_param(self, name: str, value: Any) -> None:
        """Change parameter 'block.param' for the samples to come (same shape: no recompiling).

        Blocks that look at their drivers when bound (feedforward reading its setpoint and
        POI) are bound again, so that they follow the change; all or nothing is changed."""
        path, _, param = name.rpartition(".")
        if path not in self.system.blocks:
            raise BuildError(f"no block {path!r}; blocks: {', '.join(self.system.blocks)}", name)
        try:
            changed = self._blocks[path].with_values(**{param: value})
        except LtvffError as exc:
            raise exc.at(path) from None
        flat = self.system._flat
        blocks = {**self._blocks, path: changed}
        wired = FlatDiagram(blocks, flat.sources, flat.aliases)
        updates = []
        for layout in self.system._layouts:
            block = blocks[layout.path]
            if layout.path != path and type(block).bind is Block.bind:
                continue  # its kernel arrays depend on its own parameters only
            wiring = Wiring(wired, layout.path, self.system.Ts, self.system.t_end)
            try:
                bound = block.bind(wiring)
                arrays = bound.kernel_params(bound.rate * self.system.Ts)
            except LtvffError as exc:
                raise exc.at(layout.path) from None
            self._check_same_structure(layout, bound, arrays, name)
            updates += zip(layout.param_slots, arrays.values(), strict=True)
        for slot, new in updates:
            self._params[slot][...] = new
        self._blocks = blocks

    def _check_same_structure(
        self, layout: BlockLayout, bound: Block, arrays: Mapping[str, np.ndarray], name: str
    ) -> None:
        """A BuildError unless the rebound block has the ports, state and arrays it had."""
        block = self.system.blocks[layout.path]
        if (bound.input_widths(), bound.output_widths(), bound.n_states()) != (
            block.input_widths(),
            block.output_widths(),
            block.n_states(),
        ) or tuple(arrays) != layout.param_names:
            raise BuildError("this change alters the block's structure: rebuild the diagram", name)
        for slot, new in zip(layout.param_slots, arrays.values(), strict=True):
            old = self._params[slot]
            if new.shape != old.shape or new.dtype != old.dtype:
                raise BuildError(
                    f"this change alters the shape of kernel array {slot} of {layout.path}: "
                    "rebuild the diagram",
                    name,
                )

    def results(self) -> Results:
        """Everything logged so far, with metadata and timings."""
        columns = self._store[: self.k] if self.keep else self._store[:0]
        meta = self.system.metadata()
        meta["timing"]["run_s"] = self.run_s
        meta["samples"] = int(columns.shape[0])
        return Results(np.arange(columns.shape[0]) * self.system.Ts, self._split(columns), meta)
