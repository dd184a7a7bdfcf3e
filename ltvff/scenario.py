"""Scenario specs: the ones shipped in the package, found by name, and loading one with its
study sections and its overrides."""

from __future__ import annotations

import os
from collections.abc import Iterable
from importlib import resources
from pathlib import Path

from blocks import BuildError, Spec, load_spec

SECTIONS = ("study", "variants", "sweep", "learning")
DEFAULT_SCENARIO = "paper.toml"


def packaged_scenario(name: str = DEFAULT_SCENARIO) -> Path:
    """Path of a scenario spec shipped inside the installed package."""
    return Path(str(resources.files("ltvff") / "scenarios" / name))


def shipped_scenarios() -> list[str]:
    """The names of the scenarios shipped in the package (paper, stage_demo)."""
    folder = resources.files("ltvff") / "scenarios"
    return sorted(f.name[: -len(".toml")] for f in folder.iterdir() if f.name.endswith(".toml"))


def scenario_path(path: str | os.PathLike[str] | None) -> Path:
    """The spec file `path`; a bare name that is no file here (`paper`, `stage_demo.toml`)
    names a shipped scenario; None the paper's."""
    if path is None:
        return packaged_scenario()
    given = Path(path)
    if given.exists() or given.name != str(path):  # a file, or a path with folders
        return given
    name = given.name.removesuffix(".toml")
    shipped = shipped_scenarios()
    if name not in shipped:
        message = "no such spec file, nor a shipped scenario of that name; shipped: "
        raise BuildError(message + ", ".join(shipped), str(path))
    return packaged_scenario(f"{name}.toml")


def load_scenario(
    path: str | os.PathLike[str] | None = None, overrides: Iterable[str] = ()
) -> Spec:
    """A scenario spec (default: the paper's; a bare name: a shipped one) with its study sections,
    and 'dotted.key=value' overrides applied and remembered: what `ltvff run [SPEC] --set ...`
    runs; `ltvff.variants.variants(spec)` applies them again on top of each variant."""
    spec = load_spec(scenario_path(path), extra_sections=SECTIONS)
    return spec.with_overrides(overrides)
