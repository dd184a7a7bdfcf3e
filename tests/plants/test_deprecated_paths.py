"""The plants' old module paths still import, with a DeprecationWarning naming the new place."""

from __future__ import annotations

import importlib

import pytest

from plants import beam_blocks, beam_kernels, fd_blocks, modes_blocks, parameters


@pytest.mark.parametrize(
    ("old", "name", "new"),
    [
        ("plants.beam_block", "BeamBlock", beam_blocks),
        ("plants.beam_block", "bank_update", beam_kernels),
        ("plants.beam_block", "bank_arrays", beam_kernels),
        ("plants.beam_block", "TABLE_I", parameters),
        ("plants.modal_block", "ModalBeam", modes_blocks),
        ("plants.modal_block", "compliance_coefficients", modes_blocks),
        ("plants.fd_block", "FiniteDifferenceBeam", fd_blocks),
    ],
)
def test_old_path_warns_and_gives_the_same_object(old: str, name: str, new: object) -> None:
    module = importlib.import_module(old)
    with pytest.warns(DeprecationWarning, match=f"import {name} from {new.__name__}"):
        found = getattr(module, name)
    assert found is getattr(new, name)


def test_a_name_the_new_module_lacks_is_an_attribute_error() -> None:
    module = importlib.import_module("plants.beam_block")
    with pytest.raises(AttributeError), pytest.warns(DeprecationWarning):
        module.no_such_name  # noqa: B018
