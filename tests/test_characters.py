"""Binding the template to other head meshes and carrying motion across (pure geometry, no USD)."""
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from difface_usd.assets import ARKIT_INDEX, default_head
from difface_usd.characters import Binding, CharacterMesh, bind
from difface_usd.characters import make
from difface_usd.errors import BindingError
from difface_usd.metrics import lip_aperture


def _mesh(name, points, faces):
    return CharacterMesh.from_polygons(name, points, np.full(len(faces), 3), np.asarray(faces).ravel())


@pytest.fixture(scope="module")
def small():
    c = make.remeshed(reduction=0.6, subdivide=0)
    return c, bind(_mesh(c.name, c.points, c.faces))


@pytest.fixture(scope="module")
def stylised():
    c = make.stylised()
    return c, bind(_mesh(c.name, c.points, c.faces))


def _squash(rest, posed, faces):
    """Largest edge shortening factor over ``faces``."""
    def lengths(p):
        a, b, c = (p[faces[:, k]].astype(np.float64) for k in range(3))
        return np.stack([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1), np.linalg.norm(a - c, axis=1)], 1)
    return float((lengths(rest) / lengths(posed)).max())


def _pose(**weights):
    head = default_head()
    w = np.zeros(len(head.blendshapes), np.float32)
    for name, value in weights.items():
        w[ARKIT_INDEX[name]] = value
    return head.pose(w)


def test_rest_transfers_to_rest_exactly_and_regions_are_derived(small):
    c, b = small
    assert isinstance(b, Binding) and b.vertex_count == len(c.points)
    np.testing.assert_array_equal(b.transfer(default_head().points), c.points)
    assert b.residuals_mm["faceMedian"] < 0.5 and b.residuals_mm["lipsP95"] < 1.0
    assert len(b.regions["lip_upper_mid"]) == len(b.regions["lip_lower_mid"]) == 3
    assert set(b.regions["lips"]) <= set(b.regions["face"]) and len(b.regions["jaw"]) > len(b.regions["lips"])
    assert (b.weights == 1).mean() > 0.95               # the remeshed skin lies on the template all over


def test_jaw_open_opens_the_character_mouth_like_the_template(small):
    c, b = small
    head = default_head()
    posed = _pose(jawOpen=1.0)
    moved = b.transfer(np.stack([head.points, posed]))
    want = lip_aperture(np.stack([head.points, posed]), head.regions["lip_upper_mid"], head.regions["lip_lower_mid"])
    got = lip_aperture(moved, b.regions["lip_upper_mid"], b.regions["lip_lower_mid"])
    assert want[1] - want[0] > 30                       # mm: jawOpen opens the template wide
    assert abs(got[1] - want[1]) < 2.0                  # open: the same mouth (coarse midline vertices at rest)
    off = np.setdiff1d(np.arange(len(c.points)), b.regions["face"])
    assert np.abs(moved[1, off] - c.points[off]).max() < 1e-3


def test_a_turning_triangle_turns_the_normal_offset_with_it(small):
    """Rigid motion of the template moves bound points rigidly: the offset is carried by the local
    frame (a raw displacement copy would leave offset points behind)."""
    c, b = small
    head = default_head()
    turn = Rotation.from_euler("x", 20, degrees=True).as_matrix()
    moved = b.transfer((head.points - head.pivot) @ turn.T + head.pivot)
    want = (c.points - head.pivot) @ turn.T + head.pivot
    full = b.weights == 1
    err = np.linalg.norm(moved[full] - want[full], axis=1)
    assert err.max() < 1e-4
    far = full & (np.abs(b.offsets) > 1e-4)
    assert far.sum() > 10


def test_vertices_bound_across_a_crease_find_the_triangle_that_holds_them(stylised):
    """The stylised head's wider mouth puts its corners over the template's mouth-corner crease:
    bound to the closest triangle they would project far outside it and fade (0.6 of the motion
    beside neighbours that move fully: flipped triangles at every smile). A triangle that holds
    the projection, a millimetre farther, binds them at full weight."""
    from difface_usd.characters.binding import _inside

    c, b = stylised
    moving = b.weights > 0
    assert _inside(b.barycentrics)[moving].min() == 1.0


