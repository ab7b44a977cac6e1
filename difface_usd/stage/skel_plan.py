"""Blendshape output of one target: read its rig and output mode, solve the weights of a result.

``plan_skel`` runs with the other reads, before any sampling, so a bad rig, name map or output
mode fails the run before anything is written. Two cases:

- the mesh has the model's topology (the rigged default head): the weights are solved on the
  rig's own targets (those an ARKit channel drives) around the mesh's rest pose, so re-posing the
  rig from them gives the closest points its shapes can make;
- any other character with ARKit-named (or name-mapped) targets is *retargeted*: synthesis runs
  on the model's own template (the default head), the 52 ARKit weights are solved there, and each
  drives the character's target of that channel. No points are written for it.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
from pxr import Usd, UsdSkel, Vt

from difface_usd.assets import default_head
from difface_usd.assets.healing import healed_head
from difface_usd.blendshapes.names import Matching
from difface_usd.blendshapes.solver import WeightSolver, fit_error
from difface_usd.errors import StageError
from difface_usd.stage.edits import PartPlan
from difface_usd.stage.skel import (BLENDSHAPES, BOTH, POINTS, Rig, RigError, bound_weights, read_output_mode,
                                     read_rig, rig_matching)
from difface_usd.stage.skel_writer import SkelResult, animation_path
from difface_usd.topology import same_order


@dataclass
class SkelPlan:
    mode: str
    rig: Rig
    matching: Matching
    basis: np.ndarray               # [K, V, 3] offsets of the driven targets
    rest: np.ndarray                # [V, 3] the mesh's rest points
    rest_pose: tuple                # the skeleton's rest (translations, rotations, scales)
    retarget: bool = False          # set once the model is known (needs_retarget)
    current: np.ndarray | None = None   # [N, K] the bound weights now, for frames an edit keeps

    def needs_retarget(self, face_model) -> bool:
        """False when the mesh matches ``face_model``'s template; True for another character, which
        is driven through the default head's ARKit targets (the model must speak on the default head)."""
        if face_model is None:
            return False
        template = np.asarray(face_model.template, np.float32)
        if same_order(template, self.rest):
            return False
        head = default_head()
        if not same_order(head.points, template):
            raise RigError(f"{self.rig.mesh}: has {len(self.rest)} points, not the {len(template)} of the face model "
                           f"{face_model.path}, whose template is not the default head: no ARKit targets to solve on")
        if self.mode == BOTH:
            raise RigError(f"{self.rig.mesh}: difface:output both also writes points, which needs the model's "
                           f"{len(template)}-point topology; use blendShapes for this character")
        return True

    @property
    def replaces_points(self) -> bool:
        """Output "blendShapes": the weights deform the mesh, no points are written."""
        return self.mode == BLENDSHAPES

    def fingerprint(self) -> dict:
        digest = hashlib.sha256(np.ascontiguousarray(self.basis).tobytes()).hexdigest()
        return {"mode": self.mode, "retarget": self.retarget, "skeleton": self.rig.skeleton, "targets": list(self.matching.driven_targets),
                "channels": [self.matching.channel_of[t] for t in self.matching.driven_targets], "basis": digest}

    def written_properties(self) -> list[str]:
        return [f"{self.rig.skeleton}.skel:animationSource"] if self.mode != BOTH else []

    def result(self, points: np.ndarray, host: str, part: PartPlan | None = None) -> SkelResult:
        """The weights of ``points`` [S, N, V, 3] for this rig, as the writer takes them. Frames
        an edit keeps (``part``) keep their current weights bit for bit instead of a re-solve."""
        if self.retarget:        # points are on the default head: solve there, one column per driven channel
            head = healed_head()       # the targets the engine's healed blinks are made of
            solver = WeightSolver(head.basis()[self.matching.channel_indices()], head.points)
        else:
            solver = WeightSolver(self.basis, self.rest)
        weights = solver.solve(points)
        fit = fit_error(solver, points, weights, solver.region)
        if part is not None and part.current is not None and self.current is not None:
            keep = ~part.regenerate
            weights[:, keep] = self.current[keep]
        translations, rotations, scales = self.rest_pose
        return SkelResult(mesh=self.rig.mesh, skeleton=self.rig.skeleton, animation=animation_path(host),
                          shape_names=self.matching.driven_targets, joints=Vt.TokenArray(list(self.rig.joints)),
                          translations=translations, rotations=rotations, scales=scales, weights=weights,
                          bind=self.mode != BOTH,
                          provenance={"output": self.mode, "retarget": self.retarget, "targets": len(solver.basis),
                                      "ridge": solver.config.ridge, "sparsity": solver.config.sparsity,
                                      "fitMeanMm": fit.mean_mm, "fitMaxMm": fit.max_mm})


def _rest_pose(stage: Usd.Stage, rig: Rig) -> tuple:
    skeleton = UsdSkel.Skeleton(stage.GetPrimAtPath(rig.skeleton))
    rest = skeleton.GetRestTransformsAttr().Get()
    if rest is None or len(rest) != len(rig.joints):
        raise RigError(f"{rig.skeleton}: needs one restTransforms entry per joint ({len(rig.joints)})")
    return UsdSkel.DecomposeTransforms(rest)


def _check_no_point_cache(mesh: Usd.Prim) -> None:
    """Animated points from another layer would hide the blendshape animation in every DCC."""
    points = mesh.GetAttribute("points")
    if points.GetNumTimeSamples():
        layer = points.GetPropertyStack(points.GetTimeSamples()[0])[0].layer
        raise StageError(f"{mesh.GetPath()}: points are time-sampled in {layer.realPath or layer.identifier}, which "
                         "would hide the blendshape animation; detach that result, or set difface:output to both")


def plan_skel(stage: Usd.Stage, mesh_path: str, rest: np.ndarray, times: np.ndarray) -> SkelPlan | None:
    """The blendshape plan of a DiffaceFaceAPI mesh on the shot ``times``, None when it outputs points only."""
    mesh = stage.GetPrimAtPath(mesh_path)
    mode = read_output_mode(mesh)
    if mode == POINTS:
        return None
    rig = read_rig(mesh)
    matching = rig_matching(mesh, rig)
    if mode != BOTH:
        _check_no_point_cache(mesh)
    offsets = rig.offsets(stage, len(rest))
    driven = [rig.targets.index(t) for t in matching.driven_targets]
    bound = bound_weights(mesh, times)
    current = bound[1] if bound is not None and bound[0] == matching.driven_targets else None
    return SkelPlan(mode=mode, rig=rig, matching=matching, basis=offsets[driven], rest=np.asarray(rest, np.float32),
                    rest_pose=_rest_pose(stage, rig), current=current)
