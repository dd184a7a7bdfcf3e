"""Any diagram, linearized: its sampled state-space model at a time, or lifted along a run.

The model is taken from the blocks' own kernels by the probe (blocks.probe): each sample of the
diagram is run from its values before the sample and from copies with one entry changed by +h
and -h (an entry of the state, of an output held by a block at rate > 1, or of a perturbation
added to the named input signal or port). The central differences are the columns of A, B, C,
D. When every block that a change reaches declares its kernels affine in what reaches it
(Block.affine), the differences are exact, to rounding, whatever h: h is then max(1, |x|),
x the entry's value (for a perturbation: the value of the signal it is added to); else they
are a finite-difference Jacobian with h = eps^(1/3) max(1, |x|), whose error is of order h^2
times the third derivatives (or `step` times max(1, |x|), as given).

The model's states are those of the blocks on a path from an input to an output (the others
cannot change the map; states="all" keeps every one), without the entries that count
(Block.counter_states), with the outputs held by blocks at rate > 1, which are state too.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from threadpoolctl import threadpool_limits

from .errors import BuildError, SimulationError, listed
from .layout import BlockLayout
from .loop_cache import load_loop
from .memory import FLOAT_BYTES, require
from .probe import Perturbation, generate_probe, redirected
from .sampling import samples_before, samples_for

if TYPE_CHECKING:
    from .system import System

FD_STEP = float(np.finfo(float).eps) ** (1 / 3)  # the central difference's best relative step


@dataclass(frozen=True)
class LinearModel:
    """x[k+1] = A x[k] + B u[k], y[k] = C x[k] + D u[k] at sample time dt, about the run at
    time t; `inputs`, `outputs` and `states` name the entries of u, y and x. Unpacks as
    A, B, C, D; to_control() gives the python-control StateSpace."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float
    t: float
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    states: tuple[str, ...]
    exact: bool  # affine blocks only: exact to rounding; else a finite-difference Jacobian

    def __iter__(self) -> Any:
        return iter((self.A, self.B, self.C, self.D))

    def to_control(self) -> Any:
        """The model as a python-control StateSpace (dt, signal and state names kept)."""
        control = _python_control()
        return control.ss(
            self.A, self.B, self.C, self.D, self.dt,
            inputs=_control_names(self.inputs), outputs=_control_names(self.outputs),
            states=_control_names(self.states) or None,
        )  # fmt: skip

    def frequency_response(self, omega: np.ndarray) -> np.ndarray:
        """G(e^{j omega dt}) = C (zI - A)^-1 B + D at angular frequencies omega [rad/s]:
        shape (len(omega), outputs, inputs)."""
        z = np.exp(1j * np.asarray(omega, dtype=float) * self.dt)
        eye = np.eye(self.A.shape[0])
        return np.stack([self.C @ np.linalg.solve(zk * eye - self.A, self.B) + self.D for zk in z])