def test_a_long_offset_turns_with_the_skin_around_it(stylised):
    """The stylised jaw is 13 mm longer: its chin's offsets turn with the template skin within
    their own length, so the opening jaw does not squash the character's chin triangles."""
    c, b = stylised
    head = default_head()
    q = np.linalg.norm(b.similarity.apply(b.rest) - (b._corners @ head.points), axis=1)
    assert q.max() > 0.012
    posed = b.transfer(_pose(jawOpen=0.7))
    faces = c.faces[(b.weights > 0)[c.faces].all(axis=1)]
    assert _squash(c.points, posed, faces) < 3.0


@pytest.mark.parametrize("axes,scale", [("y-up", 1.0), ("z-up", 100.0)])
def test_alignment_finds_the_head_in_any_unit_and_up_axis(small, axes, scale):
    c, ref = small
    p = c.points.astype(np.float64)
    if axes == "z-up":
        p = np.stack([-p[:, 0], p[:, 2], p[:, 1]], axis=1)      # Z up, facing +Y
    moved = p * scale + np.array([3.0, -2.0, 0.5]) * scale
    b = bind(_mesh("moved", moved, c.faces))
    np.testing.assert_allclose(b.similarity.apply(moved), c.points, atol=2e-4)
    assert b.regions["lips"].tolist() == ref.regions["lips"].tolist()
    # the derived pivot is the same point of the head, in the moved mesh's own space
    np.testing.assert_allclose(b.similarity.apply(b.pivot), ref.similarity.apply(ref.pivot), atol=1e-3)


def test_landmarks_bind_a_head_turned_where_auto_alignment_does_not_look(small):
    c, ref = small
    head = default_head()
    from difface_usd.characters.template import default_template

    tpl = default_template()
    near = {name: int(np.argmin(np.linalg.norm(c.points - head.points[v], axis=1)))
            for name, v in tpl.landmarks.items()}
    turned = c.points @ Rotation.from_euler("y", 70, degrees=True).as_matrix().T
    b = bind(_mesh("turned", turned, c.faces), landmarks=near)
    np.testing.assert_allclose(b.similarity.apply(turned), c.points, atol=3e-3)
    assert b.residuals_mm["faceMedian"] < 0.5


@pytest.mark.parametrize("landmarks,message", [
    ({"nose_tip": 0, "chin": 1, "ear": 2}, "unknown landmark 'ear'"),
    ({"nose_tip": 0, "chin": 1}, "at least 3 landmarks"),
    ({"nose_tip": 0, "chin": 1, "mouth_corner_left": 10**6}, "mouth_corner_left.*not a vertex id"),
    ({"nose_tip": 0, "chin": -1, "mouth_corner_left": 2}, "chin.*not a vertex id"),
])
def test_bad_landmarks_are_refused(small, landmarks, message):
    c, _ = small
    with pytest.raises(BindingError, match=message):
        bind(_mesh("/Char/Geo", c.points, c.faces), landmarks=landmarks)


def test_bad_meshes_are_refused_with_their_name():
    c = make.remeshed(reduction=0.6, subdivide=0)
    with pytest.raises(BindingError, match="/A: mesh is empty"):
        _mesh("/A", np.zeros((0, 3)), np.zeros((0, 3), int))
    nan = c.points.copy()
    nan[7, 1] = np.nan
    with pytest.raises(BindingError, match="/B: point 7 is not finite"):
        _mesh("/B", nan, c.faces)
    folded = make.remeshed(reduction=0.7, subdivide=0)      # VTK's decimation leaves a non-manifold edge here
    with pytest.raises(BindingError, match="/C: mesh is non-manifold"):
        _mesh("/C", folded.points, folded.faces)
    with pytest.raises(BindingError, match="/D: faceVertexIndices reach outside"):
        _mesh("/D", c.points, np.array([[0, 1, len(c.points)]]))
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.12)
    with pytest.raises(BindingError, match="/E: does not look like a head"):
        bind(_mesh("/E", sphere.vertices, sphere.faces))


def test_to_template_round_trips_character_poses(small):
    _, b = small
    moved = b.transfer(_pose(jawOpen=0.5, mouthSmileLeft=0.5))
    again = b.transfer(b.to_template(moved))
    face = b.regions["face"]
    assert np.linalg.norm(again[face] - moved[face], axis=1).mean() < 0.5e-3


