"""The engine's old module paths still give their names, with a DeprecationWarning naming the
new place; names that stayed import without one."""

from __future__ import annotations

import importlib
import warnings

import pytest

from blocks import flatten, layout, loggers, loop_cache


@pytest.mark.parametrize(
    ("old", "name", "new"),
    [
        ("blocks.progress", "ProgressBar", loggers),
        ("blocks.progress", "Logger", loggers),
        ("blocks.progress", "default_progress", loggers),
        ("blocks.schedule", "flatten", flatten),
        ("blocks.codegen", "load_loop", loop_cache),
        ("blocks.codegen", "loop_digest", loop_cache),
        ("blocks.codegen", "CACHE_ENV", loop_cache),
        ("blocks.codegen", "CacheWarning", loop_cache),
    ],
)
def test_old_path_warns_and_gives_the_same_object(old: str, name: str, new: object) -> None:
    module = importlib.import_module(old)
    with pytest.warns(DeprecationWarning, match=f"import {name} from {new.__name__}"):
        found = getattr(module, name)
    assert found is getattr(new, name)


def test_names_that_stayed_import_without_a_warning() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        from blocks import Logger, ProgressBar
        from blocks.codegen import BlockLayout, generate_source
        from blocks.schedule import output_calls, topological_outputs

    assert (Logger, ProgressBar) == (loggers.Logger, loggers.ProgressBar)
    assert BlockLayout is layout.BlockLayout
    assert callable(generate_source) and callable(output_calls) and callable(topological_outputs)
