"""One-way data flow: the engine never imports pxr, the stage side never imports torch."""
import subprocess
import sys

import pytest


def _modules_after(code: str) -> set[str]:
    out = subprocess.run(
        [sys.executable, "-c", code + "\nimport sys; print('\\n'.join(sys.modules))"],
        check=True, capture_output=True, text=True,
    ).stdout
    return set(out.split())


def test_package_import_is_light():
    mods = _modules_after("import difface_usd")
    assert "torch" not in mods and "pxr" not in mods


@pytest.mark.parametrize(
    "module", ["difface_usd.engine.api", "difface_usd.engine.training", "difface_usd.engine.audio.whisper"]
)
def test_engine_does_not_import_pxr(module):
    mods = _modules_after(f"import {module}")
    assert "torch" in mods  # the check is meaningful: the engine really loaded
    assert not any(m == "pxr" or m.startswith("pxr.") for m in mods)


@pytest.mark.parametrize("module", ["difface_usd.stage", "hydra_preview"])
def test_stage_side_does_not_import_torch(module):
    pytest.importorskip(module)
    mods = _modules_after(f"import {module}")
    assert "torch" not in mods
