"""A scenario's [variants]: each the base spec with the variant's tables replacing its own.

[variants.NAME.blocks.BLOCK]   # a variant replaces the block tables it names
type = "..."

Overrides (`--set KEY=VALUE`, `load_scenario(overrides=...)`) act on what runs: they are applied
again on top of every variant whose blocks declare the key (sim and study keys: every variant),
the variants that do not take one are noted, and a key that no variant takes is refused.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from blocks import BuildError, LtvffError, Spec
from blocks.spec import overlay, set_dotted
from ltvff.overrides import key_problem, refusals_text


def _holds(changes: Mapping[str, Any], key: str) -> bool:
    """Whether a variant's tables give `key`: the key itself, or the block (or deeper) table
    holding it."""
    node: Any = changes
    for depth, part in enumerate(key.split(".")):
        if not isinstance(node, dict) or part not in node:
            return depth >= 2
        node = node[part]
    return True


@dataclass(frozen=True)
class Variant:
    """A variant of a study: its full spec (overrides applied), its own tables, and the
    overrides it does not take (key -> why), which it runs without. name None: the spec
    itself, for a study without variants."""

    name: str | None
    spec: Spec
    changes: Mapping[str, Any] = field(default_factory=dict)
    not_applied: Mapping[str, str] = field(default_factory=dict)

    def error(self, exc: LtvffError) -> LtvffError:
        """`exc` keyed where its mistake lies: under variants.NAME when the variant's own
        tables give the key (and no override set it)."""
        overridden = {key for key, _ in self.spec.overrides}
        key = exc.key
        if self.name is None or key is None or key in overridden or not _holds(self.changes, key):
            return exc
        return type(exc)(exc.message, f"variants.{self.name}.{key}")


def _declaration_key(key: str) -> bool:
    """Whether an override changes the variants' declarations (variants.NAME...): applied to
    the spec the variants come from, not again to each variant."""
    return key.split(".")[0] == "variants"


def base_variant(spec: Spec) -> Variant:
    """The spec itself as a variant: the overrides it cannot take noted like a variant's."""
    refused = {
        key: why
        for key, _ in spec.overrides
        if not _declaration_key(key) and (why := key_problem(spec, key)) is not None
    }
    return Variant(None, spec, {}, refused)


def _variant(spec: Spec, base: Mapping[str, Any], name: str, changes: Any) -> Variant:
    """Variant `name`: the base with its tables replacing the base's, then every override of
    the spec that it takes, in order (a changed type decides what the next keys may set)."""
    if not isinstance(changes, dict):
        raise BuildError("must be a table of spec tables to replace", f"variants.{name}")
    for section in changes:
        if section not in base:
            raise BuildError(
                f"a variant replaces tables of existing sections "
                f"({', '.join(base)}), got {section!r}",
                f"variants.{name}.{section}",
            )
    data = overlay(base, changes, f"variants.{name}")
    applied: list[tuple[str, Any]] = []
    refused: dict[str, str] = {}
    for key, value in spec.overrides:
        if _declaration_key(key):
            continue
        why = key_problem(Spec(data), key)
        if why is None:
            set_dotted(data, key, copy.deepcopy(value))
            applied.append((key, value))
        else:
            refused[key] = why
    full = Spec(data, spec.source, spec.extra_sections, tuple(applied))
    return Variant(name, full, changes, refused)


def refuse_untaken(
    overrides: Iterable[tuple[str, Any]], found: Mapping[str | None, Variant]
) -> None:
    """An override that none of `found` takes is an error naming it and why each refuses it."""
    for key, _ in overrides:
        if all(key in variant.not_applied for variant in found.values()):
            refusals = {name: variant.not_applied[key] for name, variant in found.items()}
            raise BuildError(refusals_text(refusals), f"--set {key}")


def variants(spec: Spec) -> dict[str, Variant]:
    """Each declared variant: the base with the variant's tables replacing its, and the spec's
    overrides on top wherever the variant takes them; an override no variant takes is refused."""
    declared = spec.data.get("variants", {})
    if not isinstance(declared, dict) or not declared:
        raise BuildError("the spec declares no variants ([variants.NAME] tables)", "variants")
    base = {k: v for k, v in spec.data.items() if k != "variants"}
    found = {name: _variant(spec, base, name, changes) for name, changes in declared.items()}
    refuse_untaken(spec.overrides, found)
    return found
