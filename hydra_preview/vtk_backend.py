"""VTK off-screen backend through pyvista (Mesa EGL or OSMesa on farm nodes).

A missing GL library makes VTK segfault at the first render instead of raising, so
`vtk_usable()` renders a 16x16 window in a child process once per process (the answer is passed
to worker processes through the environment) and the caller falls back to the rasterizer.
"""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

from .camera import ViewCamera
from .raster import Frame, empty_frame
from .scene import DrawMesh
from .shading import AMBIENT, DIFFUSE, LIGHTS, SPECULAR, SPECULAR_POWER, vertex_normals

# EGL works with either Mesa package set and falls back to OSMesa; must be set before VTK
# creates its first window (render_farm notes: hard-coding OSMesa crashes EGL-only machines).
os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

_PROBE_ENV = "HYDRA_PREVIEW_VTK_PROBE"  # "ok" / "failed: ..." once probed in this process tree
_PROBE = """
import vtk
from vtkmodules.util.numpy_support import vtk_to_numpy
w = vtk.vtkRenderWindow(); w.SetOffScreenRendering(1); w.SetSize(16, 16)
r = vtk.vtkRenderer(); r.SetBackground(1, 0, 0); w.AddRenderer(r); w.Render()
a = vtk.vtkFloatArray(); w.GetRGBAPixelData(0, 0, 15, 15, 0, a)
px = vtk_to_numpy(a).reshape(-1, 4)
print("ok" if px.size and px[:, 0].min() > 0.99 else "bad pixels", w.GetClassName())
"""


def vtk_probe() -> str:
    """'ok' if an off-screen VTK window renders here, else why not. Runs the test in a child
    process (a crash there cannot take this process down), once per process tree."""
    cached = os.environ.get(_PROBE_ENV)
    if cached:
        return cached
    try:
        run = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=120)
        words = run.stdout.split()
        if run.returncode == 0 and words[:1] == ["ok"]:
            result = "ok"
        else:
            tail = (run.stderr.strip().splitlines() or [""])[-1]
            result = f"failed: exit code {run.returncode} {' '.join(words)} {tail}".strip()
    except (OSError, subprocess.TimeoutExpired) as exc:
        result = f"failed: {exc}"
    os.environ[_PROBE_ENV] = result
    return result


def _faces_cells(triangles: np.ndarray) -> np.ndarray:
    return np.hstack([np.full((len(triangles), 1), 3, np.int64), triangles.astype(np.int64)]).ravel()


class _MeshActors:
    """One DrawMesh on the plotter: a lit actor for colour and an unlit one showing normals."""

    def __init__(self, plotter, mesh: DrawMesh, normals: np.ndarray):
        import pyvista as pv

        self.n_points, self.n_tris = len(mesh.points), len(mesh.triangles)
        self.triangles = mesh.triangles
        self.poly = pv.PolyData(mesh.points.astype(np.float32), _faces_cells(mesh.triangles))
        self.poly.point_data["Normals"] = normals
        self.poly.point_data.active_normals_name = "Normals"
        self.poly.point_data["Colors"] = _to_uint8(mesh.colors)
        self.poly.point_data["NormalColors"] = _to_uint8(normals * 0.5 + 0.5)
        self.lit = plotter.add_mesh(self.poly, scalars="Colors", rgb=True, ambient=AMBIENT, diffuse=DIFFUSE,
                                    specular=SPECULAR, specular_power=SPECULAR_POWER, smooth_shading=False,
                                    show_scalar_bar=False, reset_camera=False)
        self.lit.prop.interpolation = "phong"      # per-fragment lighting with our vertex normals
        self.lit.prop.specular_color = (1.0, 1.0, 1.0)
        self.lit.prop.backface_culling = False
        self.unlit = plotter.add_mesh(self.poly, scalars="NormalColors", rgb=True, lighting=False,
                                      show_scalar_bar=False, reset_camera=False)
        self.unlit.visibility = False

    def fits(self, mesh: DrawMesh) -> bool:
        return len(mesh.points) == self.n_points and np.array_equal(mesh.triangles, self.triangles)

    def update(self, mesh: DrawMesh, normals: np.ndarray) -> None:
        self.poly.points[:] = mesh.points                     # in place; pyvista marks it Modified
        self.poly.point_data["Normals"][:] = normals
        colors = _to_uint8(mesh.colors)
        if not np.array_equal(colors, self.poly.point_data["Colors"]):  # re-uploads only when they change
            self.poly.point_data["Colors"][:] = colors
        self.poly.point_data["NormalColors"][:] = _to_uint8(normals * 0.5 + 0.5)

    def show(self, lit: bool, visible: bool = True) -> None:
        self.lit.visibility = visible and lit
        self.unlit.visibility = visible and not lit


