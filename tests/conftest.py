"""Shared test configuration and fixtures. Area-specific helpers live in tests/helpers_<area>.py."""
import os
import sys

import pytest

# One torch thread everywhere (the one place the suite sets it): the engine tests run tiny models,
# and on a shared 2-core machine more threads oversubscribe OpenMP (measured: 2 threads under
# load made the training fixture ~15x slower). The variable is read when torch is first imported,
# which also covers helpers that train from module- or session-scoped fixtures; the fixture
# below undoes a test (e.g. `difface train --threads N` in-process) that changed it.
TORCH_THREADS = 1
os.environ["OMP_NUM_THREADS"] = str(TORCH_THREADS)


@pytest.fixture(autouse=True)
def _torch_threads():
    yield
    if "torch" in sys.modules:   # no-op where torch is not used
        sys.modules["torch"].set_num_threads(TORCH_THREADS)


@pytest.fixture(scope="session")
def tiny_model(tmp_path_factory):
    """Folder with a tiny face + head model trained once per session (helpers_usd.tiny_model_dir)."""
    from helpers_usd import tiny_model_dir

    return tiny_model_dir(tmp_path_factory.getbasetemp())
