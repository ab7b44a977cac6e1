"""Token values a schema allows, read from the schema registry (one source: ``schema.usda``).

``allowed_tokens`` is the one place that reads ``allowedTokens``; the reader validates authored
tokens with it, and the CLI may derive its choices from it.
"""
from __future__ import annotations

import functools

from pxr import Usd

from difface_usd.errors import DiffaceError, StageError


@functools.cache
def allowed_tokens(schema_name: str, property_name: str) -> tuple[str, ...]:
    """The ``allowedTokens`` of ``property_name`` in the applied API (or concrete) schema ``schema_name``.

    For a multiple-apply schema, ``property_name`` may be the base name (``"part"`` of
    ``DiffaceEditAPI`` means ``difface:edit:__INSTANCE_NAME__:part``). Raises ``LookupError`` for
    a schema or property the registry does not know (a programming error, not a user one).
    """
    registry = Usd.SchemaRegistry()
    definition = (registry.FindAppliedAPIPrimDefinition(schema_name)
                  or registry.FindConcretePrimDefinition(schema_name))
    if definition is None:
        raise LookupError(f"schema {schema_name} is not registered")
    for name in definition.GetPropertyNames():
        base = (Usd.SchemaRegistry.GetMultipleApplyNameTemplateBaseName(name)
                if Usd.SchemaRegistry.IsMultipleApplyNameTemplate(name) else name)
        if property_name in (name, base):
            attr = definition.GetAttributeDefinition(name)
            tokens = attr.GetMetadata("allowedTokens") if attr else None
            if not tokens:
                raise LookupError(f"{schema_name}.{name} has no allowedTokens")
            return tuple(str(t) for t in tokens)
    raise LookupError(f"{schema_name} has no property {property_name}")


def check_token(value: str, *, schema: str, prop: str, where: str,
                error: type[DiffaceError] = StageError) -> str:
    """``value`` when the schema allows it, else ``error`` naming ``where`` and the allowed tokens."""
    allowed = allowed_tokens(schema, prop)
    if value not in allowed:
        raise error(f"{where}: {value!r} is not one of the allowed tokens {', '.join(allowed)}")
    return value
