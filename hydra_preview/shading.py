"""The look both backends share: vertex normals, a key and a fill light fixed to the camera, and
the Phong model VTK's OpenGL mapper evaluates, so the numpy rasterizer can reproduce it."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Light:
    to_light: tuple[float, float, float]  # direction towards the light, camera space (+Z = towards the eye)
    intensity: float


KEY = Light((-0.45, 0.55, 0.70), 0.85)   # upper left, in front
FILL = Light((0.75, -0.05, 0.65), 0.35)  # right, a little below
LIGHTS = (KEY, FILL)
AMBIENT = 0.12
DIFFUSE = 1.0
SPECULAR = 0.12
SPECULAR_POWER = 24.0
BACKGROUND = (0.0, 0.0, 0.0, 0.0)  # premultiplied RGBA: empty pixels are transparent


def unit_light_dirs() -> np.ndarray:
    d = np.array([light.to_light for light in LIGHTS], np.float64)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def vertex_normals(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals [N, 3] float32 (unit length; zero for unused vertices)."""
    p = points.astype(np.float64)
    face_n = np.cross(p[triangles[:, 1]] - p[triangles[:, 0]], p[triangles[:, 2]] - p[triangles[:, 0]])
    flat = triangles.ravel()
    n = np.stack([np.bincount(flat, np.repeat(face_n[:, c], 3), len(p)) for c in range(3)], axis=1)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return (n / np.where(length > 0, length, 1.0)).astype(np.float32)


def phong(normal_view: np.ndarray, to_eye: np.ndarray, albedo: np.ndarray) -> np.ndarray:
    """Shaded linear RGB [M, 3] for unit camera-space normals (already facing the viewer), unit
    directions to the eye and albedo, as VTK computes it: ambient*albedo +
    sum_l I_l * (diffuse*albedo*max(N.L, 0) + specular*max(R.V, 0)^power * [N.L > 0])."""
    n_dot_v = np.einsum("mc,mc->m", normal_view, to_eye)
    diffuse = np.zeros(len(normal_view))
    spec = np.zeros(len(normal_view))
    for light, d in zip(LIGHTS, unit_light_dirs()):
        n_dot_l = normal_view @ d
        r_dot_v = 2.0 * n_dot_l * n_dot_v - to_eye @ d               # R.V with R = 2(N.L)N - L
        diffuse += light.intensity * np.maximum(n_dot_l, 0.0)
        spec += light.intensity * np.where(n_dot_l > 0, np.maximum(r_dot_v, 0.0) ** SPECULAR_POWER, 0.0)
    return (AMBIENT + DIFFUSE * diffuse)[:, None] * albedo + SPECULAR * spec[:, None]
