"""A block type that ends the process building it, installed as a real plugin distribution
(dist-info on sys.path) so that spawned Dask workers find it by its entry point too."""

from __future__ import annotations

import os
import sys

import pytest

from blocks import registry

KILLER_MODULE = '''
import os

from blocks import Param
from blocks.library.sources import Constant


class ExitInWorker(Constant):
    """A constant whose build ends its process when `die` is set, except in the test's own."""

    type_name = "test_exit_in_worker"
    die = Param(False, "end the process at build", kind="bool")

    def bind(self, wiring):
        if self.die and os.getpid() != int(os.environ["LTVFF_TEST_PARENT_PID"]):
            os._exit(1)
        return self
'''


@pytest.fixture
def killer_block(tmp_path_factory, monkeypatch):
    """The type name of the killing block, available here and in any worker started now."""
    root = tmp_path_factory.mktemp("killer_plugin")
    (root / "ltvff_test_killer.py").write_text(KILLER_MODULE)
    info = root / "ltvff_test_killer-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: ltvff-test-killer\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[ltvff.blocks]\ntest_exit_in_worker = ltvff_test_killer:ExitInWorker\n"
    )
    monkeypatch.syspath_prepend(str(root))
    monkeypatch.setenv("LTVFF_TEST_PARENT_PID", str(os.getpid()))
    registry._entry_points.cache_clear()
    yield "test_exit_in_worker"
    registry._entry_points.cache_clear()
    registry._REGISTERED.pop("test_exit_in_worker", None)
    sys.modules.pop("ltvff_test_killer", None)