def test_quads_and_triangles_bind_alike():
    c = make.remeshed(reduction=0.6, subdivide=0)
    quads = CharacterMesh.from_polygons("q", c.points, [4, 3], [0, 1, 2, 3, 4, 5, 6])
    np.testing.assert_array_equal(quads.triangles, [[0, 1, 2], [0, 2, 3], [4, 5, 6]])


def test_test_characters_are_reproducible():
    a, b = make.stylised(), make.stylised()
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.faces, b.faces)
    assert a.up_axis == "Z" and len(a.points) != len(default_head().points)
    r1, r2 = make.remeshed(), make.remeshed()
    np.testing.assert_array_equal(r1.points, r2.points)


def test_characters_import_neither_pxr_nor_torch():
    import subprocess
    import sys

    code = ("import difface_usd.characters, difface_usd.characters.make, sys; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('pxr', 'torch')))")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    assert out.strip() == "[]"
    code = "import difface_usd.stage.binding, difface_usd.bound, sys; print('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout.strip() == "False"


def _healthy(rest, frames, faces):
    from difface_usd.characters.health import breaking_triangles

    return len(breaking_triangles(rest, frames, faces)) == 0


def test_the_blink_repair_keeps_the_stylised_eye_corners_from_folding(stylised):
    """The stylised eye is bigger than the template's and sits outside it: carried through the
    binding alone, the closing lids fold its corner triangles. The repair solved at bind time keeps
    every triangle oriented and every edge within 3x on poses it was not solved on (the check set)
    and on a blink mixed with speech poses of its own."""
    from difface_usd.assets.healing import healed_head
    from difface_usd.characters.blinks import blink_poses

    c, b = stylised
    assert b.blink_repair and len(b.blink_repair.vertices) < 0.3 * len(c.points)
    faces = c.faces[(b.weights > 0)[c.faces].any(axis=1)]
    poses, _ = blink_poses("check")
    assert not _healthy(c.points, b.transfer(poses, repaired=False), faces)
    assert _healthy(c.points, b.transfer(poses), faces)
    head = healed_head()
    mixed = head.points + 0.93 * (head.blendshapes["eyeBlinkLeft"] + head.blendshapes["eyeBlinkRight"]) \
        + 0.25 * head.blendshapes["jawOpen"] + 0.1 * head.blendshapes["mouthPucker"]
    assert _healthy(c.points, b.transfer(mixed[None]), faces)


def test_repair_check_counts_what_the_repair_leaves_on_its_check_poses(stylised):
    """The stylised head's repair clears its check poses; the same binding without it breaks
    triangles a blink moves there, and only those count (a triangle no eye moves is not one)."""
    from dataclasses import replace

    from difface_usd.characters.blinks import CHECK_POSES, repair_check

    c, b = stylised
    repaired, bare = repair_check(b, c.faces), repair_check(replace(b, blink_repair=None), c.faces)
    assert repaired == {"blinkTriangles": bare["blinkTriangles"], "trianglesBreaking": 0, "posesBreaking": 0,
                        "poses": CHECK_POSES}
    assert 0 < bare["trianglesBreaking"] < bare["blinkTriangles"] < len(c.faces)
    assert 0 < bare["posesBreaking"] <= CHECK_POSES


def test_the_blink_repair_leaves_open_eyes_and_rest_untouched(stylised):
    c, b = stylised
    np.testing.assert_array_equal(b.transfer(default_head().points), c.points)
    posed = _pose(jawOpen=0.6, mouthSmileLeft=0.4, browInnerUp=0.5)
    scale = np.ptp(c.points, axis=0).max()
    assert np.abs(b.transfer(posed) - b.transfer(posed, repaired=False)).max() < 1e-6 * scale
    closing = b.transfer(_pose(eyeBlinkLeft=1.0)) - b.transfer(_pose(eyeBlinkLeft=1.0), repaired=False)
    assert np.abs(closing).max() > 1e-4 * scale          # ... and acts once the eye closes


def test_the_blink_repair_is_reproducible_and_in_the_digest(stylised):
    from dataclasses import replace

    from difface_usd.characters.blinks import solve_blink_repair

    c, b = stylised
    again = solve_blink_repair(rest=b.rest, triangles=c.faces, carry=lambda p: b.transfer(p, repaired=False))
    np.testing.assert_array_equal(again.vertices, b.blink_repair.vertices)
    np.testing.assert_array_equal(again.changes, b.blink_repair.changes)
    assert replace(b, blink_repair=None).digest() != b.digest()


