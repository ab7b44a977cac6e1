"""The charter's shape rules, checked with ``ast`` over the product's code (difface_usd, hydra_preview,
cli): no function longer than 80 lines, no call of our own code with more than 5 positional
arguments (calls into other libraries, e.g. OpenImageIO's, keep those libraries' signatures).

``EXEMPT``: engine/api.py and engine/sampling.py are being rewritten for speed under issue #12,
which owns their shape (``_Job.plan``, ``_edited_x0``, ``sample``); remove them from the set
once that lands.
"""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("difface_usd", "hydra_preview", "cli")
EXEMPT = {"difface_usd/engine/api.py", "difface_usd/engine/sampling.py"}
MAX_LINES = 80
MAX_POSITIONAL = 5


def _modules() -> dict[str, ast.Module]:
    files = sorted(p for package in PACKAGES for p in (ROOT / package).rglob("*.py"))
    return {str(p.relative_to(ROOT)): ast.parse(p.read_text(), str(p)) for p in files}


def _own_names(modules) -> set[str]:
    """Every function and class name defined in the product."""
    return {n.name for tree in modules.values() for n in ast.walk(tree)
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))}


def _external_names(tree: ast.Module) -> set[str]:
    """Names a module binds by importing from outside the product (``import numpy as np``,
    ``from OpenImageIO import ImageBufAlgo as IBA``)."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.asname or a.name.split(".")[0] for a in node.names
                      if not a.name.startswith(("difface_", "hydra_preview"))}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and not (node.module or "").startswith(
                ("difface_", "hydra_preview")):
            names |= {a.asname or a.name for a in node.names}
    return names


def _called_name(call: ast.Call, external: set[str]) -> str | None:
    """The name of the function called, None for a call into another library."""
    func = call.func
    if isinstance(func, ast.Name):
        return None if func.id in external else func.id
    root = func
    while isinstance(root, ast.Attribute):
        root = root.value
    if isinstance(func, ast.Attribute) and not (isinstance(root, ast.Name) and root.id in external):
        return func.attr
    return None


def test_the_walk_sees_the_product():
    modules = _modules()
    assert len(modules) > 80 and "difface_usd/engine/training.py" in modules and EXEMPT <= set(modules)


def test_no_function_over_80_lines():
    long = [f"{path}:{node.lineno} {node.name} ({node.end_lineno - node.lineno + 1} lines)"
            for path, tree in _modules().items() if path not in EXEMPT
            for node in ast.walk(tree) if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
            and node.end_lineno - node.lineno + 1 > MAX_LINES]
    assert not long, long


def test_no_call_of_our_code_with_more_than_5_positional_arguments():
    modules = _modules()
    own = _own_names(modules)
    calls = [f"{path}:{node.lineno} {ast.unparse(node.func)} ({len(node.args)} positional)"
             for path, tree in modules.items() if path not in EXEMPT
             for node in ast.walk(tree) if isinstance(node, ast.Call)
             and len(node.args) > MAX_POSITIONAL and _called_name(node, _external_names(tree)) in own]
    assert not calls, calls
