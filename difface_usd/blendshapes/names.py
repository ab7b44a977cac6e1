"""Which rig target each ARKit weight channel drives: exact names, Live Link capitalisation, name maps.

A name map is a JSON object from ARKit names to the rig's target names, e.g.
``{"jawOpen": "JawOpen", "mouthClose": "CTRL_expressions_mouthLipsTogether"}``. It may cover a
subset of the 52 channels; channels it leaves out fall back to matching by name. Targets no
channel drives are reported, never guessed.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from difface_usd.assets.arkit import ARKIT_INDEX, ARKIT_NAMES
from difface_usd.errors import DiffaceError


class NameMapError(DiffaceError):
    """A name map file is unreadable or maps names that cannot be used."""


def livelink_name(arkit: str) -> str:
    """Live Link Face's spelling of an ARKit channel: the first letter capitalised (``JawOpen``)."""
    return arkit[:1].upper() + arkit[1:]


@dataclass(frozen=True)
class NameMap:
    """ARKit channel -> rig target name, for the channels the map names."""

    mapping: dict[str, str]
    source: str = ""

    def __post_init__(self):
        where = self.source or "name map"
        unknown = sorted(set(self.mapping) - set(ARKIT_NAMES))
        if unknown:
            raise NameMapError(f"{where}: {', '.join(unknown)} {'is' if len(unknown) == 1 else 'are'} not ARKit "
                               f"blendshape names (keys must be ARKit names such as jawOpen, values the rig's)")
        bad = sorted(k for k, v in self.mapping.items() if not isinstance(v, str) or not v)
        if bad:
            raise NameMapError(f"{where}: {', '.join(bad)} must map to a non-empty target name string")
        seen: dict[str, str] = {}
        for arkit, target in self.mapping.items():
            if target in seen:
                raise NameMapError(f"{where}: {seen[target]} and {arkit} both map to {target}; "
                                   "one rig target can take one channel")
            seen[target] = arkit


def load_name_map(path: str | os.PathLike) -> NameMap:
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise NameMapError(f"{path}: cannot read name map ({exc})") from exc
    except json.JSONDecodeError as exc:
        raise NameMapError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(data, dict) or not data:
        raise NameMapError(f"{path}: a name map is a non-empty JSON object {{\"jawOpen\": \"TargetName\", ...}}")
    return NameMap(dict(data), str(path))


@dataclass(frozen=True)
class Matching:
    """How the 52 channels land on a rig's targets (``targets`` in the rig's order)."""

    targets: tuple[str, ...]
    channel_of: dict[str, str]                  # rig target -> ARKit channel driving it
    unmapped: tuple[str, ...] = field(default=())   # rig targets no channel drives

    @property
    def missing(self) -> tuple[str, ...]:
        """ARKit channels with no target on this rig (their weights are dropped)."""
        driven = set(self.channel_of.values())
        return tuple(n for n in ARKIT_NAMES if n not in driven)

    def channel_indices(self) -> list[int]:
        """ARKit index of every driven target, in ``driven_targets`` order."""
        return [ARKIT_INDEX[self.channel_of[t]] for t in self.driven_targets]

    @property
    def driven_targets(self) -> tuple[str, ...]:
        return tuple(t for t in self.targets if t in self.channel_of)

    def report(self) -> dict:
        return {"driven": len(self.channel_of), "unmappedTargets": list(self.unmapped),
                "missingChannels": list(self.missing)}


def match_targets(targets: list[str] | tuple[str, ...], name_map: NameMap | None = None,
                  where: str = "rig") -> Matching:
    """Match rig ``targets`` to ARKit channels: the map first, then exact, then case-insensitive names.

    Raises ``NameMapError`` naming ``where`` when the map names targets the rig lacks, or when no
    target at all takes an ARKit channel.
    """
    targets = tuple(str(t) for t in targets)
    present = set(targets)
    channel_of: dict[str, str] = {}
    mapped = dict(name_map.mapping) if name_map else {}
    absent = sorted(t for t in mapped.values() if t not in present)
    if absent:
        raise NameMapError(f"{where}: the name map {name_map.source} names target(s) {', '.join(absent)} "
                           f"that the rig does not have (it has {len(targets)}: {', '.join(targets[:6])}"
                           f"{', ...' if len(targets) > 6 else ''})")
    for arkit, target in mapped.items():
        channel_of[target] = arkit
    by_lower = {n.lower(): n for n in ARKIT_NAMES}
    taken = set(channel_of.values())
    for target in targets:
        if target in channel_of:
            continue
        arkit = target if target in ARKIT_INDEX else by_lower.get(target.lower())
        if arkit is not None and arkit not in taken:
            channel_of[target] = arkit
            taken.add(arkit)
    if not channel_of:
        raise NameMapError(f"{where}: none of its {len(targets)} blendshape target(s) is an ARKit name "
                           f"({', '.join(targets[:6]) or 'no targets'}); give a name map "
                           "(difface:blendShapeNameMap) that maps ARKit names to them")
    return Matching(targets, channel_of, tuple(t for t in targets if t not in channel_of))
