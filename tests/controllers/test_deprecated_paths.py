"""The controllers' old module paths and names still import, with a DeprecationWarning naming
the new place; block_params' helpers still work, deprecated, as Param's own features."""

from __future__ import annotations

import importlib
import warnings

import pytest

from blocks import BuildError
from controllers import (
    feasibility,
    feedforward_blocks,
    ltv,
    ltv_blocks,
    pid_blocks,
    search,
    stiffness,
)
from controllers.poi_blocks import PoiCosine
from plants import parameters


@pytest.mark.parametrize(
    ("old", "name", "new"),
    [
        ("controllers.feedback_block", "PID", pid_blocks),
        ("controllers.feedback_block", "LoopStabilityWarning", pid_blocks),
        ("controllers.feedforward_blocks", "SnapLTVFeedforward", ltv_blocks),
        ("controllers.block_params", "TABLE_I", parameters),
        ("controllers.block_params", "BeamModel", feedforward_blocks),
        ("controllers.block_params", "RigidBodyModel", feedforward_blocks),
        ("controllers.feedforward", "ltv_functions", ltv),
        ("controllers.feedforward", "LTVInverse", ltv),
        ("controllers.feedforward", "RESONANT", ltv),
        ("controllers.feedforward", "check_feasibility", feasibility),
        ("controllers.feedforward", "nominal_compliance", feasibility),
        ("controllers.feedforward", "stiffest_point", stiffness),
        ("controllers.feedforward", "RK4_MARGIN", stiffness),
        ("controllers.feedforward", "Trajectory", search),
    ],
)
def test_old_path_warns_and_gives_the_same_object(old: str, name: str, new: object) -> None:
    module = importlib.import_module(old)
    with pytest.warns(DeprecationWarning, match=f"import {name} from {new.__name__}"):
        found = getattr(module, name)
    assert found is getattr(new, name)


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