def _closing(steps: int):
    """Template frames closing both eyes to 1.2 with the jaw opening: through the binding without
    the blink repair, they fold the stylised eye corners."""
    from difface_usd.assets.healing import HEALED_TARGETS, healed_head

    head = healed_head()
    blink = sum(head.blendshapes[n] for n in HEALED_TARGETS)
    return np.stack([head.points + t * blink + 0.3 * t * head.blendshapes["jawOpen"] for t in np.linspace(0, 1.2, steps)])


def test_the_fold_guard_unfolds_a_folding_take_smoothly_and_leaves_the_rest(stylised):
    """Frames that fold (here: a blink carried without its repair) come out healthy; frames that
    do not come near folding and fixed frames (keys) are untouched bit for bit; the change grows
    from nothing and moves no faster than the animation itself; the same frames, the same bits."""
    from difface_usd.characters.folds import FoldGuard

    c, b = stylised
    frames = b.transfer(_closing(13), repaired=False)
    guard = FoldGuard.for_mesh(rest=c.points, triangles=c.faces, moving=b.weights > 0)
    breaking = guard.health.breaking(frames).any(axis=1)
    assert breaking[6:].all() and not breaking[:3].any()
    out = guard.apply(frames, fixed=[12])
    assert not guard.health.breaking(out.points[:12]).any() and out.unresolved == ()
    np.testing.assert_array_equal(out.points[12], frames[12])                 # fixed
    untouched = [f for f in range(12) if f not in out.frames]
    assert untouched and untouched == list(range(len(untouched)))             # open eyes: as they were
    np.testing.assert_array_equal(out.points[untouched], frames[untouched])
    change = (out.points - frames).astype(np.float64)[:12]
    step = np.linalg.norm(np.diff(change, axis=0), axis=-1).max(axis=1)
    motion = np.linalg.norm(np.diff(frames[:12].astype(np.float64), axis=0), axis=-1).max(axis=1)
    assert (step <= 1.5 * motion).all() and 0 < out.max_change < 0.3 * np.ptp(c.points, axis=0).max()
    np.testing.assert_array_equal(guard.apply(frames, fixed=[12]).points, out.points)
    own = frames.copy()                                                       # in place: the same bits, in the given array
    again = guard.apply(own, fixed=[12], in_place=True)
    assert again.points is own and again.frames == out.frames
    np.testing.assert_array_equal(own, out.points)


def test_the_fold_guard_leaves_a_take_that_keeps_clear_of_folding_alone(stylised):
    from difface_usd.characters.folds import FoldGuard

    c, b = stylised
    frames = b.transfer(_closing(13))                                         # with the repair: healthy
    out = FoldGuard.for_mesh(rest=c.points, triangles=c.faces, moving=b.weights > 0).apply(frames)
    assert out.frames == () and out.max_change == 0.0
    np.testing.assert_array_equal(out.points, frames)


def test_torn_points_find_points_bound_across_the_template(stylised):
    """A point bound to a template triangle far from its neighbours' (here: a lip point moved
    onto a cheek triangle) moves apart from them at the mouth poses: it is reported, with its
    neighbours; the stylised head's own binding has none."""
    from dataclasses import replace

    from difface_usd.characters.binding import torn_points

    c, b = stylised
    assert len(torn_points(b, c.faces)) == 0
    lip = int(b.regions["lip_lower_mid"][0])
    cheek = int(np.flatnonzero(~np.isin(np.arange(len(c.points)), b.regions["lips"]) & (b.weights > 0))[0])
    triangles = b.triangles.copy()
    triangles[lip] = b.triangles[cheek]
    torn = torn_points(replace(b, triangles=triangles), c.faces)
    assert lip in torn and set(torn) <= set(np.unique(c.faces[(c.faces == lip).any(axis=1)]))
    assert len(torn_points(b, c.faces, limit=0.0)) > 0.5 * (b.weights > 0).sum()      # every moving edge


