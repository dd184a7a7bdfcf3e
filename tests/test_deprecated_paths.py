"""Old module paths and names still give what they gave, with a DeprecationWarning naming the
new place; names that stayed import without one; block_params' helpers still work, deprecated,
as Param's own features."""

from __future__ import annotations

import importlib
import warnings

import pytest

from blocks import BuildError, layout, loggers
from controllers import ltv_blocks
from controllers.poi_blocks import PoiCosine


@pytest.mark.parametrize(
    ("old", "name", "new"),
    [
        ("blocks.progress", "ProgressBar", "blocks.loggers"),
        ("blocks.progress", "Logger", "blocks.loggers"),
        ("blocks.progress", "default_progress", "blocks.loggers"),
        ("blocks.schedule", "flatten", "blocks.flatten"),
        ("blocks.codegen", "load_loop", "blocks.loop_cache"),
        ("blocks.codegen", "loop_digest", "blocks.loop_cache"),
        ("blocks.codegen", "CACHE_ENV", "blocks.loop_cache"),
        ("blocks.codegen", "CacheWarning", "blocks.loop_cache"),
        ("plants.beam_block", "BeamBlock", "plants.beam_blocks"),
        ("plants.beam_block", "bank_update", "plants.beam_kernels"),
        ("plants.beam_block", "bank_arrays", "plants.beam_kernels"),
        ("plants.beam_block", "TABLE_I", "plants.parameters"),
        ("plants.modal_block", "ModalBeam", "plants.modes_blocks"),
        ("plants.modal_block", "compliance_coefficients", "plants.modes_blocks"),
        ("plants.fd_block", "FiniteDifferenceBeam", "plants.fd_blocks"),
        ("controllers.feedback_block", "PID", "controllers.pid_blocks"),
        ("controllers.feedback_block", "LoopStabilityWarning", "controllers.pid_blocks"),
        ("controllers.feedforward_blocks", "SnapLTVFeedforward", "controllers.ltv_blocks"),
        ("controllers.block_params", "TABLE_I", "plants.parameters"),
        ("controllers.block_params", "BeamModel", "controllers.feedforward_blocks"),
        ("controllers.block_params", "RigidBodyModel", "controllers.feedforward_blocks"),
        ("controllers.feedforward", "ltv_functions", "controllers.ltv"),
        ("controllers.feedforward", "LTVInverse", "controllers.ltv"),
        ("controllers.feedforward", "RESONANT", "controllers.ltv"),
        ("controllers.feedforward", "check_feasibility", "controllers.feasibility"),
        ("controllers.feedforward", "nominal_compliance", "controllers.feasibility"),
        ("controllers.feedforward", "stiffest_point", "controllers.stiffness"),
        ("controllers.feedforward", "RK4_MARGIN", "controllers.stiffness"),
        ("controllers.feedforward", "Trajectory", "controllers.search"),
    ],
)
def test_old_path_warns_and_gives_the_same_object(old: str, name: str, new: str) -> None:
    module = importlib.import_module(old)
    with pytest.warns(DeprecationWarning, match=f"import {name} from {new}"):
        found = getattr(module, name)
    assert found is getattr(importlib.import_module(new), name)


def test_names_that_stayed_import_without_a_warning() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        from blocks import Logger, ProgressBar
        from blocks.codegen import BlockLayout, generate_source
        from blocks.schedule import output_calls, topological_outputs

    assert (Logger, ProgressBar) == (loggers.Logger, loggers.ProgressBar)
    assert BlockLayout is layout.BlockLayout
    assert callable(generate_source) and callable(output_calls) and callable(topological_outputs)


def test_a_name_the_new_module_lacks_is_an_attribute_error() -> None:
    module = importlib.import_module("plants.beam_block")
    with pytest.raises(AttributeError), pytest.warns(DeprecationWarning):
        module.no_such_name  # noqa: B018


def test_feedforward_keeps_its_laws_and_refuses_unknown_names() -> None:
    """The LTI laws stay in controllers.feedforward (no warning); an unknown name is an error."""
    module = importlib.import_module("controllers.feedforward")
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        assert callable(module.snap_feedforward)
    with pytest.raises(AttributeError, match="no_such_name"):
        module.no_such_name  # noqa: B018


def test_block_params_helpers_are_deprecated_param_features() -> None:
    """optional_param, optional_value and check_positive warn and behave as before."""
    block_params = importlib.import_module("controllers.block_params")
    with pytest.warns(DeprecationWarning, match="optional=True"):
        param = block_params.optional_param("a number or nothing")
    assert param.optional and param.default is None
    block = ltv_blocks.ResonantFeedforward(omega_s=5000.0)
    with pytest.warns(DeprecationWarning, match="optional_value"):
        assert block_params.optional_value(block, "omega_s") == 5000.0
    with pytest.warns(DeprecationWarning, match="optional_value"):
        assert block_params.optional_value(ltv_blocks.ResonantFeedforward(), "omega_s") is None
    with (
        pytest.warns(DeprecationWarning, match="positive=True"),
        pytest.raises(BuildError, match=r"must be > 0, got 0\.0") as error,
    ):
        block_params.check_positive(PoiCosine(r0=0.0), "omega", "r0")
    assert error.value.key == "r0"
