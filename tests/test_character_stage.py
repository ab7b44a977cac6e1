"""Bound characters on real stages: `difface bind`, the overlay layer, and `difface process` on them
with the shipped model (DDIM, 3 steps, short audio: a few seconds)."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner
from pxr import Sdf, Usd, UsdGeom, Vt

from difface_cli.main import cli
from difface_usd.errors import BindingError, StageError, TopologyError
from difface_usd.pipeline import process_stage
from difface_usd.stage.binding import read_binding
from difface_usd.stage.character_asset import MESH, write_character_asset
from difface_usd.stage.shot import write_shot
from helpers_usd import add_edit_layer, digest_files, write_wav

SMALL = Path(__file__).parent / "data" / "characters" / "remeshed_small.usda"
GEO = "/Shot/Head/Geo"
FAST = dict(steps=3, sampler="ddim")


@pytest.fixture(scope="module")
def bound(tmp_path_factory):
    """The shipped small character bound once by the CLI: (folder, asset, overlay, CLI summary)."""
    folder = tmp_path_factory.mktemp("bound")
    asset = folder / "char.usda"
    shutil.copy(SMALL, asset)
    before = digest_files(folder)
    run = CliRunner().invoke(cli, ["bind", str(asset), "--prim", MESH, "--json"])
    assert run.exit_code == 0, run.output
    overlay = folder / "char.binding.usda"
    assert digest_files(folder) == {**before, overlay.name: digest_files(folder)[overlay.name]}  # asset untouched
    return folder, asset, overlay, json.loads(run.output)


def _shot(folder: Path, head_asset: Path, name="shot.usda", tcps=24.0) -> Path:
    wav = write_wav(folder / "line.wav", seconds=1.0) if not (folder / "line.wav").exists() else folder / "line.wav"
    return write_shot(folder / name, head_asset, audio=str(wav), tcps=tcps, duration=1.0)


def _points(shot: Path, prim=GEO):
    stage = Usd.Stage.Open(str(shot))
    attr = stage.GetPrimAtPath(prim).GetAttribute("points")
    return np.array(attr.GetTimeSamples()), np.stack([np.asarray(attr.Get(t)) for t in attr.GetTimeSamples()])


def test_bind_overlay_holds_a_binding_that_reads_back(bound):
    folder, asset, overlay, summary = bound
    layer = Sdf.Layer.FindOrOpen(str(overlay))
    assert list(layer.subLayerPaths) == ["./char.usda"] and layer.defaultPrim == "Character"
    stage = Usd.Stage.Open(str(overlay))
    prim = stage.GetPrimAtPath(MESH)
    assert prim.HasAPI("DiffaceBindingAPI")
    binding = read_binding(prim)
    assert binding.vertex_count == summary["vertexCount"] == 1740
    assert summary["residualsMm"]["faceMedian"] < 0.5 and summary["regions"]["lip_upper_mid"] == 3
    assert summary["tornPoints"] == 0                   # nothing bound across a fold of the template
    rest = np.asarray(UsdGeom.Mesh(prim).GetPointsAttr().Get())
    np.testing.assert_array_equal(binding.transfer(binding.template_points), rest)
    assert read_binding(Usd.Stage.Open(str(asset)).GetPrimAtPath(MESH)) is None      # the asset has none


def test_process_animates_the_bound_character_in_its_own_points(bound, tmp_path):
    folder, _, overlay, _ = bound
    shot = _shot(tmp_path, overlay)
    summary = process_stage(shot, attach=True, **FAST)
    assert summary.prims == [GEO, "/Shot/Head"]
    times, frames = _points(shot)
    assert frames.shape == (24, 1740, 3) and np.isfinite(frames).all()
    stage = Usd.Stage.Open(str(shot))
    mesh = stage.GetPrimAtPath(GEO)
    assert mesh.GetAttribute("points").GetPropertyStack(times[0])[0].layer.realPath == summary.output
    assert len(mesh.GetAttribute("extent").GetTimeSamples()) == 24
    rest = np.asarray(mesh.GetAttribute("points").Get(Usd.TimeCode.Default()))
    moved = np.linalg.norm(frames - rest, axis=-1).max(axis=0)
    binding = read_binding(mesh)
    assert moved[binding.regions["lips"]].max() > 1e-3                    # the mouth moves ...
    off = np.setdiff1d(np.arange(1740), binding.regions["face"])
    assert moved[off].max() < 1e-3                                         # ... the back of the head does not
    head = stage.GetPrimAtPath("/Shot/Head")
    pivot = np.asarray(head.GetAttribute("xformOp:translate:diffacePivot").Get())
    np.testing.assert_allclose(pivot, binding.pivot, atol=1e-6)            # derived: the asset authors none
    guard = Sdf.Layer.FindOrOpen(summary.output).customLayerData["difface"]["targets"][GEO]["binding"]["foldGuard"]
    assert all(isinstance(guard[k], Vt.DoubleArray) for k in ("frames", "unresolved"))   # time codes, even when empty
    assert not process_stage(shot, attach=True, **FAST).written           # a rerun is a no-op


def test_keyframe_on_the_bound_character_is_met_exactly(bound, tmp_path):
    _, _, overlay, _ = bound
    shot = _shot(tmp_path, overlay, tcps=24.0)
    process_stage(shot, attach=True, **FAST)
    _, base = _points(shot)
    stage = Usd.Stage.Open(str(shot))
    binding = read_binding(stage.GetPrimAtPath(GEO))
    key = base[10].copy()
    key[binding.regions["jaw"], 1] -= 0.01                                  # drop the jaw 1 cm at frame 11
    add_edit_layer(shot, GEO, "fix", [(6, 16)], keys={11: key})
    process_stage(shot, attach=True, **FAST)
    times, edited = _points(shot)
    np.testing.assert_array_equal(edited[10], key.astype(np.float32))      # met exactly on the character
    outside = (times < 6) | (times > 16)
    np.testing.assert_array_equal(edited[outside], base[outside])          # the rest bit-identical
    step = np.linalg.norm(np.diff(edited[5:18], axis=0), axis=-1).max()
    assert step < 0.006                                                     # eased in and out, no pop


def _rest(shot: Path) -> np.ndarray:
    stage = Usd.Stage.Open(str(shot))
    return np.asarray(stage.GetPrimAtPath(GEO).GetAttribute("points").Get(Usd.TimeCode.Default()))


def _override_points(shot: Path, points: np.ndarray) -> None:
    layer = Sdf.Layer.FindOrOpen(str(shot))
    spec = Sdf.CreatePrimInLayer(layer, GEO)
    attr = Sdf.AttributeSpec(spec, "points", Sdf.ValueTypeNames.Point3fArray)
    attr.default = points.astype(np.float32)
    layer.Save()


@pytest.mark.parametrize("change,message", [
    (lambda p: np.concatenate([p, p[:1]]), "made for a mesh of 1740 points, this mesh has 1741"),
    (lambda p: p + np.float32(0.001), "made for another mesh"),
])
def test_a_binding_made_for_another_mesh_is_refused(bound, tmp_path, change, message):
    _, _, overlay, _ = bound
    shot = _shot(tmp_path, overlay)
    _override_points(shot, change(_rest(shot)))
    before = digest_files(tmp_path)
    with pytest.raises(BindingError, match=f"{GEO}: its binding was {message}"):
        process_stage(shot, attach=True, **FAST)
    assert digest_files(tmp_path) == before


def test_an_unbound_character_is_still_refused(bound, tmp_path):
    _, asset, _, _ = bound
    shot = _shot(tmp_path, asset)
    with pytest.raises(TopologyError, match=f"{GEO}: mesh has 1740 points"):
        process_stage(shot, **FAST)


def test_bind_refuses_what_is_not_a_head_with_one_line_and_writes_nothing(tmp_path):
    from difface_usd.characters.make import Character

    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.12)
    asset = write_character_asset(tmp_path / "ball.usda", Character("ball", sphere.vertices.astype(np.float32),
                                                                    sphere.faces.astype(np.int32), "Y", 1.0))
    before = digest_files(tmp_path)
    run = subprocess.run([sys.executable, "-m", "difface_cli.main", "bind", str(asset), "--prim", MESH],
                         capture_output=True, text=True)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines()[-1].startswith(f"difface: error: {MESH}: does not look like a head")
    assert digest_files(tmp_path) == before


def test_validate_checks_the_binding_not_the_vertex_count(bound, tmp_path):
    from difface_usd.stage.validate import difface_problems

    _, _, overlay, _ = bound
    shot = _shot(tmp_path, overlay)
    assert not [p for p in difface_problems(Usd.Stage.Open(str(shot))) if p.severity == "error"]
    _override_points(shot, _rest(shot) + np.float32(0.001))
    errors = [p for p in difface_problems(Usd.Stage.Open(str(shot))) if p.severity == "error"]
    assert "difface:Binding" in [p.check for p in errors]       # (and the root-layer points it overrides)


def test_a_bound_character_becomes_an_arkit_rig_driven_by_weights(bound, tmp_path):
    """Blendshapes over the binding: `difface rig` carries the 52 ARKit targets onto the bound
    character through its binding, and a blendShapes shot of it writes weights, not points."""
    from pxr import UsdSkel

    _, _, overlay, _ = bound
    rig = tmp_path / "char.rig.usdc"
    run = CliRunner().invoke(cli, ["rig", str(overlay), "--output", str(rig), "--json"])
    assert run.exit_code == 0, run.output
    assert json.loads(run.output)["targets"] == 52
    rig_stage = Usd.Stage.Open(str(rig))           # held: prims of a released stage are invalid
    mesh = rig_stage.GetPrimAtPath(MESH)
    skel_binding = UsdSkel.BindingAPI(mesh)
    names = [str(n) for n in skel_binding.GetBlendShapesAttr().Get()]
    targets = skel_binding.GetBlendShapeTargetsRel().GetTargets()
    assert len(names) == len(targets) == 52 and "jawOpen" in names
    jaw = UsdSkel.BlendShape(rig_stage.GetPrimAtPath(targets[names.index("jawOpen")]))
    offsets = np.asarray(jaw.GetOffsetsAttr().Get())
    assert np.isfinite(offsets).all() and np.linalg.norm(offsets, axis=1).max() > 1e-3   # the jaw opens mm

    wav = write_wav(tmp_path / "line.wav", seconds=1.0)
    shot = write_shot(tmp_path / "shot.usda", rig, audio=str(wav), duration=1.0, output="blendShapes")
    process_stage(shot, attach=True, **FAST)
    stage = Usd.Stage.Open(str(shot))
    assert not stage.GetPrimAtPath(GEO).GetAttribute("points").GetTimeSamples()      # no point cache
    animations = [p for p in stage.Traverse() if p.IsA(UsdSkel.Animation)]
    assert len(animations) == 1
    weights_attr = UsdSkel.Animation(animations[0]).GetBlendShapeWeightsAttr()
    weights = np.stack([np.asarray(weights_attr.Get(t)) for t in weights_attr.GetTimeSamples()])
    assert weights.shape == (24, 52) and weights.min() >= 0.0 and weights.max() <= 1.0
    assert np.ptp(weights[:, names.index("jawOpen")]) > 0                              # the mouth moves


def test_preview_highlights_the_regions_derived_through_the_binding(bound, tmp_path):
    """`difface preview --highlight lips` on a shot of the bound character tints exactly the lips
    its binding derived (1,740 points: the default head's regions cannot apply)."""
    from hydra_preview import render
    from hydra_preview.exr import read_exr
    from hydra_preview.scene import HIGHLIGHT_COLOR, PreviewShot

    _, _, overlay, _ = bound
    shot = _shot(tmp_path, overlay)
    preview = PreviewShot(shot, highlight=("lips",))
    first, _ = preview.frame_range()
    lips = read_binding(preview.stage.GetPrimAtPath(GEO)).regions["lips"]
    mesh = next(m for m in preview.meshes(first) if m.path == GEO)
    tinted = np.flatnonzero((mesh.colors == HIGHLIGHT_COLOR).all(axis=1))
    np.testing.assert_array_equal(tinted, np.sort(lips))
    options = dict(frames=f"{first}:{first}", resolution=(96, 96), backend="raster", workers=1)
    images = {}
    for name, highlight in (("plain", ()), ("lips", ("lips",))):
        report = render(shot, tmp_path / name, highlight=highlight, **options)
        channels, _ = read_exr(report.exrs[0])
        images[name] = np.stack([channels[c] for c in "RGB"], axis=-1).astype(np.float32)
    changed = np.abs(images["lips"] - images["plain"]).max(axis=-1) > 1e-3
    assert changed.sum() > 5                                                # the mouth shows teal ...
    shift = images["lips"][changed] - images["plain"][changed]
    assert shift[:, 0].mean() < 0 < shift[:, 2].mean()                     # ... teal: less red, more blue
    with pytest.raises(StageError, match="no mesh has a region 'tail'"):
        render(shot, tmp_path / "bad", highlight=("tail",), **options)
    run = CliRunner().invoke(cli, ["preview", str(shot), "--out", str(tmp_path / "cli"), "--frames", f"{first}:{first}",
                                   "--resolution", "64x64", "--backend", "raster", "--workers", "1",
                                   "--highlight", "lips", "--highlight", "jaw", "--json"])
    assert run.exit_code == 0, run.output
    assert len(json.loads(run.output)["exrs"]) == 1


def test_mesh_regions_need_the_default_heads_vertex_order_not_just_its_count():
    from pxr import Usd, UsdGeom

    from difface_usd.assets import default_head
    from difface_usd.stage.binding import mesh_regions

    head = default_head()
    stage = Usd.Stage.CreateInMemory()
    same = UsdGeom.Mesh.Define(stage, "/Same")
    same.CreatePointsAttr(head.points)
    shuffled = UsdGeom.Mesh.Define(stage, "/Shuffled")
    shuffled.CreatePointsAttr(head.points[np.random.default_rng(0).permutation(len(head.points))])
    assert np.array_equal(mesh_regions(same.GetPrim())["lips"], head.regions["lips"])
    assert mesh_regions(shuffled.GetPrim()) == {}


def test_the_blink_repair_round_trips_through_the_overlay_and_is_checked_on_read(bound, tmp_path):
    from dataclasses import replace

    from difface_usd.characters.blinks import KNOTS, BlinkRepair
    from difface_usd.stage.binding import write_binding_layer

    folder, asset, overlay, summary = bound
    stage = Usd.Stage.Open(str(overlay))
    binding = read_binding(stage.GetPrimAtPath(MESH))
    assert summary["blinkRepairVertices"] == len(binding.blink_repair.vertices)
    changes = np.random.default_rng(0).normal(0, 1e-3, (2, len(KNOTS) - 1, 4, 3)).astype(np.float32)
    repair = BlinkRepair(np.array([3, 7, 11, 1739]), changes.astype(np.float64), np.asarray(KNOTS))
    out = write_binding_layer(asset, MESH, replace(binding, blink_repair=repair), tmp_path / "b.usda")
    written = Usd.Stage.Open(str(out))
    back = read_binding(written.GetPrimAtPath(MESH))
    np.testing.assert_array_equal(back.blink_repair.vertices, repair.vertices)
    np.testing.assert_array_equal(back.blink_repair.changes, changes)
    assert back.digest() != binding.digest()
    layer = Sdf.Layer.FindOrOpen(str(out))
    layer.GetAttributeAtPath(f"{MESH}.difface:binding:blinkRepairVertices").default = [3, 7, 11, 1740]
    with pytest.raises(BindingError, match=f"{MESH}: its difface:binding:blinkRepair.* attributes are inconsistent"):
        read_binding(written.GetPrimAtPath(MESH))


def _fold_one_vertex(points: np.ndarray, triangles: np.ndarray, vertex: int) -> np.ndarray:
    """``points`` with ``vertex`` mirrored across the opposite edge of one of its triangles: that
    triangle flips."""
    tri = triangles[np.flatnonzero((triangles == vertex).any(axis=1))[0]]
    a, b = (points[v] for v in tri if v != vertex)
    p = points[vertex]
    foot = a + np.dot(p - a, b - a) / np.dot(b - a, b - a) * (b - a)
    out = points.copy()
    out[vertex] = p + 2.0 * (foot - p)
    return out


def test_a_folding_keyframe_is_met_exactly_and_the_guard_eases_out_toward_it(bound, tmp_path):
    """A key that flips a triangle is the artist's: it is met bit for bit. The frames its change is
    eased into would fold too; the fold guard unfolds them, its change eased out toward the key
    (no pop), so the key's next neighbours follow it, and the result's provenance says which
    frames it changed and which still fold (with the binding's digest)."""
    from difface_usd.characters.health import TriangleHealth
    from difface_usd.polygons import fan_triangles

    _, _, overlay, _ = bound
    shot = _shot(tmp_path, overlay, tcps=24.0)
    process_stage(shot, attach=True, **FAST)
    _, base = _points(shot)
    stage = Usd.Stage.Open(str(shot))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath(GEO))
    binding = read_binding(mesh.GetPrim())
    triangles = fan_triangles(np.asarray(mesh.GetFaceVertexCountsAttr().Get()),
                              np.asarray(mesh.GetFaceVertexIndicesAttr().Get()))
    live = triangles[(binding.weights > 0)[triangles].any(axis=1)]
    health = TriangleHealth(binding.rest, live)
    assert not health.breaking(base).any()
    key = _fold_one_vertex(base[10].astype(np.float64), live, int(binding.regions["jaw"][0])).astype(np.float32)
    assert health.breaking(key[None]).any()
    add_edit_layer(shot, GEO, "fold", [(6, 16)], keys={11: key})
    summary = process_stage(shot, attach=True, **FAST)
    times, edited = _points(shot)
    np.testing.assert_array_equal(edited[10], key)                          # the key, exactly
    breaking = health.breaking(edited).any(axis=1)
    ease = 0.2 * 24.0                                                       # bound.KEY_BLEND_SECONDS at 24 tcps
    assert breaking[10] and not breaking[np.abs(np.arange(len(times)) - 10) >= ease / 2].any()
    step = np.linalg.norm(np.diff(edited[5:18].astype(np.float64), axis=0), axis=-1).max()
    assert step < 0.006                                                     # eased, no pop
    record = dict(Sdf.Layer.FindOrOpen(summary.output).customLayerData["difface"]["targets"][GEO]["binding"])
    assert record["digest"] == binding.digest()
    guarded, left = list(record["foldGuard"]["frames"]), list(record["foldGuard"]["unresolved"])
    assert guarded and 11.0 not in guarded and all(6 <= t <= 16 for t in guarded)
    assert set(left) == set(times[breaking & (times != 11.0)]) and record["foldGuard"]["maxChange"] > 0