@dataclass(frozen=True)
class LiftedMap:
    """A run's output as y = y0 + J u for a perturbation u added to the input along the run.

    The LTV models of its samples (A[k], B[k], C[k], D[k], stacked) are the structured form,
    which apply() and apply_transpose() use for any length; dense() forms the K p x K m
    matrix J (rows: sample-major outputs, columns: sample-major inputs)."""

    times: np.ndarray
    y0: np.ndarray  # (K, p): the output of the run without perturbation
    A: np.ndarray  # (K, n, n)
    B: np.ndarray  # (K, n, m)
    C: np.ndarray  # (K, p, n)
    D: np.ndarray  # (K, p, m)
    input: str
    output: str
    exact: bool

    @property
    def samples(self) -> int:
        return int(self.times.shape[0])

    def dense(self) -> np.ndarray:
        """J: J[i p + a, j m + b] = d y_a[i] / d u_b[j] (zero for j > i)."""
        K, p, m, n = self.samples, self.C.shape[1], self.B.shape[2], self.A.shape[1]
        require(
            (K * p * K * m + n * K * m) * FLOAT_BYTES,
            "t_end",
            f"the dense lifted map of {K} samples",
        )
        J = np.zeros((K * p, K * m))
        Z = np.zeros((n, K * m))  # column block j: Phi(i, j + 1) B[j], for j < i
        with threadpool_limits(1):  # small products: threads cost more than they give
            self._fill(J, Z)
        return J

    def _fill(self, J: np.ndarray, Z: np.ndarray) -> None:
        """J's blocks, row by row: C[i] Phi(i, j + 1) B[j] below the diagonal, D[i] on it."""
        K, p, m = self.samples, self.C.shape[1], self.B.shape[2]
        for i in range(K):
            done = i * m
            if done:
                J[i * p : (i + 1) * p, :done] = self.C[i] @ Z[:, :done]
                Z[:, :done] = self.A[i] @ Z[:, :done]
            J[i * p : (i + 1) * p, done : done + m] = self.D[i]
            Z[:, done : done + m] = self.B[i]

    def apply(self, u: np.ndarray) -> np.ndarray:
        """J u for u of shape (K, m) (or (K,) when m = 1), by the LTV recursion: (K, p)."""
        u = np.asarray(u, dtype=float).reshape(self.samples, -1)
        x = np.zeros(self.A.shape[1])
        y = np.empty((self.samples, self.C.shape[1]))
        for k in range(self.samples):
            y[k] = self.C[k] @ x + self.D[k] @ u[k]
            x = self.A[k] @ x + self.B[k] @ u[k]
        return y

    def apply_transpose(self, e: np.ndarray) -> np.ndarray:
        """J^T e for e of shape (K, p) (or (K,)), by the adjoint recursion backwards: (K, m)."""
        e = np.asarray(e, dtype=float).reshape(self.samples, -1)
        lam = np.zeros(self.A.shape[1])
        v = np.empty((self.samples, self.B.shape[2]))
        for k in range(self.samples - 1, -1, -1):
            v[k] = self.B[k].T @ lam + self.D[k].T @ e[k]
            lam = self.A[k].T @ lam + self.C[k].T @ e[k]
        return v


def linearize(
    system: System,
    inputs: str | Sequence[str],
    outputs: str | Sequence[str],
    t: float = 0.0,
    states: str = "connecting",
    step: float | None = None,
) -> LinearModel:
    """The sampled model from `inputs` (input ports 'block.port', or signals to which a
    perturbation is added) to the output signals `outputs`, frozen at the first sample at or
    after time t of the system's run from t = 0 (see the module's doc for how)."""
    probe = Probe(system, _names(inputs), _names(outputs), states, step)
    k = samples_before(t, system.Ts)
    jac, _ = probe.run(k, 1)
    n_x = len(probe.state_names)
    columns = jac[0].T  # (n_x + n_y, n_dir): row = what the sample gives, column = direction
    return LinearModel(
        A=columns[:n_x, :n_x].copy(),
        B=columns[:n_x, n_x:].copy(),
        C=columns[n_x:, :n_x].copy(),
        D=columns[n_x:, n_x:].copy(),
        dt=system.Ts,
        t=k * system.Ts,
        inputs=probe.input_names,
        outputs=probe.output_names,
        states=probe.state_names,
        exact=probe.exact,
    )


def lifted(
    system: System,
    input: str,
    output: str,
    t_end: float | None = None,
    step: float | None = None,
    compiled: bool | None = None,
) -> LiftedMap:
    """The lifted map of the run from t = 0 up to t_end (else the system's own) from a
    perturbation of `input` to `output`, with the run's models at every sample. The probe is
    compiled when the system is, or as `compiled` says (a model built in "python" mode, whose
    own loop is never run, can have its probe compiled)."""
    if t_end is None and system.t_end is None:
        raise BuildError("give t_end (this system has no t_end)", "t_end")
    samples = samples_for(system.t_end if t_end is None else t_end, system.Ts)
    probe = Probe(system, [input], [output], "reachable", step, compiled)
    jac, nominal = probe.run(0, samples)
    n_x = len(probe.state_names)
    columns = np.swapaxes(jac, 1, 2)  # (K, what, direction)
    return LiftedMap(
        times=np.arange(samples) * system.Ts,
        y0=nominal[:, n_x:].copy(),
        A=np.ascontiguousarray(columns[:, :n_x, :n_x]),
        B=np.ascontiguousarray(columns[:, :n_x, n_x:]),
        C=np.ascontiguousarray(columns[:, n_x:, :n_x]),
        D=np.ascontiguousarray(columns[:, n_x:, n_x:]),
        input=input,
        output=output,
        exact=probe.exact,
    )


