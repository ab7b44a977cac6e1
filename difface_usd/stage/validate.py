"""``difface validate``: USD's own validators plus the difface contract, one problem per line.

Our checks reuse the reader, so validation and processing cannot disagree: the audio resolves and
decodes, settings are finite, in range and allowed tokens, the APIs sit on the right prim types,
keyframes fall inside the shot, the mesh matches the model, a result layer attached as a sublayer
can actually override the animation, and the newest result in the stack is the one that shows.
"""
from __future__ import annotations

from dataclasses import dataclass

from pxr import Usd, UsdValidation

from difface_usd.errors import DiffaceError
from difface_usd.stage import names
from difface_usd.stage.composition import result_layers_for, shadows
from difface_usd.stage.edits import read_edits
from difface_usd.stage.layers import shadowing_opinions
from difface_usd.stage.models import face_config
from difface_usd.stage.request import Target, api_prims, read_target, target_prims
from difface_usd.stage.skel import skel_problems, weights_only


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


def _topology(target: Target, model: str | None, retargetable: bool = False) -> list[Problem]:
    """``retargetable``: output blendShapes, so another topology is driven through ARKit weights."""
    if target.face is None or retargetable:
        return []
    try:
        config = face_config(target.settings.model or model)
    except DiffaceError as exc:
        return [Problem("warning", target.face.path, f"topology not checked: {exc}", "difface:Topology")]
    if config is None:
        return []
    expected = int(config["architecture"]["n_vertices"])
    if expected != len(target.face.rest):
        return [Problem("error", target.face.path, f"mesh has {len(target.face.rest)} points, the face model "
                        f"expects {expected}", "difface:Topology")]
    return []


def _binding(stage: Usd.Stage, target: Target) -> list[Problem]:
    """A bound mesh has any topology; its binding must belong to it."""
    from difface_usd.stage.binding import read_binding

    try:
        read_binding(stage.GetPrimAtPath(target.face.path))
    except DiffaceError as exc:
        return [Problem("error", *_split(str(exc)), "difface:Binding")]
    return []


def _shadowed_result(stage: Usd.Stage, target: Target) -> list[Problem]:
    """The newest result layer of ``target`` in the stack must be what the composed stage shows."""
    results = result_layers_for(stage, target.driver)
    if not results:
        return []
    props = ([(f"{target.face.path}.points", target.shot.start)] if target.face else []) + \
            ([(f"{target.head.path}.{names.ORIENT_OP}", target.shot.start)] if target.head else [])
    return [Problem("error", shadow.prop.rsplit(".", 1)[0], str(shadow).split(": ", 1)[1], "difface:ShadowedResult")
            for shadow in shadows(stage, results[0], props)]


def difface_problems(stage: Usd.Stage, model: str | None = None) -> list[Problem]:
    faces, heads, wrong = api_prims(stage)
    problems = [Problem("error", *_split(m), "difface:ApiPrimType") for m in wrong]
    if not faces and not heads and not wrong:
        problems.append(Problem("warning", stage.GetRootLayer().identifier,
                                "no prim has DiffaceFaceAPI or DiffaceHeadAPI", "difface:Targets"))
    root = stage.GetRootLayer()
    try:
        pairs = target_prims(faces, heads)
    except DiffaceError as exc:
        return problems + [Problem("error", *_split(str(exc)), "difface:Targets")]
    for face, head in pairs:
        driver = face if face is not None else head
        try:
            target = read_target(stage, driver, face, head)          # audio resolves and decodes
        except DiffaceError as exc:
            problems.append(Problem("error", *_split(str(exc)), "difface:Target"))
            continue
        problems += _binding(stage, target) if face is not None and face.HasAPI(names.BINDING_API) \
            else _topology(target, model, face is not None and weights_only(face))
        problems += _shadowed_result(stage, target)
        try:
            read_edits([p for p in (face, head) if p is not None], target.shot,
                       len(target.face.rest) if target.face else None, set())
        except DiffaceError as exc:
            problems.append(Problem("error", *_split(str(exc)), "difface:Edits"))
        props = ([f"{target.face.path}.points", f"{target.face.path}.extent"] if target.face else []) + \
                ([f"{target.head.path}.xformOpOrder"] if target.head else [])
        for where in shadowing_opinions([root], props):
            problems.append(Problem("error", where.split(" in ")[0], f"authored in the root layer "
                                    f"{root.realPath}: a result sublayer cannot override it", "difface:Overridable"))
    return problems


def skel_binding_problems(stage: Usd.Stage) -> list[Problem]:
    errors, warnings = skel_problems(stage)
    return ([Problem("error", *_split(m), "difface:SkelBinding") for m in errors] +
            [Problem("warning", *_split(m), "difface:SkelBinding") for m in warnings])


def validate_stage(stage: Usd.Stage, model: str | None = None) -> list[Problem]:
    return usd_problems(stage) + difface_problems(stage, model) + skel_binding_problems(stage)