def _head_turns(shot: Path) -> np.ndarray:
    """[N, 3] the head's difface rotation per stage frame, axis-angle in the head prim's axes."""
    from difface_usd.stage import names
    from difface_usd.stage.rotation import quat_to_axis_angle
    stage = Usd.Stage.Open(str(shot))
    attr = stage.GetPrimAtPath("/Shot/Head").GetAttribute(names.ORIENT_OP)
    quats = [attr.Get(t) for t in attr.GetTimeSamples()]
    return quat_to_axis_angle(np.array([[q.GetReal(), *q.GetImaginary()] for q in quats]))


def test_a_bound_character_turns_its_head_about_its_own_axes(bound, tmp_path):
    """A character whose mesh lies Z-up in its head prim (here: the bound mesh turned 90 degrees
    about X inside the head) nods, turns and tilts about its own axes: the model's turn about Y is
    a turn about the head's Z there, not a tilt."""
    folder, _, overlay, _ = bound
    plain = _shot(tmp_path, overlay, name="plain.usda")
    process_stage(plain, attach=True, seed=3, **FAST)
    upright = _shot(tmp_path, overlay, name="zup.usda")
    stage = Usd.Stage.Open(str(upright))
    UsdGeom.Xformable(stage.GetPrimAtPath(GEO)).AddRotateXOp().Set(90.0)          # its up is the head's +Z
    stage.GetRootLayer().Save()
    process_stage(upright, attach=True, seed=3, **FAST)
    turn = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])     # the mesh's axes in the head's (columns)
    expected = _head_turns(plain) @ turn.T
    got = _head_turns(upright)
    assert np.abs(expected).max() > 1e-3                          # the head moves
    np.testing.assert_allclose(got, expected, atol=2e-6)