class Probe:
    """The probe loop of a system for given inputs, outputs and states, and its runs."""

    def __init__(
        self,
        system: System,
        inputs: Sequence[str],
        outputs: Sequence[str],
        states: str,
        step: float | None,
        compiled: bool | None = None,
    ) -> None:
        if states not in ("connecting", "reachable", "all"):
            raise BuildError(
                f"states must be 'connecting', 'reachable' or 'all', got {states!r}", "states"
            )
        self.system = system
        layouts = system.layout.block_layouts
        self.graph = _Graph(layouts)
        self.perturbed_signals: set[tuple[int, int]] = set()
        perturbations, producers, self.input_names = self._perturbations(inputs)
        self.ys, self.output_names, read = self._outputs(outputs, perturbations)
        if step is not None and not (np.isfinite(step) and step > 0):
            raise BuildError(f"step must be a positive number, got {step!r}", "step")
        blocks = self._state_blocks(states, perturbations, read)
        self.xs, self.state_names = self._extended_state(blocks)
        self.exact = self._affine(perturbations, blocks)
        self.step = step if step is not None else (1.0 if self.exact else FD_STEP)
        self.n_w = sum(p.stop - p.start for p in perturbations)
        self.perturbed_slots = np.array(
            [j for p in perturbations for j in range(p.start, p.stop)], dtype=np.int64
        )  # the signals the perturbations add to: their values scale the steps
        self.n_sig = system.layout.n_signals + self.n_w
        probe_layouts = redirected(layouts, perturbations)
        source = generate_probe(probe_layouts, system.calls, perturbations, producers)
        python = system.mode == "python" if compiled is None else not compiled
        self.loop, _, _ = load_loop(source, probe_layouts, python, f"{system.name} (probe)")

    # --- what is perturbed and read ------------------------------------------------------------

    def _perturbations(
        self, inputs: Sequence[str]
    ) -> tuple[list[Perturbation], list[int], tuple[str, ...]]:
        if not inputs:
            raise BuildError("give at least one input to perturb", "inputs")
        perturbations: list[Perturbation] = []
        producers: list[int] = []
        names: list[str] = []
        slot, offset = self.system.layout.n_signals, 0
        for name in inputs:
            (start, stop), readers, whole = self._perturbed(name)
            again = whole and (start, stop) in self.perturbed_signals
            if again or any(r in p.readers for p in perturbations for r in readers):
                raise BuildError(f"input {name!r} is perturbed twice", "inputs")
            if whole:
                self.perturbed_signals.add((start, stop))
            perturbations.append(Perturbation(start, stop, slot, offset, tuple(readers)))
            producers.append(self.graph.producer[start])
            names += _component_names(name, stop - start)
            slot, offset = slot + stop - start, offset + stop - start
        return perturbations, producers, tuple(names)

    def _perturbed(self, name: str) -> tuple[tuple[int, int], list[tuple[int, str]], bool]:
        """The signal slice a perturbation of `name` adds to, the ports that read it, and
        whether it is of the signal (read as perturbed by outputs too) or of one port."""
        layouts = self.system.layout.block_layouts
        if name in self.system.signals:
            s = self.system.signals[name]
            readers = [
                (i, port)
                for i, block in enumerate(layouts)
                for port, a, b in block.inputs
                if (a, b) == (s.start, s.stop)
            ]
            return (s.start, s.stop), readers, True
        path, _, port = name.rpartition(".")
        for i, block in enumerate(layouts):
            if block.path == path:
                for name_, a, b in block.inputs:
                    if name_ == port:
                        return (a, b), [(i, port)], False
        raise BuildError(
            f"no input port or signal {name!r}; input ports: {listed(self._input_ports())}; "
            f"signals: {listed(self.system.signals)}",
            "inputs",
        )

    def _input_ports(self) -> list[str]:
        return [
            f"{b.path}.{port}" for b in self.system.layout.block_layouts for port, _, _ in b.inputs
        ]

    def _outputs(
        self, outputs: Sequence[str], perturbations: Sequence[Perturbation]
    ) -> tuple[np.ndarray, tuple[str, ...], set[int]]:
        if not outputs:
            raise BuildError("give at least one output signal", "outputs")
        indices: list[int] = []
        names: list[str] = []
        read: set[int] = set()
        for name in outputs:
            if name not in self.system.signals:
                raise BuildError(
                    f"no signal {name!r}; signals: {listed(self.system.signals)}", "outputs"
                )
            s = self.system.signals[name]
            start = s.start
            for p in perturbations:  # a perturbed signal is read as perturbed
                whole = (p.start, p.stop) in self.perturbed_signals
                if whole and (p.start, p.stop) == (s.start, s.stop):
                    start = p.slot
            indices += range(start, start + s.stop - s.start)
            names += _component_names(name, s.stop - s.start)
            read.add(self.graph.producer[s.start])
        return np.array(indices, dtype=np.int64), tuple(names), read

    # --- states --------------------------------------------------------------------------------

    def _state_blocks(
        self,
        states: str,
        perturbations: Sequence[Perturbation],
        read: set[int],
    ) -> list[int]:
        """The blocks whose states the model keeps, in layout order."""
        n = len(self.system.layout.block_layouts)
        if states == "all":
            return list(range(n))
        fed = {i for p in perturbations for i, _ in p.readers}
        reachable = self.graph.downstream(fed)
        if states == "reachable":
            return sorted(reachable)
        return sorted(reachable & self.graph.upstream(read))

    def _extended_state(self, blocks: Sequence[int]) -> tuple[np.ndarray, tuple[str, ...]]:
        """Indices (state >= 0, held output -1 - sig index) and names of the model's states."""
        layouts = self.system.layout.block_layouts
        indices: list[int] = []
        names: list[str] = []
        for i in blocks:
            block = layouts[i]
            a, b = block.state
            counters = set(self.system.blocks[block.path].counter_states())
            kept = [j for j in range(b - a) if j not in counters]
            indices += [a + j for j in kept]
            names += [f"{block.path}[{j}]" for j in kept]
            if block.rate > 1:
                for port, c, d in block.outputs:
                    indices += [-1 - j for j in range(c, d)]
                    names += [f"{block.path}.{port}[{j - c}] (held)" for j in range(c, d)]
        return np.array(indices, dtype=np.int64), tuple(names)

    def _affine(self, perturbations: Sequence[Perturbation], blocks: Sequence[int]) -> bool:
        """Whether every block a change reaches within a sample is affine in what reaches it."""
        layouts = self.system.layout.block_layouts
        bound = list(self.system.blocks.values())
        changed_state = {i for i in blocks if layouts[i].state[1] > layouts[i].state[0]}
        changed_slices = set(self.perturbed_signals)
        changed_slices |= {
            (c, d) for i in blocks if layouts[i].rate > 1 for _, c, d in layouts[i].outputs
        }
        port_changed = {r for p in perturbations for r in p.readers}
        for i in self.system.calls:
            block = layouts[i]
            touched = [
                port
                for port, a, b in block.inputs
                if (i, port) in port_changed or (a, b) in changed_slices
            ]
            if not touched and i not in changed_state:
                continue
            affine = bound[i].affine
            if affine is False or (affine is not True and not set(touched) <= set(affine)):
                return False
            changed_slices |= {(a, b) for _, a, b in block.outputs}
        return True

    # --- running -------------------------------------------------------------------------------

    def run(self, k: int, samples: int) -> tuple[np.ndarray, np.ndarray]:
        """Run the system from t = 0 to sample k, then probe `samples` samples from there:
        (jac (samples, directions, states + outputs), nominal (samples, states + outputs))."""
        n_x, n_y = self.xs.shape[0], self.ys.shape[0]
        n_dir = n_x + self.n_w
        require(samples * (n_dir + 1) * (n_x + n_y) * FLOAT_BYTES, "t_end", "the lifted models")
        sig, state, params = self._values_at(k)
        sig0 = np.zeros(self.n_sig)  # the signals, then the perturbations' slots
        n = self.system.layout.n_signals
        sig0[:n] = sig[:n]
        x_now = np.array([state[j] if j >= 0 else sig0[-1 - j] for j in self.xs])
        w_now = sig0[self.perturbed_slots] if self.n_w else np.zeros(0)
        steps = self.step * np.maximum(1.0, np.abs(np.concatenate([x_now, w_now])))
        jac = np.zeros((samples, n_dir, n_x + n_y))
        nominal = np.zeros((samples, n_x + n_y))
        self.loop(
            k, samples, self.system.Ts, sig0, state, params, steps, self.xs, self.ys, jac, nominal
        )
        if not (np.all(np.isfinite(jac)) and np.all(np.isfinite(nominal))):
            bad = int(np.argmax(~np.isfinite(jac).all(axis=(1, 2)) | ~np.isfinite(nominal).all(1)))
            raise SimulationError(
                f"the linearization is not finite at sample {k + bad} "
                f"(t = {(k + bad) * self.system.Ts:.6g} s)",
                "t",
            )
        return jac, nominal

    def _values_at(self, k: int) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
        """The signals, states and kernel arrays before sample k of the run from t = 0."""
        if k == 0:  # no run needed (nor the system's own loop compiled)
            layout = self.system.layout
            arrays = tuple(a.copy() for a in layout.kernel_arrays)
            return np.zeros(layout.n_signals), layout.x0.copy(), arrays
        sim = self.system.simulator()
        sim.advance(k)
        return sim.buffers()


