"""`ltvff learn`: the feedforward learned over repeated trials of a diagram (ltvff.learning),
a line printed per trial, its files rewritten as each trial ends (ltvff.learning_outputs)."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from blocks import SimulationError, Spec
from blocks.sampling import spec_samples
from ltvff.outputs import checked_folder, claim_folder, write_spec
from ltvff.scenario import load_scenario
from ltvff.settings import study_settings
from ltvff.study import resolve_study

if TYPE_CHECKING:  # imported when the command runs: scipy.signal, the controllers, matplotlib
    from ltvff.drawing import Drawer
    from ltvff.learning import Learner
    from ltvff.learning_outputs import LearningRecord

from .common import (
    EXIT_OK,
    add_out_arguments,
    add_python_argument,
    add_spec_arguments,
    engine_mode,
)

NAME = "learn"
HELP = "learn the feedforward over repeated trials (norm-optimal ILC)"


def _trial_count(text: str) -> int:
    """--trials: a whole number >= 0."""
    if not text.isdigit():
        raise argparse.ArgumentTypeError(f"must be a whole number >= 0, got {text!r}")
    return int(text)


def add_arguments(sub: argparse.ArgumentParser) -> None:
    """The spec, the number of trials, the output folder, the recording and the engine mode."""
    add_spec_arguments(sub)
    sub.add_argument(
        "--trials",
        type=_trial_count,
        metavar="N",
        help="learning trials after trial 0, the diagram's own feedforward (default: "
        "learning.trials of the spec, else 20)",
    )
    add_out_arguments(sub, "out/<scenario>_learn")
    sub.add_argument("--no-rerun", action="store_true", help="write no rerun recording")
    add_python_argument(sub)


def learning_spec(
    path: str | os.PathLike[str] | None, assignments: Sequence[str], trials: int | None
) -> Spec:
    """The scenario with a [learning] table (an empty one if it has none, so that --set
    learning.KEY=VALUE applies), then --set and --trials (learning.trials) applied."""
    spec = load_scenario(path)
    if "learning" not in spec.data:
        spec = Spec({**spec.data, "learning": {}}, spec.source, spec.extra_sections)
    extra = [] if trials is None else [f"learning.trials={trials}"]
    return spec.with_overrides([*assignments, *extra])


def run(args: argparse.Namespace) -> int:
    """Learn over the spec's trials in out/<scenario>_learn unless --out: spec.toml, then per
    trial learning.json, learned.npz, learned.toml, learning.rrd and learning.png."""
    from ltvff.drawing import Drawer
    from ltvff.learning_outputs import LearningRecord, replay_template

    spec = learning_spec(args.spec, args.set, args.trials)
    out = checked_folder(args.out or Path("out") / f"{spec.name}_learn")
    with Drawer(ahead=False) as drawer:  # its worker warms up while the diagram is lifted
        learner = _learner(spec, engine_mode(args))
        template = replay_template(
            spec, learner.settings.feedforward, learner.force_signal, learner.replayed
        )
        claim_folder(out, spec, NAME, args.force)
        files = [write_spec(out, spec, NAME)]
        scan = learner.study.scan
        assert scan is not None
        record = LearningRecord(spec.name, learner.settings, learner.system.Ts, scan)
        files += _learn(learner, record, template, out, drawer, not args.no_rerun)
    print("wrote " + ", ".join(str(path) for path in files))
    return EXIT_OK


def _learner(spec: Spec, mode: str) -> Learner:
    """The learner of the spec, everything it needs checked: [learning], the run length, the
    diagram, its study and the learning model (lifted)."""
    from ltvff.learning import Learner, learning_settings

    settings = study_settings(spec)
    learning = learning_settings(spec, settings.feedforward)
    spec_samples(spec.sim())
    system = spec.build(mode=mode)
    return Learner(system, resolve_study(settings, system), learning)


def _learn(
    learner: Learner,
    record: LearningRecord,
    template: dict[str, Any],
    out: Path,
    drawer: Drawer,
    rerun: bool,
) -> list[Path]:
    """Every trial, its line printed and the files rewritten as it ends; a trial that stops
    numerically is said in learning.json ("stopped"), beside the files of those before it."""
    from ltvff.learning_outputs import trial_line

    files: list[Path] = []
    try:
        for trial in learner.trials():
            record.add(trial)
            print(trial_line(trial), flush=True)
            files = _write(record, template, out, drawer, rerun)
    except SimulationError as exc:
        record.stopped = f"trial {len(record.metrics)}: {exc}"
        _write(record, template, out, drawer, rerun)
        drawer.drawn()
        print(f"ltvff: learning stopped; the trials before it are in {out}", file=sys.stderr)
        raise
    return files + drawer.drawn()


def _write(
    record: LearningRecord, template: dict[str, Any], out: Path, drawer: Drawer, rerun: bool
) -> list[Path]:
    """The files of the trials so far; the figure of the trials before is moved into place
    and this one's submitted, drawn while the next trial runs."""
    from ltvff.learning_outputs import learning_figure, write_learning_files

    files = write_learning_files(out, record, template, rerun)
    if record.metrics:
        drawer.drawn()
        drawer.submit([learning_figure(record, out / "learning.png")])
    return files
