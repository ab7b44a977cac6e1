"""Bind the model's template head to any character head mesh, and carry motion across the binding.

Pure geometry (numpy, scipy, trimesh): no pxr, no torch, so the engine side, the stage side and
DCC scripts can all use it. ``bind()`` fits once per asset; ``Binding.transfer`` maps deformed
template points onto the character every frame. The USD storage is in ``difface_usd.stage.binding``.
"""
from __future__ import annotations

from difface_usd.characters.binding import Binding, bind
from difface_usd.characters.mesh import CharacterMesh

__all__ = ["Binding", "CharacterMesh", "bind"]
