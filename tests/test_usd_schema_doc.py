"""docs/schema_reference.md is generated from schema.usda and must not drift from it."""
from pathlib import Path

from difface_usd.stage.schema_doc import render

DOC = Path(__file__).resolve().parent.parent / "docs" / "schema_reference.md"


def test_schema_reference_is_current():
    assert DOC.read_text() == render(), (
        "docs/schema_reference.md is stale: run `python -m difface_usd.stage.schema_doc > docs/schema_reference.md`")


def test_reference_lists_every_property():
    text = render()
    for name in ("difface:audio", "difface:pivot", "difface:edit:<name>:points", "difface:edit:<name>:ranges"):
        assert f"`{name}`" in text


def test_pipeline_recipe_snippets_parse():
    """Every usda snippet in docs/pipeline.md is valid usda (with `[...]` standing for data)."""
    import re

    from pxr import Sdf

    text = (DOC.parent / "pipeline.md").read_text()
    snippets = re.findall(r"```usda\n(.*?)```", text, flags=re.S)
    assert len(snippets) == 4
    for snippet in snippets:
        layer = Sdf.Layer.CreateAnonymous(".usda")
        assert layer.ImportFromString(snippet.replace("[...]", "[]")), snippet
