"""Norm-optimal iterative learning control over repeated trials of a diagram.

Trial 0 runs the diagram as it is (its own feedforward, force u_0). After trial j the force
u_j it ran with is updated from the measured error e_j with the model's lifted closed loop J
(blocks.linearize), the learned part u_j - u_0 filtered:

    u_{j+1} = u_0 + Q(u_j - u_0 + du_j),  du_j = argmin ||e_j + J du||^2 + step_weight ||du||^2
                                                        + rate_weight ||du[k] - du[k-1]||^2

(controllers.optimal, e_j in place of e0), from trial 1 on replayed by a `table` source in the
feedforward block's place. Q, the robustness filter, is a zero-phase low-pass (Butterworth
forwards and backwards, scipy.signal.sosfiltfilt) at robustness_hz. Where the model's phase is
wrong by more than 90 degrees (around the resonances it misplaces) the update amplifies the
error every trial; Q keeps the learning below them, and because it filters what was learned
as well as the new step, what leaks through it does not add up trial after trial: the error
settles (the standard robust form of the law, ||Q (I - L J_plant)|| < 1). Trial 0's own force
is left as it is, so that the content the model-based feedforward puts above the cutoff stays.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.signal

from blocks import Block, BuildError, Results, Spec, System, Wiring
from blocks.flatten import with_blocks
from blocks.library.sources import Table
from blocks.linearize import LiftedMap
from controllers.optimal import Weights, optimal_input
from controllers.optimal_blocks import closed_loop_model, modal_model
from ltvff.metrics import error_metrics
from ltvff.study import ResolvedStudy, logged
from ltvff.table_values import count, non_negative, text
from plants.modes_blocks import ModalBeam

LEARNING_KEYS = (
    "trials", "feedforward", "step_weight", "rate_weight", "robustness_hz",
    "robustness_order", "model",
)  # fmt: skip
DEFAULT_MODEL = {"n_modes": 5}  # the learning model: a modal beam, Table I unless given


@dataclass(frozen=True)
class LearningSettings:
    """The [learning] table: trials, the block the learned force replaces, the law's weights,
    the robustness filter (robustness_hz None: none) and the modal-beam model's values."""

    trials: int = 20
    feedforward: str = "ff"
    step_weight: float = 1e-22
    rate_weight: float = 0.0
    robustness_hz: float | None = 500.0
    robustness_order: int = 2
    model: Mapping[str, Any] = dataclasses.field(default_factory=lambda: dict(DEFAULT_MODEL))


def learning_settings(spec: Spec, feedforward: str | None) -> LearningSettings:
    """The spec's [learning] table checked (keys learning.*), the feedforward block defaulting
    to the one whose force the study names (study.feedforward = 'ff.u': ff)."""
    table = spec.data.get("learning", {})
    if not isinstance(table, dict):
        raise BuildError("must be a table", "learning")
    unknown = sorted(set(table) - set(LEARNING_KEYS))
    if unknown:
        raise BuildError(
            f"unknown key {unknown[0]!r}; valid: {', '.join(LEARNING_KEYS)}",
            f"learning.{unknown[0]}",
        )
    default = LearningSettings()
    block = feedforward.rpartition(".")[0] if feedforward else default.feedforward
    model = table.get("model", DEFAULT_MODEL)
    if not isinstance(model, dict):
        raise BuildError("must be a table of modal_beam parameters", "learning.model")
    robustness = non_negative(table, "learning", "robustness_hz", 500.0)  # 0: no filter
    return LearningSettings(
        trials=count(table, "learning", "trials", default.trials, 0),
        feedforward=str(text(table, "learning", "feedforward", block)),  # a string: checked
        step_weight=non_negative(table, "learning", "step_weight", default.step_weight),
        rate_weight=non_negative(table, "learning", "rate_weight", default.rate_weight),
        robustness_hz=robustness or None,
        robustness_order=count(table, "learning", "robustness_order", default.robustness_order, 1),
        model={**DEFAULT_MODEL, **model},
    )


def learning_model(settings: LearningSettings, plant: Block | None) -> ModalBeam:
    """The modal beam of learning.model's values, with the outputs of `plant` when it is a
    beam (so that the diagram's wires fit); bad values keyed learning.model.*."""
    try:
        return modal_model(settings.model, plant)
    except BuildError as exc:
        raise exc.at("learning.model") from None


def check_learning(spec: Spec, feedforward: str | None) -> str:
    """What `ltvff check` says of [learning]: its keys and its model's values checked (the
    model lifted, and the block replaced, only by `ltvff learn`, which builds)."""
    settings = learning_settings(spec, feedforward)
    model = learning_model(settings, None)
    cutoff = settings.robustness_hz
    shown = "none" if cutoff is None else f"{cutoff:g} Hz (order {settings.robustness_order})"
    return (
        f"learning: {settings.trials} trials replacing {settings.feedforward}, robustness "
        f"filter {shown}, model {model!r}"
    )