def _to_uint8(rgb: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.uint8)


class VtkRenderer:
    name = "vtk"

    def __init__(self, width: int, height: int):
        import pyvista as pv
        import vtk

        self.width, self.height = width, height
        theme = pv.themes.DocumentTheme()
        theme.multi_samples = 1           # no MSAA: ~3x faster on llvmpipe, and matches the rasterizer
        theme.background = "black"
        self.plotter = pv.Plotter(off_screen=True, window_size=(width, height), lighting="none", theme=theme)
        for light in LIGHTS:
            self.plotter.add_light(pv.Light(position=light.to_light, focal_point=(0, 0, 0), intensity=light.intensity,
                                            light_type="camera light"))
        self.plotter.renderer.SetTwoSidedLighting(True)
        # pyvista's render() is a no-op until the plotter has been "shown" once.
        self.plotter.show(auto_close=False, interactive=False)
        self._actors: dict[str, _MeshActors] = {}
        self._vtk_version = vtk.vtkVersion.GetVTKVersion()
        self._gl = None

    def describe(self) -> str:
        if self._gl is None:
            self._gl = self.plotter.render_window.GetClassName()
        return f"hydra_preview vtk {self._vtk_version} ({self._gl})"

    def _place_camera(self, camera: ViewCamera) -> None:
        eye = camera.eye
        self.plotter.camera_position = [tuple(eye), tuple(eye + camera.forward), tuple(camera.up)]
        cam = self.plotter.camera
        cam.view_angle = camera.fov_y
        cam.clipping_range = (camera.near, camera.far)
        self._clip = (camera.near, camera.far)

    def render(self, meshes: list[DrawMesh], camera: ViewCamera) -> Frame:
        w, h = self.width, self.height
        seen = set()
        for mesh in meshes:
            normals = vertex_normals(mesh.points, mesh.triangles)
            actors = self._actors.get(mesh.path)
            if actors is not None and actors.fits(mesh):
                actors.update(mesh, normals)
            else:
                if actors is not None:
                    self.plotter.remove_actor([actors.lit, actors.unlit])
                self._actors[mesh.path] = _MeshActors(self.plotter, mesh, normals)
            seen.add(mesh.path)
        for path, actors in self._actors.items():
            actors.show(True, visible=path in seen)
        if not seen:
            return empty_frame(w, h)
        self._place_camera(camera)

        window = self.plotter.render_window
        window.Render()
        color = self._read_rgb8()
        depth = self._read_depth(camera)
        for path in seen:
            self._actors[path].show(False)
        window.Render()
        encoded = self._read_rgb8()
        for path in seen:
            self._actors[path].show(True)

        covered = np.isfinite(depth)
        rgba = np.empty((h, w, 4), np.float32)
        np.multiply(color, np.float32(1 / 255), out=rgba[..., :3])   # 8-bit framebuffer; background is black
        rgba[..., 3] = covered
        normal = encoded * np.float32(2 / 255) - np.float32(1.0)
        length = np.sqrt(np.einsum("hwc,hwc->hw", normal, normal))
        normal *= (covered / np.maximum(length, 1e-6))[..., None]    # unit length, 0 on the background
        return Frame(rgba, depth, normal.astype(np.float32, copy=False))

    def _read_rgb8(self) -> np.ndarray:
        """The back buffer's RGB, rows top to bottom, uint8 [H, W, 3]."""
        import vtk
        from vtkmodules.util.numpy_support import vtk_to_numpy

        w, h = self.width, self.height
        arr = vtk.vtkUnsignedCharArray()
        self.plotter.render_window.GetPixelData(0, 0, w - 1, h - 1, 0, arr, 0)
        return np.ascontiguousarray(vtk_to_numpy(arr).reshape(h, w, 3)[::-1])

    def _read_depth(self, camera: ViewCamera) -> np.ndarray:
        import vtk
        from vtkmodules.util.numpy_support import vtk_to_numpy

        w, h = self.width, self.height
        arr = vtk.vtkFloatArray()
        self.plotter.render_window.GetZbufferData(0, 0, w - 1, h - 1, arr)
        zb = vtk_to_numpy(arr).reshape(h, w)[::-1]
        near, far = self._clip
        depth = np.full((h, w), np.inf, np.float32)
        hit = zb < 1.0
        z = zb[hit].astype(np.float64)
        depth[hit] = 2.0 * near * far / (far + near - (2.0 * z - 1.0) * (far - near))  # GL depth -> eye depth
        return depth

    def close(self) -> None:
        self.plotter.close()
