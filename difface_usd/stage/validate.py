"""``difface validate``: USD's own validators plus the difface contract, one problem per line.

Our checks reuse the reader, so validation and processing cannot disagree: the audio resolves and
decodes, the APIs sit on the right prim types, keyframes fall inside the shot, the mesh matches
the model, and a result layer attached as a sublayer can actually override the animation.
"""
from __future__ import annotations

from dataclasses import dataclass

from pxr import Usd, UsdValidation

from difface_usd.errors import DifaceError
from difface_usd.stage import names
from difface_usd.stage.edits import read_edits
from difface_usd.stage.layers import shadowing_opinions
from difface_usd.stage.models import face_config
from difface_usd.stage.request import Target, api_prims, read_target, target_prims


@dataclass(frozen=True)
class Problem:
    severity: str        # "error" or "warning"
    where: str           # prim path or file
    message: str
    check: str           # validator name

    def __str__(self) -> str:
        return f"{self.severity.upper():7} {self.where}: {self.message} [{self.check}]"

    def as_dict(self) -> dict:
        return {"severity": self.severity, "where": self.where, "message": self.message, "check": self.check}


def _split(message: str) -> tuple[str, str]:
    """Our error messages start with the prim or file they name."""
    where, _, rest = message.partition(": ")
    return (where, rest) if rest else ("", message)


def usd_problems(stage: Usd.Stage) -> list[Problem]:
    registry = UsdValidation.ValidationRegistry()
    context = UsdValidation.ValidationContext(registry.GetOrLoadAllValidators())
    problems = []
    for error in context.Validate(stage):
        if error.GetType() not in (UsdValidation.ValidationErrorType.Error, UsdValidation.ValidationErrorType.Warn):
            continue
        sites = [str(site.GetPrim().GetPath()) if site.IsPrim() else
                 (site.GetLayer().identifier if site.GetLayer() else "") for site in error.GetSites()]
        severity = "error" if error.GetType() == UsdValidation.ValidationErrorType.Error else "warning"
        problems.append(Problem(severity, ", ".join(s for s in sites if s) or stage.GetRootLayer().identifier,
                                error.GetMessage(), str(error.GetIdentifier())))
    return problems


def _topology(target: Target, model: str | None) -> list[Problem]:
    if target.face is None:
        return []
    try:
        config = face_config(target.settings.model or model)
    except DifaceError as exc:
        return [Problem("warning", target.face.path, f"topology not checked: {exc}", "difface:Topology")]
    if config is None:
        return []
    if int(config["n_vertices"]) != len(target.face.rest):
        return [Problem("error", target.face.path, f"mesh has {len(target.face.rest)} points, the face model "
                        f"expects {config['n_vertices']}", "difface:Topology")]
    return []


def _binding(stage: Usd.Stage, target: Target) -> list[Problem]:
    """A bound mesh has any topology; its binding must belong to it."""
    from difface_usd.stage.binding import read_binding

    try:
        read_binding(stage.GetPrimAtPath(target.face.path))
    except DifaceError as exc:
        return [Problem("error", *_split(str(exc)), "difface:Binding")]
    return []


def difface_problems(stage: Usd.Stage, model: str | None = None) -> list[Problem]:
    faces, heads, wrong = api_prims(stage)
    problems = [Problem("error", *_split(m), "difface:ApiPrimType") for m in wrong]
    if not faces and not heads and not wrong:
        problems.append(Problem("warning", stage.GetRootLayer().identifier,
                                "no prim has DiffaceFaceAPI or DiffaceHeadAPI", "difface:Targets"))
    root = stage.GetRootLayer()
    try:
        pairs = target_prims(faces, heads)
    except DifaceError as exc:
        return problems + [Problem("error", *_split(str(exc)), "difface:Targets")]
    for face, head in pairs:
        driver = face if face is not None else head
        try:
            target = read_target(stage, driver, face, head)          # audio resolves and decodes
        except DifaceError as exc:
            problems.append(Problem("error", *_split(str(exc)), "difface:Target"))
            continue
        problems += _binding(stage, target) if face is not None and face.HasAPI(names.BINDING_API) \
            else _topology(target, model)
        try:
            read_edits([p for p in (face, head) if p is not None], target.shot,
                       len(target.face.rest) if target.face else None, set())
        except DifaceError as exc:
            problems.append(Problem("error", *_split(str(exc)), "difface:Edits"))
        props = ([f"{target.face.path}.points", f"{target.face.path}.extent"] if target.face else []) + \
                ([f"{target.head.path}.xformOpOrder"] if target.head else [])
        for where in shadowing_opinions([root], props):
            problems.append(Problem("error", where.split(" in ")[0], f"authored in the root layer "
                                    f"{root.realPath}: a result sublayer cannot override it", "difface:Overridable"))
    return problems


def validate_stage(stage: Usd.Stage, model: str | None = None) -> list[Problem]:
    return usd_problems(stage) + difface_problems(stage, model)
