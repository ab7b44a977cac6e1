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
