"""Render docs/schema_reference.md from usd_schemas/schema.usda (a test keeps the two in step).

    python -m difface_usd.stage.schema_doc > docs/schema_reference.md
"""
from __future__ import annotations

import textwrap

from pxr import Sdf

from difface_usd_schemas import SCHEMA_SOURCE

HEADER = """\
# difface schema reference

Generated from `usd_schemas/schema.usda` by `python -m difface_usd.stage.schema_doc`; do not edit
by hand (`tests/test_usd_schema_doc.py` fails when this page and the schema disagree).

Make the schemas visible to a DCC or farm job with `eval "$(difface env)"` (sets
`PXR_PLUGINPATH_NAME`); inside Python, `import difface_usd.stage` registers them.
"""


def _text(doc: str) -> str:
    return " ".join(textwrap.dedent(doc).split())


def _fallback(prop: Sdf.PropertySpec) -> str:
    if isinstance(prop, Sdf.RelationshipSpec):
        return "(relationship)"
    if not prop.HasDefaultValue():
        return "none (time samples only)"
    value = prop.default
    if isinstance(value, Sdf.AssetPath):
        return f"`@{value.path}@`"
    if isinstance(value, str):
        return f'`"{value}"`'
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    return f"`{value}`"


def _type(prop: Sdf.PropertySpec) -> str:
    if isinstance(prop, Sdf.RelationshipSpec):
        return "rel"
    uniform = "uniform " if prop.variability == Sdf.VariabilityUniform else ""
    return f"{uniform}{prop.typeName}"


def _property_table(cls: Sdf.PrimSpec, prefix: str) -> list[str]:
    rows = ["| property | type | fallback | allowed | description |", "| --- | --- | --- | --- | --- |"]
    for prop in sorted(cls.properties, key=lambda p: p.name):
        allowed = ", ".join(f"`{t}`" for t in prop.GetInfo("allowedTokens")) \
            if prop.HasInfo("allowedTokens") else ""
        rows.append(f"| `{prefix}{prop.name}` | `{_type(prop)}` | {_fallback(prop)} | {allowed} | "
                    f"{_text(prop.documentation)} |")
    return rows


def render() -> str:
    layer = Sdf.Layer.FindOrOpen(str(SCHEMA_SOURCE))
    lines = [HEADER, _text(layer.comment or layer.documentation), ""]
    for cls in layer.rootPrims:
        if cls.name == "GLOBAL":
            continue
        data = dict(cls.customData)
        kind = {"singleApply": "single-apply API", "multipleApply": "multiple-apply API"}[data["apiSchemaType"]]
        lines += [f"## {cls.name}", "", f"*{kind}*" + (
            f", applies to: {', '.join(data['apiSchemaCanOnlyApplyTo'])}" if "apiSchemaCanOnlyApplyTo" in data
            else ""), ""]
        builtin = cls.GetInfo("apiSchemas").prependedItems if cls.HasInfo("apiSchemas") else []
        lines += [_text(cls.documentation), ""]
        if builtin:
            lines += [f"Includes: {', '.join(f'[{b}](#{b.lower()})' for b in builtin)}.", ""]
        prefix = ""
        if data["apiSchemaType"] == "multipleApply":
            prefix = f"{data['propertyNamespacePrefix']}:<name>:"
            lines += [f"Apply as `{cls.name}:<name>`; properties are `{prefix}<property>`.", ""]
        if cls.properties:
            lines += _property_table(cls, prefix) + [""]
    return "\n".join(lines).rstrip() + "\n"


if __name__ == "__main__":
    print(render(), end="")
