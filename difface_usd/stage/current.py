"""The current composed animation of a target on the shot's frames (what edits keep)."""
from __future__ import annotations

import numpy as np
from pxr import Usd, UsdGeom

from difface_usd.stage import names
from difface_usd.stage.timing import ShotTiming


def current_points(prim: Usd.Prim, shot: ShotTiming) -> np.ndarray | None:
    """``[N, V, 3]`` composed points at each shot frame; None when the points are not animated."""
    attr = UsdGeom.Mesh(prim).GetPointsAttr()
    if attr.GetNumTimeSamples() == 0:
        return None
    return np.stack([np.asarray(attr.Get(float(t)), dtype=np.float32) for t in shot.times])


def current_orient(prim: Usd.Prim, shot: ShotTiming) -> np.ndarray | None:
    """``[N, 4]`` (w, x, y, z) of ``xformOp:orient:difface``; None when the head has no such animation."""
    attr = prim.GetAttribute(names.ORIENT_OP)
    if not attr or attr.GetNumTimeSamples() == 0:
        return None
    quats = [attr.Get(float(t)) for t in shot.times]
    return np.array([[q.GetReal(), *q.GetImaginary()] for q in quats], dtype=np.float32)
