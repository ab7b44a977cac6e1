"""Shared test configuration. Area-specific helpers live in tests/helpers_<area>.py."""
import os

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "2")


@pytest.fixture(autouse=True)
def _torch_threads():
    # Keep tests deterministic and polite on 2-core CI machines; no-op where torch is not used.
    import sys

    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(2)
    yield