def test_head_axes_round_trip_and_a_mirror_keeps_rotations_proper():
    from types import SimpleNamespace

    from difface_usd.bound import head_to_engine, head_to_stage
    from difface_usd.stage.rotation import model_to_head_axes

    plan = SimpleNamespace(head_axes=model_to_head_axes(np.diag([-2.0, 2.0, 2.0]), np.eye(3)))   # scaled, mirrored
    rotvec = np.array([[0.1, -0.2, 0.05]])
    on_stage = head_to_stage(plan, rotvec)
    np.testing.assert_allclose(on_stage, [[0.1, 0.2, -0.05]])            # R' = M R M^T for M = diag(-1, 1, 1)
    np.testing.assert_allclose(head_to_engine(plan, on_stage), rotvec)


def test_the_crease_blend_round_trips_through_the_overlay_and_is_checked_on_read(bound, tmp_path):
    from dataclasses import replace

    from difface_usd.characters.creases import CreaseBlend, crease_band
    from difface_usd.stage.binding import character_mesh, write_binding_layer

    folder, asset, overlay, summary = bound
    assert summary["creaseBlendVertices"] == 0
    stage = Usd.Stage.Open(str(overlay))
    binding = read_binding(stage.GetPrimAtPath(MESH))
    assert binding.crease_blend is None
    triangles = character_mesh(stage.GetPrimAtPath(MESH)).triangles
    torn = np.asarray(binding.regions["lip_lower_mid"])
    band, weights = crease_band(rest_mm=binding.similarity.apply(binding.rest) * 1000, triangles=triangles, torn=torn)
    blended = replace(binding, crease_blend=CreaseBlend.for_binding(binding, triangles, vertices=band, weights=weights))
    out = write_binding_layer(asset, MESH, blended, tmp_path / "b.usda")
    assert Sdf.Layer.FindOrOpen(str(out)).customLayerData["difface"]["creaseBlendVertices"] == len(band)
    written = Usd.Stage.Open(str(out))
    back = read_binding(written.GetPrimAtPath(MESH))
    assert back.digest() == blended.digest() != binding.digest()
    from difface_usd.assets import default_head
    posed = (default_head().points + 0.6 * default_head().blendshapes["jawOpen"])[None]
    np.testing.assert_array_equal(back.transfer(posed), blended.transfer(posed))
    assert not np.array_equal(back.transfer(posed), binding.transfer(posed))
    layer = Sdf.Layer.FindOrOpen(str(out))
    layer.GetAttributeAtPath(f"{MESH}.difface:binding:creaseBlendWeights").default = Vt.FloatArray([2.0] * len(band))
    with pytest.raises(BindingError, match=f"{MESH}: its difface:binding:creaseBlend.* attributes are inconsistent"):
        read_binding(written.GetPrimAtPath(MESH))
    spec = layer.GetPrimAtPath(MESH)                   # a hand-edited strength of another type
    spec.RemoveProperty(spec.properties["difface:binding:creaseBlendStrength"])
    Sdf.AttributeSpec(spec, "difface:binding:creaseBlendStrength", Sdf.ValueTypeNames.String).default = "strong"
    with pytest.raises(BindingError, match=f"{MESH}: difface:binding:creaseBlendStrength is authored as string, "
                                           "the schema's type is float"):
        read_binding(written.GetPrimAtPath(MESH))