class _Graph:
    """Which block produces each signal, and who reads whom."""

    def __init__(self, layouts: Sequence[BlockLayout]) -> None:
        self.producer = {a: i for i, block in enumerate(layouts) for _, a, _ in block.outputs}
        self.readers: dict[int, set[int]] = {i: set() for i in range(len(layouts))}
        self.sources: dict[int, set[int]] = {i: set() for i in range(len(layouts))}
        for i, block in enumerate(layouts):
            for _, a, _ in block.inputs:
                self.readers[self.producer[a]].add(i)
                self.sources[i].add(self.producer[a])

    def downstream(self, start: set[int]) -> set[int]:
        return _closure(start, self.readers)

    def upstream(self, start: set[int]) -> set[int]:
        return _closure(start, self.sources)


def _closure(start: set[int], edges: dict[int, set[int]]) -> set[int]:
    seen, todo = set(start), list(start)
    while todo:
        for j in edges[todo.pop()] - seen:
            seen.add(j)
            todo.append(j)
    return seen


def _names(names: str | Sequence[str]) -> list[str]:
    return [names] if isinstance(names, str) else list(names)


def _component_names(name: str, width: int) -> list[str]:
    return [name] if width == 1 else [f"{name}[{j}]" for j in range(width)]


def _control_names(names: Sequence[str]) -> list[str]:
    """Names as python-control takes them: it reserves '.', which becomes '/'."""
    return [name.replace(".", "/") for name in names]


@functools.cache
def _python_control() -> Any:
    try:
        import control
    except ImportError:
        raise BuildError(
            "python-control is not installed: pip install 'ltvff[control]' (A, B, C, D are the "
            "model's arrays without it)",
            "control",
        ) from None
    return control