@dataclass(frozen=True)
class Trial:
    """One trial: its number, the force it ran with, its error and its metrics."""

    trial: int
    force: np.ndarray
    error: np.ndarray
    metrics: dict[str, float]
    results: Results


class Learner:
    """The trials of one diagram: the model's lifted map, the law, the replaying system."""

    def __init__(self, system: System, study: ResolvedStudy, settings: LearningSettings) -> None:
        if study.scan is None or study.plant is None:
            raise BuildError("learning needs a [study] with its error and plant", "study")
        if settings.feedforward not in system.blocks:
            raise BuildError(
                f"no block {settings.feedforward!r}; blocks: {', '.join(system.blocks)}",
                "learning.feedforward",
            )
        self.system, self.study, self.settings = system, study, settings
        self.force_signal = f"{settings.feedforward}.{_only_output(system, settings.feedforward)}"
        self.q_filter = self._robustness_filter()
        self.model = self._model()
        self.weights = Weights(settings.step_weight, settings.rate_weight)
        self._replay: System | None = None

    def _model(self) -> LiftedMap:
        """The lifted closed loop of the diagram with the learning model as its plant."""
        system, plant = self.system, self.study.plant.path
        flat = system.layout.flat
        model = learning_model(self.settings, flat.blocks[plant])
        wiring = Wiring(flat, self.settings.feedforward, system.Ts, system.t_end)
        try:
            return closed_loop_model(
                wiring, plant, model, self.settings.feedforward, self.study.error
            )
        except BuildError as exc:
            if exc.key in ("plant", "error"):
                raise BuildError(exc.message, f"study.{exc.key}") from None
            raise

    def replay(self) -> System:
        """The diagram with a table source in the feedforward block's place (built once)."""
        if self._replay is None:
            flat = self.system.layout.flat
            table = Table(values=np.zeros(self.model.samples))
            changed = with_blocks(flat, {self.settings.feedforward: table}, f"{flat.name}_learned")
            log = [self.replayed(name) for name in self.system.logged]
            with warnings.catch_warnings():  # the replay repeats the diagram's warnings
                warnings.simplefilter("ignore")
                self._replay = System(changed, self.system.Ts, log=log, t_end=self.system.t_end)
        return self._replay

    def replayed(self, signal: str) -> str:
        """The name of `signal` in the replay: the feedforward's force is the table's y."""
        return f"{self.settings.feedforward}.y" if signal == self.force_signal else signal

    def trial(self, number: int, force: np.ndarray | None) -> Trial:
        """Run trial `number`: the diagram itself (force None) or the force replayed."""
        if force is None:
            results = self.system.run()
            force = logged(results, self.force_signal, "learning.feedforward")
        else:
            sim = self.replay().simulator()
            sim.set_param(f"{self.settings.feedforward}.values", force)
            sim.advance(self.model.samples)
            results = sim.results()
        error = logged(results, self.study.error, "study.error")
        metrics = error_metrics(results.t, error, self.study.scan, self.study.window)
        return Trial(number, np.array(force, dtype=float), error, metrics, results)

    def update(self, trial: Trial, start: np.ndarray) -> np.ndarray:
        """u_{j+1} = u_0 + Q(u_j - u_0 + du_j) from trial j, u_0 = `start` (trial 0's force)."""
        lifted = dataclasses.replace(self.model, y0=trial.error[:, None])
        step = optimal_input(lifted, self.weights, "riccati")
        return start + self.robustness(trial.force - start + step)

    def _robustness_filter(self) -> np.ndarray | None:
        """Q's second-order sections (None: no filter); refused at or above Nyquist."""
        cutoff = self.settings.robustness_hz
        if cutoff is None:
            return None
        nyquist = 0.5 / self.system.Ts
        if not cutoff < nyquist:
            raise BuildError(
                f"must be below the Nyquist frequency {nyquist:g} Hz, got {cutoff:g}",
                "learning.robustness_hz",
            )
        order = self.settings.robustness_order
        return scipy.signal.butter(order, cutoff, fs=1 / self.system.Ts, output="sos")

    def robustness(self, force: np.ndarray) -> np.ndarray:
        """Q: the zero-phase Butterworth low-pass, its ends extended evenly (as a force at rest
        continues; an odd extension carries the end's slope on past the run, where no error
        checks what the filter makes of it)."""
        if self.q_filter is None:
            return force
        return scipy.signal.sosfiltfilt(self.q_filter, force, padtype="even")

    def trials(self, count: int | None = None) -> Iterator[Trial]:
        """Trial 0 and then `count` (else the settings') learning trials, one at a time."""
        trial = self.trial(0, None)
        start = trial.force
        yield trial
        for number in range(1, (self.settings.trials if count is None else count) + 1):
            trial = self.trial(number, self.update(trial, start))
            yield trial


def _only_output(system: System, path: str) -> str:
    outputs = list(system.blocks[path].output_widths())
    if len(outputs) != 1:
        raise BuildError(
            f"the learned force replaces a block with one output; {path} has {outputs}",
            "learning.feedforward",
        )
    return outputs[0]