def _strip(gap_mm: float = 0.2):
    """A flat sheet in metres (x 0..10 mm, y -5..5 mm, 1 mm rows) whose two halves are joined by a
    strip ``gap_mm`` wide at y = 0, as a mesh finer than the template is where it smooths over a
    crease; and the ids of the strip's two rows."""
    xs = np.arange(11) * 1e-3
    ys = np.concatenate([np.arange(-5, 0) * 1e-3, [-gap_mm / 2e3, gap_mm / 2e3], np.arange(1, 6) * 1e-3])
    points = np.array([(x, y, 0.0) for y in ys for x in xs])
    n = len(xs)
    faces = []
    for r in range(len(ys) - 1):
        for c in range(n - 1):
            a, b, d, e = r * n + c, r * n + c + 1, (r + 1) * n + c, (r + 1) * n + c + 1
            faces += [(a, b, e), (a, e, d)]
    strip = np.flatnonzero(np.abs(points[:, 1]) < gap_mm / 1e3)
    return points, np.asarray(faces), strip


def test_the_crease_blend_moves_a_torn_strip_with_its_neighbours():
    """The strip's halves are pulled 0.5 mm apart each (the template's crease opening under it):
    unblended its 0.2 mm edges stretch 6x; blended, the strip moves as one and the opening is
    shared by the rows around it, within the 3x rule. Outside the band the motion is the bound one,
    bit for bit; rest stays rest and a shift of the whole sheet stays that shift."""
    from difface_usd.characters.creases import BAND_MM, CreaseBlend, crease_band
    from difface_usd.characters.health import TriangleHealth

    points, faces, strip = _strip()
    band, weights = crease_band(rest_mm=points * 1000, triangles=faces, torn=strip)
    assert set(strip) <= set(band) and (weights[np.isin(band, strip)] == 1).all()
    still = np.abs(points[:, 1]) > 0.5e-3                                    # points the binding leaves at rest
    assert not set(crease_band(rest_mm=points * 1000, triangles=faces, torn=strip, moving=~still)[0]) & set(np.flatnonzero(still))
    assert np.abs(points[band, 1]).max() <= (BAND_MM + 0.1) / 1000      # within BAND_MM of the strip
    blend = CreaseBlend(band, weights, 1.0, points * 1000, faces)
    opening = np.where(points[:, 1:2] > 0, 1.0, -1.0) * np.array([0.0, 0.5e-3, 0.0])
    moved = np.stack([np.zeros_like(points), opening, np.tile([1e-3, -2e-3, 3e-3], (len(points), 1))], axis=1)
    blended = moved.astype(np.float32)
    blend.apply(blended)
    outside = ~np.isin(np.arange(len(points)), band)
    np.testing.assert_array_equal(blended[outside], moved.astype(np.float32)[outside])
    np.testing.assert_array_equal(blended[:, 0], 0.0)
    np.testing.assert_allclose(blended[:, 2], moved[:, 2], atol=1e-9)
    health = TriangleHealth(points, faces)
    before = health.measure((points + moved[:, 1])[None])[1].max()
    after = health.measure((points + blended[:, 1])[None])[1].max()
    assert before > 5.5 and after < 3.0
    lower, upper = strip[points[strip, 1] < 0], strip[points[strip, 1] > 0]       # same x order
    opened = blended[upper, 1, 1] - blended[lower, 1, 1]
    assert np.abs(opened).max() < 0.1e-3        # the strip opens under 0.1 mm where its halves part 1 mm


def test_bind_blends_the_points_it_finds_torn(small, monkeypatch):
    """``bind`` gives a binding a crease blend around its torn points, in its digest; the test
    characters have none."""
    from difface_usd.characters import binding as binding_module

    c, b = small
    assert b.crease_blend is None
    torn = np.flatnonzero(np.isin(np.arange(len(c.points)), b.regions["lip_lower_mid"]))
    monkeypatch.setattr(binding_module, "torn_points", lambda binding, triangles: torn)
    blended = bind(_mesh(c.name, c.points, c.faces))
    assert blended.crease_blend and set(torn) <= set(blended.crease_blend.vertices)
    assert blended.digest() != b.digest()
    posed = np.stack([default_head().points, _pose(jawOpen=0.6)])
    plain, moved = b.transfer(posed), blended.transfer(posed)
    np.testing.assert_array_equal(moved[0], c.points)
    changed = np.flatnonzero(np.abs(moved[1] - plain[1]).max(axis=1) > 0)
    assert len(changed) and set(changed) <= set(blended.crease_blend.vertices)
