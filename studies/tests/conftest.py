"""The studies' tests: ``studies`` imported as the package it is, from the checkout, without touching ``sys.path``."""

import importlib
import importlib.util
import os
import sys
from pathlib import Path

if os.environ.get("PYTEST_XDIST_WORKER"):  # one torch thread per xdist worker, as in the package's tests
    os.environ.setdefault("OMP_NUM_THREADS", "1")
if "SB3_LOGDIR" not in os.environ:  # one folder for SB3's dated log folders, removed at the end (as tests/conftest.py)
    import atexit
    import shutil
    import tempfile

    os.environ["SB3_LOGDIR"] = tempfile.mkdtemp(prefix="sb3-test-logs-")
    atexit.register(shutil.rmtree, os.environ["SB3_LOGDIR"], True)

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _register_studies() -> None:
    if "studies" in sys.modules:
        return
    spec = importlib.util.spec_from_file_location("studies", ROOT / "studies" / "__init__.py",
                                                  submodule_search_locations=[str(ROOT / "studies")])
    module = importlib.util.module_from_spec(spec)
    sys.modules["studies"] = module
    spec.loader.exec_module(module)


_register_studies()


def pytest_collection_modifyitems(items):
    """Every test here is a study's: ``-m study`` selects them, ``-m "not study"`` leaves them out."""
    here = Path(__file__).resolve().parent
    for item in items:
        if here in Path(item.fspath).resolve().parents:
            item.add_marker(pytest.mark.study)


@pytest.fixture(scope="session")
def load_study():
    """``load_study("open_loop_gait")``: the module ``studies.open_loop_gait``, freshly executed."""

    def _load(name):
        module = importlib.import_module(f"studies.{name}")
        return importlib.reload(module)

    return _load

