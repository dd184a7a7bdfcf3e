"""Generate the probe of a diagram: its loop, run from perturbed copies of each sample's values.

The generated module defines `run_chunk(k0, n, Ts, sig0, state0, params, steps, xs, ys, jac,
nominal)`. For each sample k = k0 .. k0+n-1 it runs the sample of the diagram (outputs in
schedule order, then updates, as blocks.codegen's loop does) 2 n_dir + 1 times from the
values `sig0`, `state0` before the sample: once as it is (written to nominal[i] and then kept
in sig0, state0: the run goes on), and for each direction j twice, with its entry changed by
+steps[j] and -steps[j]. A direction j < len(xs) is an entry of the extended state, xs[j] >= 0
an entry of `state` and xs[j] < 0 the held output sig[-1 - xs[j]] of a block at rate > 1;
the others are the perturbation inputs w. What a sample gives is the extended state after it
(at xs) then the signals ys read after the outputs; jac[i, j] gets their central difference.

A perturbation input is added to a signal or to one input port: its sum lives in an extra
slot of the signal vector, filled right after the output call of the block producing the
signal, and read instead of the signal by the perturbed ports.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

from .codegen import at_rate, declarations, update_calls, views
from .layout import BlockLayout


@dataclass(frozen=True)
class Perturbation:
    """w[offset:offset + (stop - start)] added to sig[start:stop] into sig[slot:...], which
    the input ports `readers` ((block index, port)) read instead of the signal."""

    start: int
    stop: int
    slot: int
    offset: int
    readers: tuple[tuple[int, str], ...]


def redirected(
    layouts: Sequence[BlockLayout], perturbations: Sequence[Perturbation]
) -> tuple[BlockLayout, ...]:
    """The layouts with each perturbed input port reading its perturbation's slot."""
    moved = {
        reader: (p.slot, p.slot + p.stop - p.start) for p in perturbations for reader in p.readers
    }
    changed = []
    for i, block in enumerate(layouts):
        inputs = tuple((port, *moved.get((i, port), (a, b))) for port, a, b in block.inputs)
        changed.append(dataclasses.replace(block, inputs=inputs))
    return tuple(changed)


def generate_probe(
    layouts: Sequence[BlockLayout],
    calls: Sequence[int],
    perturbations: Sequence[Perturbation],
    producers: Sequence[int],
) -> str:
    """Python source of the probe of blocks `layouts` (their perturbed ports already
    redirected), outputs called in order `calls`, perturbation i produced by block
    producers[i]."""
    body = [
        "        for d in range(2 * n_dir + 1):",
        "            sig[:] = sig0",
        "            state[:] = state0",
        "            w[:] = 0.0",
        "            j = d // 2",
        "            h = 0.0",
        "            if d < 2 * n_dir:",
        "                h = steps[j] if d % 2 == 0 else -steps[j]",
        "                if j >= n_x:",
        "                    w[j - n_x] = h",
        "                elif xs[j] >= 0:",
        "                    state[xs[j]] += h",
        "                else:",
        "                    sig[-1 - xs[j]] += h",
        *_indented(_calls_with_fills(layouts, calls, perturbations, producers)),
        "            for q in range(n_y):",
        "                value[n_x + q] = sig[ys[q]]",
        *_indented(update_calls(layouts)),
        "            for q in range(n_x):",
        "                value[q] = state[xs[q]] if xs[q] >= 0 else sig[-1 - xs[q]]",
        "            if d < 2 * n_dir:",
        "                for q in range(n_x + n_y):",
        "                    jac[i, j, q] += value[q] / (2.0 * h)",
        "            else:",
        "                for q in range(n_x + n_y):",
        "                    nominal[i, q] = value[q]",
        "                sig0[:] = sig",
        "                state0[:] = state",
    ]
    n_w = sum(p.stop - p.start for p in perturbations)
    return "\n".join(
        [
            *declarations(layouts),
            "",
            "def run_chunk(k0, n, Ts, sig0, state0, params, steps, xs, ys, jac, nominal):",
            "    sig = sig0.copy()",
            "    state = state0.copy()",
            f"    w = np.zeros({max(n_w, 1)})",
            "    n_x = xs.shape[0]",
            "    n_y = ys.shape[0]",
            "    n_dir = steps.shape[0]",
            "    value = np.zeros(n_x + n_y)",
            *views(layouts, frozenset()),
            "    for i in range(n):",
            "        k = k0 + i",
            "        t = k * Ts",
            *body,
            "    return 0, n",
            "",
        ]
    )


def _calls_with_fills(
    layouts: Sequence[BlockLayout],
    calls: Sequence[int],
    perturbations: Sequence[Perturbation],
    producers: Sequence[int],
) -> list[str]:
    """The output calls, each followed by the fills of the perturbations of its outputs."""
    lines: list[str] = []
    for i in calls:
        block = layouts[i]
        lines += at_rate(block.rate, f"out{i}(t, p{i}, x{i}, u{i}, y{i})")
        for p, producer in zip(perturbations, producers, strict=True):
            if producer == i:
                lines += [
                    f"        for q in range({p.stop - p.start}):",
                    f"            sig[{p.slot} + q] = sig[{p.start} + q] + w[{p.offset} + q]",
                ]
    return lines


def _indented(lines: Sequence[str]) -> list[str]:
    """Statements of the sample, one level deeper (inside the loop over directions)."""
    return ["    " + line for line in lines]
