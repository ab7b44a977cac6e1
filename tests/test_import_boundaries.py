"""One-way data flow: the engine never imports pxr, the stage side never imports torch.

Every module of each package is imported (found by walking the package, so a new module is
covered the day it is added) in a fresh interpreter; an import that fails fails the test.
"""
import subprocess
import sys

import pytest

WALK = """
import importlib, pkgutil, sys
names = []
for root in {roots!r}:
    package = importlib.import_module(root)
    names.append(root)
    if {walk!r} and hasattr(package, "__path__"):
        names += [m.name for m in pkgutil.walk_packages(package.__path__, root + ".")]
for name in names:
    importlib.import_module(name)
print("MODULES", " ".join(names))
print("LOADED", " ".join(sys.modules))
"""


def _import_all(*roots: str, walk: bool = True) -> tuple[list[str], set[str]]:
    """(the modules walked, every module loaded after importing them all)."""
    code = WALK.format(roots=roots, walk=walk)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    lines = dict(line.split(" ", 1) for line in out.stdout.splitlines() if line.startswith(("MODULES", "LOADED")))
    return lines["MODULES"].split(), set(lines["LOADED"].split())


def _has(loaded: set[str], package: str) -> bool:
    return any(m == package or m.startswith(package + ".") for m in loaded)


def test_package_import_is_light():
    _, loaded = _import_all("difface_usd", walk=False)
    assert not _has(loaded, "torch") and not _has(loaded, "pxr")


def test_engine_does_not_import_pxr():
    walked, loaded = _import_all("difface_usd.engine")
    assert {"difface_usd.engine.api", "difface_usd.engine.training", "difface_usd.engine.audio.whisper",
            "difface_usd.engine.models.face"} <= set(walked)   # the walk really went into sub-packages
    assert _has(loaded, "torch")   # the check is meaningful: the engine really loaded
    assert not _has(loaded, "pxr")


@pytest.mark.parametrize("root", ["difface_usd.stage", "hydra_preview"])
def test_stage_side_does_not_import_torch(root):
    walked, loaded = _import_all(root)
    assert len(walked) > 3 and _has(loaded, "pxr")
    assert not _has(loaded, "torch")
