"""hydra_preview on real stages built here: both backends, EXR contents, framing, purposes,
variants, the review movie with its audio, and bad input."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, Vt

from difface_usd.errors import DiffaceError, OutputError, StageError
from hydra_preview import render
from hydra_preview.exr import read_exr
from hydra_preview.review import probe_movie
from hydra_preview.sample_stage import build_sample_stage
from hydra_preview.scene import PreviewShot, auto_camera, fan_triangulate
from hydra_preview.shading import vertex_normals

RES = (128, 128)
JAW = [0.0, 1.0, 0.0, 1.0, 0.5, 0.0]   # frames 1..6: closed, open, closed, ...


def _cube(stage, path, center, size):
    cube = UsdGeom.Mesh.Define(stage, path)
    c, s = np.asarray(center, np.float32), size / 2
    pts = np.array([[x, y, z] for x in (-s, s) for y in (-s, s) for z in (-s, s)], np.float32) + c
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    cube.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts))
    cube.CreateFaceVertexCountsAttr([4] * 6)
    cube.CreateFaceVertexIndicesAttr([i for q in quads for i in q])
    return cube


@pytest.fixture(scope="module")
def shot(tmp_path_factory):
    """The default head talking over 6 frames, with an invisible cube and a proxy-purpose cube
    right in front of the face (neither may render) and an instanced marker (must render)."""
    folder = tmp_path_factory.mktemp("preview_shot")
    path = folder / "shot.usda"
    head = build_sample_stage(path, n_frames=len(JAW), fps=24.0, jaw=np.array(JAW))
    stage = Usd.Stage.Open(str(path))
    front = head.mouth_point + np.array([0.0, 0.0, 0.05])
    UsdGeom.Imageable(_cube(stage, "/Hidden", front, 0.06)).MakeInvisible()
    UsdGeom.Imageable(_cube(stage, "/ProxyCube", front, 0.06)).CreatePurposeAttr(UsdGeom.Tokens.proxy)
    _cube(stage, "/Lib/Marker/Geo", head.points.max(0) + 0.01, 0.004)
    stage.GetPrimAtPath("/Lib").SetSpecifier(Sdf.SpecifierClass)
    marker = stage.DefinePrim("/Marker")
    marker.GetReferences().AddInternalReference("/Lib/Marker")
    marker.SetInstanceable(True)
    stage.GetRootLayer().customLayerData = {"difface": {"seed": 7, "model": "test"}}
    stage.GetRootLayer().Save()
    return path, head


def _pixel_of(point, shot_path, frames):
    cam = auto_camera([PreviewShot(shot_path)], frames, RES[0] / RES[1])
    xy, depth = cam.to_pixels(cam.to_view(np.asarray(point, np.float64)[None]), *RES)
    return int(xy[0, 1]), int(xy[0, 0]), float(depth[0])


def test_fan_triangulation_keeps_the_polygon_order():
    tris = fan_triangulate(np.array([4, 3, 2, 5]), np.arange(14))   # the 2-vertex face is dropped
    assert tris.tolist() == [[0, 1, 2], [0, 2, 3], [4, 5, 6], [9, 10, 11], [9, 11, 12], [9, 12, 13]]


def test_left_handed_meshes_are_drawn_with_reversed_winding(tmp_path):
    """The same quad, counter-clockwise seen from +Z: rightHanded faces +Z, leftHanded -Z."""
    path = tmp_path / "winding.usda"
    stage = Usd.Stage.CreateNew(str(path))
    for name, orientation in (("/Right", UsdGeom.Tokens.rightHanded), ("/Left", UsdGeom.Tokens.leftHanded)):
        mesh = UsdGeom.Mesh.Define(stage, name)
        mesh.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)])
        mesh.CreateFaceVertexCountsAttr([4])
        mesh.CreateFaceVertexIndicesAttr([0, 1, 2, 3])
        mesh.CreateOrientationAttr(orientation)
    stage.GetRootLayer().Save()
    drawn = {m.path: m for m in PreviewShot(path).meshes(0)}
    assert drawn["/Right"].triangles.tolist() == [[0, 1, 2], [0, 2, 3]]
    assert drawn["/Left"].triangles.tolist() == [[2, 1, 0], [3, 2, 0]]
    for name, z in (("/Right", 1.0), ("/Left", -1.0)):
        normals = vertex_normals(drawn[name].points, drawn[name].triangles)
        np.testing.assert_allclose(normals, np.tile([0.0, 0.0, z], (4, 1)), atol=1e-6)


def test_traversal_prunes_invisible_and_proxy_keeps_instance_proxies(shot):
    path, _ = shot
    drawn = {m.path for m in PreviewShot(path).meshes(1)}
    assert drawn == {"/Head/Face", "/Marker/Geo"}


@pytest.fixture(scope="module", params=["raster", "vtk"])
def rendered(request, shot, tmp_path_factory):
    path, head = shot
    out = tmp_path_factory.mktemp(f"out_{request.param}")
    report = render(path, out, resolution=RES, backend=request.param, workers=1)
    return request.param, report, path, head


def test_images_not_empty_and_mouth_moves(rendered):
    backend, report, path, head = rendered
    assert report.backend == backend and report.frames == [1, 2, 3, 4, 5, 6]
    assert [Path(p).name for p in report.exrs] == [f"shot.{f:04d}.exr" for f in range(1, 7)]
    closed, _ = read_exr(report.exrs[0])
    opened, _ = read_exr(report.exrs[1])
    assert 0.15 < closed["A"].astype(np.float32).mean() < 0.9        # a framed face, not a speck
    rgb = {k: np.dstack([ch[c].astype(np.float32) for c in "RGB"]) for k, ch in (("c", closed), ("o", opened))}
    diff = np.abs(rgb["c"] - rgb["o"]).mean(axis=2)
    row, col, _ = _pixel_of(head.mouth_point, path, report.frames)
    forehead = head.points[np.argmax(head.points[:, 1])] * [1, 0.97, 1]
    frow, fcol, _ = _pixel_of(forehead, path, report.frames)
    mouth_change = diff[row - 6:row + 7, col - 8:col + 9].mean()
    forehead_change = diff[frow:frow + 8, fcol - 8:fcol + 9].mean()
    assert mouth_change > 0.03 and forehead_change < 0.002, (mouth_change, forehead_change)


def test_depth_and_normals_follow_the_geometry(rendered):
    _, report, path, head = rendered
    channels, _ = read_exr(report.exrs[0])
    z = channels["Z"]
    row, col, expected = _pixel_of(head.mouth_point + [0, 0.01, 0], path, report.frames)
    # the lips lie on the surface near the mouth centre: depth within a few millimetres
    assert np.isfinite(z[row, col]) and abs(z[row, col] - expected) < 0.01
    assert np.all(np.isinf(z[channels["A"] == 0]))
    covered = channels["A"] > 0
    n = np.dstack([channels[c] for c in ("N.x", "N.y", "N.z")])[covered]
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-3)
    assert (n[:, 2] > 0).mean() > 0.9          # seen from the front: normals face +Z (towards us)


def test_exr_layout_and_metadata(rendered):
    backend, report, path, _ = rendered
    channels, header = read_exr(report.exrs[2])
    assert sorted(channels) == ["A", "B", "G", "N.x", "N.y", "N.z", "R", "Z"]
    assert channels["R"].dtype == np.float16 and channels["Z"].dtype == np.float32
    assert channels["N.x"].dtype == np.float32 and channels["R"].shape == (RES[1], RES[0])
    assert header["frame"] == 3 and header["timeCode"] == 3.0
    assert header["stagePath"] == str(Path(path).resolve())
    assert header["renderer"].startswith(f"hydra_preview {backend}")
    assert json.loads(header["provenance"])[0]["customLayerData"]["difface"] == {"seed": 7, "model": "test"}
    assert "compression" in header and "ZIP" in str(header["compression"]).upper()


def test_backends_match_within_tolerance(shot, tmp_path):
    """The stated tolerance (docs/preview.md): coverage masks differ on < 0.5% of pixels, shaded
    RGB by < 0.01 mean absolute on pixels both cover, depth by > 1 mm on < 0.1% of those (a
    different surface can win a silhouette pixel)."""
    path, _ = shot
    frames = {}
    for backend in ("raster", "vtk"):
        report = render(path, tmp_path / backend, frames="2:2", resolution=RES, backend=backend, workers=1)
        frames[backend], _ = read_exr(report.exrs[0])
    a, b = frames["raster"], frames["vtk"]
    mask_a, mask_b = a["A"] > 0, b["A"] > 0
    both = mask_a & mask_b
    assert (mask_a != mask_b).mean() < 0.005
    rgb_diff = np.mean([np.abs(a[c].astype(np.float32) - b[c].astype(np.float32))[both].mean() for c in "RGB"])
    assert rgb_diff < 0.01
    assert (np.abs(a["Z"][both] - b["Z"][both]) > 1e-3).mean() < 0.001


def test_animated_usd_camera_depth_is_the_known_distance(tmp_path):
    stage_path = tmp_path / "card.usda"
    stage = Usd.Stage.CreateNew(str(stage_path))
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(2)
    card = UsdGeom.Mesh.Define(stage, "/Card")
    card.CreatePointsAttr([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)])
    card.CreateFaceVertexCountsAttr([4])
    card.CreateFaceVertexIndicesAttr([0, 1, 2, 3])
    cam = UsdGeom.Camera.Define(stage, "/Cam")
    move = cam.AddTranslateOp()
    move.Set(Gf.Vec3d(0.1, 0.0, 2.5), 1)
    move.Set(Gf.Vec3d(0.1, 0.0, 3.0), 2)       # the camera dollies out: read at every frame
    cam.CreateFocalLengthAttr(50.0)
    cam.CreateClippingRangeAttr(Gf.Vec2f(0.1, 100.0))
    stage.GetRootLayer().Save()
    for backend in ("raster", "vtk"):
        report = render(stage_path, tmp_path / backend, resolution=(64, 48), camera="/Cam", backend=backend,
                        workers=1)
        assert [Path(p).name for p in report.exrs] == ["card.0001.exr", "card.0002.exr"]
        for exr, distance in zip(report.exrs, (2.5, 3.0)):
            channels, header = read_exr(exr)
            assert header["camera"] == "/Cam"
            assert abs(channels["Z"][24, 32] - distance) < 1e-3
            assert channels["A"].min() == 1   # the 2 m card fills a 50 mm lens' view at 3 m


def test_movie_has_every_frame_and_the_dialogue(shot, tmp_path):
    path, _ = shot
    report = render(path, tmp_path, resolution=RES, backend="raster", movie=True, workers=1)
    assert [Path(p).name for p in report.movies] == ["shot.mp4"]
    probe = probe_movie(report.movies[0])
    assert probe["frames"] == len(JAW)
    assert abs(probe["audio_seconds"] - len(JAW) / 24.0) < 0.03     # the WAV lasts the shot
    assert Path(report.contact_sheets[0]).is_file()


def test_movie_audio_is_cut_to_the_rendered_frames(shot, tmp_path):
    path, _ = shot
    report = render(path, tmp_path, frames="3:6", resolution=(64, 64), backend="raster", movie=True, workers=1)
    probe = probe_movie(report.movies[0])
    assert probe["frames"] == 4 and abs(probe["audio_seconds"] - 4 / 24.0) < 0.03


def test_every_variant_renders_with_a_side_by_side_movie(tmp_path):
    path = tmp_path / "samples.usda"
    build_sample_stage(path, n_frames=3, jaw=np.full(3, 0.3))
    stage = Usd.Stage.Open(str(path))
    face = stage.GetPrimAtPath("/Head/Face")
    base = np.asarray(face.GetAttribute("points").Get(1))
    face.GetAttribute("points").Clear()       # local opinions would beat the variants'
    face.GetAttribute("extent").Clear()
    vset = stage.GetPrimAtPath("/Head").GetVariantSets().AddVariantSet("diffaceSample")
    for i in range(2):
        vset.AddVariant(f"sample{i}")
        vset.SetVariantSelection(f"sample{i}")
        with vset.GetVariantEditContext():
            for f in (1, 2, 3):
                face.GetAttribute("points").Set(Vt.Vec3fArray.FromNumpy(base * (1.0 + 0.1 * i)), f)
    vset.SetVariantSelection("sample0")
    stage.GetRootLayer().Save()
    before = path.read_bytes()
    report = render(path, tmp_path / "out", resolution=(64, 64), backend="raster", variants="all", movie=True,
                    workers=1)
    assert report.variants == ["sample0", "sample1"] and len(report.exrs) == 6
    a, ha = read_exr(tmp_path / "out" / "samples_sample0.0002.exr")
    b, hb = read_exr(tmp_path / "out" / "samples_sample1.0002.exr")
    assert "{diffaceSample=sample0}" in ha["variant"] and "{diffaceSample=sample1}" in hb["variant"]
    assert (a["A"] > 0).sum() < (b["A"] > 0).sum()            # sample1 is the bigger head
    side = [m for m in report.movies if m.endswith("samples_variants.mp4")]
    assert side and probe_movie(side[0])["frames"] == 3
    assert path.read_bytes() == before                        # selections stay in the session layer


@pytest.mark.parametrize("backend", ["raster", "vtk"])
def test_workers_give_bit_identical_frames(shot, tmp_path, backend):
    path, _ = shot
    one = render(path, tmp_path / "one", resolution=(64, 64), backend=backend, workers=1)
    two = render(path, tmp_path / "two", resolution=(64, 64), backend=backend, workers=2)
    for a, b in zip(one.exrs + one.proxies, two.exrs + two.proxies):
        assert Path(a).read_bytes() == Path(b).read_bytes()


def test_auto_falls_back_to_the_rasterizer_when_vtk_cannot_render(shot, tmp_path, monkeypatch):
    path, _ = shot
    monkeypatch.setenv("HYDRA_PREVIEW_VTK_PROBE", "failed: exit code 139 (simulated)")
    report = render(path, tmp_path, frames="1:1", resolution=(32, 32), backend="auto", workers=1)
    assert report.backend == "raster" and "139" in report.fallback_reason
    with pytest.raises(DiffaceError, match="VTK cannot render"):
        render(path, tmp_path, frames="1:1", resolution=(32, 32), backend="vtk", workers=1)


@pytest.mark.parametrize("kwargs, error, words", [
    (dict(frames="0:3"), StageError, "not inside the shot"),
    (dict(frames="a:b"), StageError, "not A:B"),
    (dict(camera="/Head"), StageError, "no UsdGeom.Camera at /Head"),
    (dict(variants="all"), StageError, "exactly one diffaceSample set or other variant set"),
])
def test_bad_requests_name_the_stage_or_prim(shot, tmp_path, kwargs, error, words):
    path, _ = shot
    with pytest.raises(error, match=words):
        render(path, tmp_path / "out", resolution=(32, 32), backend="raster", workers=1, **kwargs)
    assert not (tmp_path / "out").exists()


def test_missing_stage_and_unwritable_output(shot, tmp_path):
    with pytest.raises(StageError, match="missing.usda"):
        render(tmp_path / "missing.usda", tmp_path / "out")
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(OutputError, match="file"):
        render(shot[0], blocker / "out", frames="1:1", resolution=(32, 32), backend="raster", workers=1)


def test_cli_renders_and_reports_errors(shot, tmp_path):
    path, _ = shot
    exe = [sys.executable, "-m", "difface_cli.main", "preview"]
    ok = subprocess.run(exe + [str(path), "--out", str(tmp_path), "--frames", "1:2", "--resolution", "40x30",
                               "--backend", "raster", "--json"], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    report = json.loads(ok.stdout)
    assert report["frames"] == [1, 2] and report["resolution"] == [40, 30]
    bad = subprocess.run(exe + [str(tmp_path / "nope.usda"), "--out", str(tmp_path)], capture_output=True, text=True)
    assert bad.returncode == 2 and "nope.usda" in bad.stderr
    # the render path itself must not pull torch in
    assert "torch" not in subprocess.run(
        [sys.executable, "-c", "import sys, hydra_preview; hydra_preview.render(sys.argv[1], sys.argv[2], "
         "frames='1:1', resolution=(16, 16), workers=1, movie=True); print(' '.join(sys.modules))",
         str(path), str(tmp_path / "t")], capture_output=True, text=True, check=True).stdout.split()


def test_unreadable_stage_and_missing_audio_fail_before_any_frame(shot, tmp_path):
    garbage = tmp_path / "garbage.usda"
    garbage.write_text("#usda 1.0\nthis is not usd {{{\n")
    with pytest.raises(StageError, match="garbage.usda"):
        render(garbage, tmp_path / "a")
    path = tmp_path / "mute.usda"
    build_sample_stage(path, n_frames=2)
    (tmp_path / "mute.wav").unlink()
    out = tmp_path / "b"
    with pytest.raises(DiffaceError, match="mute.wav"):
        render(path, out, resolution=(32, 32), backend="raster", movie=True, workers=1)
    assert not out.exists()


@pytest.mark.parametrize("interpolation, values, expected_vertex0", [
    ("constant", [(0.2, 0.4, 0.6)], (0.2, 0.4, 0.6)),
    ("uniform", [(1, 0, 0), (0, 0, 0), (0, 1, 0), (0, 0, 0), (0, 0, 1), (0, 0, 0)], (1 / 3, 1 / 3, 1 / 3)),
    ("vertex", [(i / 8, 0, 0) for i in range(8)], (0, 0, 0)),
])
def test_display_color_interpolations_become_vertex_colours(tmp_path, interpolation, values, expected_vertex0):
    path = tmp_path / "cube.usda"
    stage = Usd.Stage.CreateNew(str(path))
    cube = _cube(stage, "/Cube", (0, 0, 0), 1.0)
    cube.CreateDisplayColorPrimvar(interpolation).Set(values)
    stage.GetRootLayer().Save()
    (mesh,) = PreviewShot(path).meshes(0)
    assert len(mesh.triangles) == 12                       # 6 quads, fan-triangulated
    assert np.allclose(mesh.colors[0], expected_vertex0)   # vertex 0 touches faces 0, 2 and 4


@pytest.mark.parametrize("up_axis, front_axis, front_sign", [("Y", 2, 1), ("Z", 1, -1)])
def test_auto_framing_looks_at_the_front_and_fits_the_box(up_axis, front_axis, front_sign):
    from hydra_preview.camera import frame_bounds

    lo, hi = np.array([-0.1, 0.5, -0.1]), np.array([0.1, 0.8, 0.15])
    cam = frame_bounds(lo, hi, 4 / 3, up_axis=up_axis)
    center = (lo + hi) / 2
    assert np.sign(cam.eye[front_axis] - center[front_axis]) == front_sign      # in front of the face
    assert np.allclose(cam.forward, (center - cam.eye) / np.linalg.norm(center - cam.eye))
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    xy, depth = cam.to_pixels(cam.to_view(corners), 400, 300)
    assert np.all(depth > cam.near) and np.all(depth < cam.far)
    assert xy[:, 0].min() > -0.1 * 400 and xy[:, 0].max() < 1.1 * 400   # corners at most just outside
    assert xy[:, 1].min() > -0.1 * 300 and xy[:, 1].max() < 1.1 * 300


def test_movie_sound_is_in_sync_with_stage_time(tmp_path):
    """Shot at frames 1001.., audio startTime 1001 and mediaOffset 0.5 s: a tone burst 1.25 s
    into the WAV is heard at stage frame 1001 + (1.25 - 0.5) * 24 = 1019, i.e. 0.5 s into a
    movie that starts at frame 1007."""
    import soundfile
    from pxr import UsdMedia

    from hydra_preview.review import movie_audio

    path = tmp_path / "sync.usda"
    build_sample_stage(path, n_frames=24, start=1001)
    rate = 48000
    t = np.arange(2 * rate) / rate
    wav = 0.001 * np.sin(2 * np.pi * 97 * t)
    burst = (t >= 1.25) & (t < 1.5)
    wav[burst] = 0.5 * np.sin(2 * np.pi * 440 * t[burst])
    soundfile.write(str(tmp_path / "sync.wav"), wav.astype(np.float32), rate, subtype="PCM_16")
    stage = Usd.Stage.Open(str(path))
    dialog = UsdMedia.SpatialAudio(stage.GetPrimAtPath("/Dialog"))
    dialog.GetMediaOffsetAttr().Set(0.5)
    dialog.GetEndTimeAttr().Clear()
    stage.GetRootLayer().Save()
    report = render(path, tmp_path / "out", frames="1007:1024", resolution=(32, 32), backend="raster",
                    movie=True, workers=1)
    sound = movie_audio(report.movies[0])
    onset = np.argmax(np.abs(sound) > 0.1) / rate
    assert abs(onset - 0.5) < 0.01, onset
    assert abs(len(sound) / rate - 18 / 24) < 0.03      # cut to the 18 rendered frames


def test_referenced_asset_with_a_layer_offset_renders_at_shot_frames(tmp_path):
    """The asset animates at frames 1..3; the shot references it 1000 frames later."""
    build_sample_stage(tmp_path / "asset.usda", n_frames=3, jaw=np.array([0.0, 1.0, 0.0]), audio=False)
    shot_path = tmp_path / "shot.usda"
    stage = Usd.Stage.CreateNew(str(shot_path))
    stage.SetStartTimeCode(1001)
    stage.SetEndTimeCode(1003)
    stage.SetTimeCodesPerSecond(24)
    stage.DefinePrim("/Head").GetReferences().AddReference("./asset.usda", Sdf.LayerOffset(1000))
    stage.GetRootLayer().Save()
    report = render(shot_path, tmp_path / "out", resolution=(64, 64), backend="raster", workers=1)
    a, b, c = (read_exr(p)[0] for p in report.exrs)
    assert [read_exr(p)[1]["frame"] for p in report.exrs] == [1001, 1002, 1003]
    closed_vs_open = np.abs(a["R"].astype(np.float32) - b["R"].astype(np.float32)).sum()
    assert closed_vs_open > 1.0 and np.array_equal(a["R"], c["R"])   # 1002 is the open mouth


def test_variants_all_takes_a_one_take_result(tmp_path):
    """Every result writes its takes as diffaceSample variants, one take included: `--variants all`
    renders that single take (the demo's second character has one)."""
    from pxr import Usd, UsdGeom

    from hydra_preview.preview import variant_selections
    from hydra_preview.scene import PreviewShot

    stage = Usd.Stage.CreateInMemory()
    host = UsdGeom.Xform.Define(stage, "/Shot").GetPrim()
    host.GetVariantSets().AddVariantSet("diffaceSample").AddVariant("sample0")
    other = UsdGeom.Xform.Define(stage, "/Other").GetPrim()
    other.GetVariantSets().AddVariantSet("look").AddVariant("red")           # one variant, not ours
    path = tmp_path / "one_take.usda"
    stage.GetRootLayer().Export(str(path))
    shot = PreviewShot(str(path))
    assert variant_selections(shot, "all") == [(((("/Shot", "diffaceSample"), "sample0"),), "sample0")]
