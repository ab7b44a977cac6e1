"""The binding of a character mesh to the template, and motion transfer through it.

Each character vertex is stored as a point over one triangle of the fitted template: the
triangle, barycentric coordinates of its projection and an offset along the triangle's normal.
Transfer moves it with the template below it and turns its offset from the template (the fit's
shape change plus the normal offset) with the triangle's local frame, so lips that roll and a jaw
that swings carry the character's own proportions; the change is added to the character's own
rest point, scaled back into the character's units. A weight per vertex fades the motion to rest
where the template does not reach (back of head, neck and body pieces, separate parts).
"""
from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp
import trimesh

from difface_usd.assets.healing import healed_blinks
from difface_usd.characters.alignment import Similarity, auto_align, landmark_align, refine
from difface_usd.characters.blinks import BlinkRepair, solve_blink_repair
from difface_usd.characters.creases import CreaseBlend, crease_band
from difface_usd.characters.fit import fit_template
from difface_usd.characters.health import unique_edges
from difface_usd.characters.mesh import CharacterMesh
from difface_usd.characters.regions import component_labels, derive_regions, main_component_mask
from difface_usd.characters.template import Template, default_template
from difface_usd.characters.vectors import cross
from difface_usd.cpus import map_chunks
from difface_usd.errors import BindingError

NOT_A_HEAD = 0.006          # m: 75th-percentile distance of the rigidly aligned face skin beyond this: no head
FAILED_FIT = 0.003          # m: median distance of the fitted face region beyond this: the fit failed
FULL_WEIGHT, NO_WEIGHT = 0.004, 0.015   # m from the fitted template: full motion up to here, none beyond
OUTSIDE_FULL, OUTSIDE_NONE = 0.25, 1.0  # barycentric overshoot: full motion up to here, none beyond
MAX_CLOUD = 60_000          # character points used for the rigid alignment
TURN_MIN = 5e-5             # m (template): offsets shorter than this are not turned (see Binding._operator)
LONG_OFFSET = 0.004         # m: offsets past this turn with the skin around them, past twice it fully (Binding._spread)
CHUNK_POINTS = 100_000      # character points transferred at once: bounds memory; arrays that stay in cache
                            # run faster (measured 2M -> 100k: 0.37 -> 0.27 s for a 5k-point character, same bits)
MIN_CHUNK_FRAMES = 8        # ... but never fewer frames a chunk (per-chunk set-up dominates a 100k-point character)
NEAR_TRIANGLES = 24         # candidates when the closest triangle faces the other way
REBIND_REACH = 0.001        # m: a triangle this much farther that holds the projection beats one that does not
REPORT_REGIONS = ("face", "lips", "jaw", "eyelids")


@dataclass(frozen=True, eq=False)
class Binding:
    """Where each character vertex sits on the fitted template; ``transfer`` carries motion across.

    Template space is the model's (metres, Y up, +Z forward); character space is the mesh's own.
    """

    template_points: np.ndarray      # [Vt, 3] the template's rest points
    template_faces: np.ndarray       # [Ft, 3] the template's triangles (``triangles`` index these)
    fitted: np.ndarray               # [Vt, 3] the template fitted onto the character, template space
    triangles: np.ndarray            # [Vc] template triangle of each character vertex
    barycentrics: np.ndarray         # [Vc, 2] (u, v) on that triangle's edges (b - a, c - a)
    offsets: np.ndarray              # [Vc] along the triangle's unit normal, template metres
    weights: np.ndarray              # [Vc] 1 = full motion, 0 = rest
    similarity: Similarity           # character -> template space
    rest: np.ndarray                 # [Vc, 3] the character's rest points, its own space
    inverse_vertices: np.ndarray     # [Vt, 3] character vertices around each fitted template vertex
    inverse_weights: np.ndarray      # [Vt, 3] their barycentric weights
    mesh_hash: str
    template_hash: str
    pivot: np.ndarray                # [3] derived neck pivot, character space
    regions: dict[str, np.ndarray] = field(default_factory=dict)
    residuals_mm: dict[str, float] = field(default_factory=dict)
    blink_repair: BlinkRepair | None = None   # the character's own eye corners (characters.blinks)
    crease_blend: CreaseBlend | None = None   # points bound across a fold of the template (characters.creases)

    @property
    def vertex_count(self) -> int:
        return len(self.rest)

    def digest(self) -> str:
        """sha256 of everything transfer reads: equal digests transfer identically."""
        h = hashlib.sha256()
        for a in (self.fitted, self.triangles, self.barycentrics, self.offsets, self.weights,
                  self.similarity.matrix(), self.rest, self.inverse_vertices, self.inverse_weights):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        if self.blink_repair:
            for a in (self.blink_repair.vertices, self.blink_repair.changes, self.blink_repair.knots):
                h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        if self.crease_blend:
            for a in (self.crease_blend.vertices, self.crease_blend.weights, [self.crease_blend.strength]):
                h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        return h.hexdigest()

    @functools.cached_property
    def _corners(self) -> sp.csr_matrix:
        """[Vc, Vt] barycentric weights of each character vertex's triangle corners."""
        u, v = self.barycentrics[:, 0], self.barycentrics[:, 1]
        weights = np.stack([1 - u - v, u, v], axis=1)
        rows = np.repeat(np.arange(self.vertex_count), 3)
        return sp.csr_matrix((weights.ravel(), (rows, self.template_faces[self.triangles].ravel())),
                             shape=(self.vertex_count, len(self.template_points)))

    @functools.cached_property
    def _operator(self) -> tuple[np.ndarray, sp.csr_matrix, sp.csr_matrix]:
        """(corner ids [3, T] of the template triangles whose frames are needed, ``A`` averaging
        them onto the template vertices whose turn is read, the sparse map ``W [B | S]``): ``W``
        the vertices' weights (a resting row has no entries), ``B``
        blends corner motion; ``S`` blends the vertices' frame turns ``dR`` applied to each vertex's
        offset ``q`` from the template (``sum_k s_k dR_k q``, ``s`` from ``_spread``). Offsets under
        TURN_MIN are left out: turning them moves a point by less than ``|dR| TURN_MIN`` (under
        0.02 mm for a 20 degree turn)."""
        faces = self.template_faces
        moving = np.flatnonzero(self.weights > 0)
        q = self.similarity.apply(self.rest[moving]) - (self._corners @ self.template_points)[moving]
        big = np.linalg.norm(q, axis=1) > TURN_MIN
        moving, q = moving[big], q[big]
        spread = self._spread(moving, q)                                        # [M, Vt]
        turning = np.unique(spread.indices)                                     # vertices whose turn is read
        needed = np.flatnonzero(np.isin(faces, turning).any(axis=1))            # triangles around them
        rows = np.searchsorted(turning, faces[needed].ravel())
        inside = np.isin(faces[needed].ravel(), turning)
        incident = sp.csr_matrix((np.ones(int(inside.sum())), (rows[inside], np.repeat(np.arange(len(needed)), 3)[inside])),
                                 shape=(len(turning), len(needed)))
        average = sp.diags(1.0 / np.maximum(np.asarray(incident.sum(axis=1)).ravel(), 1.0)) @ incident
        entry = spread.tocoo()
        values = entry.data[:, None] * q[entry.row]                             # [nnz, j]
        cols = 3 * np.searchsorted(turning, entry.col)[:, None] + np.arange(3)
        turn = sp.csr_matrix((values.ravel(), (np.repeat(moving[entry.row], 3), cols.ravel())),
                             shape=(self.vertex_count, 3 * len(turning)))
        operator = (sp.diags(self.weights) @ sp.hstack([self._corners, turn])).tocsr()
        operator.eliminate_zeros()
        return (np.ascontiguousarray(faces[needed].T), average.tocsr().astype(np.float32), operator.astype(np.float32))

    def _spread(self, moving: np.ndarray, q: np.ndarray) -> sp.csr_matrix:
        """[M, Vt] weights of the template vertices whose turns turn each offset: the vertex's
        triangle corners (barycentric), blended for an offset longer than LONG_OFFSET into a
        Gaussian over the template skin of width ``|q|``. A long offset (a longer jaw: 13 mm under
        the chin) turned by its own triangle's frame would follow a fold of the template's skin
        its neighbours, bound a triangle away, do not share, and squash the character's triangles."""
        corners = self._corners[moving]
        length = np.linalg.norm(q, axis=1)
        t = np.clip((length - LONG_OFFSET) / LONG_OFFSET, 0.0, 1.0)
        mix = t * t * (3 - 2 * t)
        long = np.flatnonzero(mix > 0)
        if len(long) == 0:
            return corners.tocsr()
        from scipy.spatial import cKDTree

        skin = np.flatnonzero(self._skin_vertices)
        below = (corners @ self.template_points)[long]
        near = cKDTree(self.template_points[skin]).query_ball_point(below, 2.0 * length[long])
        rows = np.repeat(long, [len(n) for n in near])
        cols = skin[np.concatenate(near).astype(np.int64)]
        gauss = np.exp(-0.5 * np.sum((self.template_points[cols] - below[np.searchsorted(long, rows)]) ** 2, axis=1)
                       / length[rows] ** 2)
        gauss = sp.csr_matrix((gauss, (rows, cols)), shape=corners.shape)
        gauss = sp.diags(1.0 / np.maximum(np.asarray(gauss.sum(axis=1)).ravel(), 1e-30)) @ gauss
        return (sp.diags(1.0 - mix) @ corners + sp.diags(mix) @ gauss).tocsr()

    @functools.cached_property
    def rest_mm(self) -> np.ndarray:
        """[Vc, 3] the character's rest points in template space, millimetres (the crease blend's units)."""
        return self.similarity.apply(self.rest) * 1000.0

    @functools.cached_property
    def _skin_vertices(self) -> np.ndarray:
        """[Vt] bool: the template's connected part the character is bound to (not eyes or teeth)."""
        labels = component_labels(self.template_faces, len(self.template_points))
        return labels == labels[self.template_faces[self.triangles[0], 0]]

    def transfer(self, template_points: np.ndarray, *, repaired: bool = True) -> np.ndarray:
        """Deformed template points ``[..., Vt, 3]`` (template space, metres) -> the character's
        points ``[..., Vc, 3]`` in its own space (float32); ``repaired``: with the binding's blink
        repair added (``characters.blinks``; the bind itself solves it on the unrepaired transfer).

        A bound point moves with the point below it on the template (the barycentric blend of its
        triangle's corner motion, ``B d``), and its offset from that point (the fit's shape change
        plus the offset along the normal) turns with the template's local frames: each corner's turn
        ``dR`` is the mean over its triangles of ``F' F^T - I`` (orthonormal triangle frames), blended
        like the motion, so neighbouring vertices turn alike. A rotating jaw swings a longer jaw
        about the same hinge, and rigid motion stays rigid. One sparse product per chunk of frames;
        frames are computed only for triangles with a corner the chunk moves (a face animation
        leaves the back of the head, a quarter of the template, exactly at rest).
        """
        x = np.asarray(template_points, dtype=np.float64)
        if x.shape[-2:] != self.template_points.shape:
            raise BindingError(f"transfer needs template points [..., {len(self.template_points)}, 3], "
                               f"got {list(x.shape)}")
        lead = x.shape[:-2]
        flat = x.reshape(-1, *self.template_points.shape)
        out = np.empty((len(flat), self.vertex_count, 3), np.float32)
        chunk = max(MIN_CHUNK_FRAMES, CHUNK_POINTS // self.vertex_count)
        map_chunks(lambda start, stop: self._transfer_chunk(flat[start:stop], out[start:stop]), len(flat), chunk)
        if repaired and self.blink_repair:
            self.blink_repair.apply(out, flat, self.template_points)
        return out.reshape(*lead, self.vertex_count, 3)

    @functools.cached_property
    def _rest32(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(character rest [Vc, 3], template rest [Vt, 3]) in float32, as each chunk adds them."""
        return self.rest.astype(np.float32), self.template_points.astype(np.float32)

    @functools.cached_property
    def _rest_frames(self) -> np.ndarray:
        """[T, 3, 3] orthonormal frames of the template triangles ``_operator`` reads, at rest."""
        corners = self._operator[0]
        return _orthonormal_frames(self._rest32[1][:, None], corners)[:, 0]

    def _transfer_chunk(self, flat: np.ndarray, out: np.ndarray) -> None:
        """``transfer`` of template frames ``flat [C, Vt, 3]`` into ``out [C, Vc, 3]`` (no repair)."""
        corners, average, operator = self._operator
        rest, template = self._rest32
        to_character = (self.similarity.rotation / self.similarity.scale).astype(np.float32)   # v @ this
        vt, nt = len(template), average.shape[0]
        d = (flat - self.template_points).astype(np.float32).transpose(1, 0, 2)              # [Vt, C, 3]
        c = d.shape[1]
        live = np.flatnonzero((d != 0).any(axis=(1, 2))[corners].any(axis=0))   # the others do not turn
        frames = self._rest_frames[live]
        change = _orthonormal_frames(template[:, None] + d, corners[:, live]) - frames[:, None]   # [L, C, 3, 3]
        # F'F^T - I as (F' - F) F^T: exactly zero at rest; einsum's optimised path orders the loops 3x faster
        turn = np.einsum("lcik,ljk->lcij", change, frames, optimize=True)
        turn = (average[:, live] @ turn.reshape(len(live), 9 * c)).reshape(nt, c, 3, 3)
        turn = turn.transpose(0, 3, 1, 2) @ to_character                        # [turning, j, C, out]
        rhs = np.concatenate([(d @ to_character).reshape(vt, 3 * c), turn.reshape(3 * nt, 3 * c)])
        moved = (operator @ rhs).reshape(self.vertex_count, c, 3)
        if self.crease_blend:
            self.crease_blend.apply(moved)
        # in place (a 100k-point chunk's temporaries cost more than its product), each point's 12 bytes
        # moved as one item: numpy copies an inner axis of 3 floats 2x slower
        point = np.dtype((np.void, 12))
        out.view(point)[..., 0] = moved.view(point)[..., 0].T
        out += rest

    def to_template(self, character_points: np.ndarray) -> np.ndarray:
        """Character points ``[..., Vc, 3]`` -> template points ``[..., Vt, 3]`` whose transfer
        approximates them (the engine needs keyframes in template space; paste them exactly after)."""
        c = np.asarray(character_points, dtype=np.float64)
        moved = self.similarity.apply_vector(c - self.rest)                    # template units
        around = (moved[..., self.inverse_vertices, :] * self.inverse_weights[:, :, None]).sum(axis=-2)
        return (self.template_points + around).astype(np.float32)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.sqrt(np.einsum("...i,...i->...", v, v)), 1e-12)[..., None]


def _orthonormal_frames(points: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """[T, F, 3, 3] rotation frames of triangles ``corners`` [3, T] on ``points`` [Vt, F, 3]: columns
    the first edge's direction, the in-plane perpendicular and the unit normal."""
    a = points[corners[0]]
    e1, e2 = points[corners[1]] - a, points[corners[2]] - a
    x, z = _unit(e1), _unit(cross(e1, e2))
    return np.stack([x, cross(z, x), z], axis=-1)


def _cloud(mesh: CharacterMesh) -> np.ndarray:
    """Vertices and triangle centres: a point cloud dense enough for ICP on coarse meshes too."""
    cloud = np.concatenate([mesh.points, mesh.points[mesh.triangles].mean(axis=1)])
    step = max(1, len(cloud) // MAX_CLOUD)
    return cloud[::step]


def align(template: Template, mesh: CharacterMesh, landmarks: dict[str, int] | None) -> Similarity:
    cloud = _cloud(mesh)
    if landmarks:
        similarity, residual = refine(template, cloud, landmark_align(template, mesh.points, landmarks, mesh.name))
        how = "from the landmarks"
    else:
        similarity, orientation, residual = auto_align(template, cloud)
        how = f"the best alignment ({orientation})"
    if residual > NOT_A_HEAD:
        raise BindingError(f"{mesh.name}: does not look like a head: {how} leaves a quarter of the template face "
                           f"over {residual * 1000:.1f} mm from the mesh (heads fit within {NOT_A_HEAD * 1000:.0f} mm)"
                           + ("" if landmarks else "; give --landmarks if it is one"))
    return similarity


def _candidates(fitted_skin: trimesh.Trimesh, points: np.ndarray, normals: np.ndarray):
    """The NEAR_TRIANGLES skin triangles around each point: ids, closest distances and whether each
    faces the way the point's normal does, all [n, k]."""
    from scipy.spatial import cKDTree

    k = min(NEAR_TRIANGLES, len(fitted_skin.faces))
    _, cand = cKDTree(fitted_skin.triangles_center).query(points, k=k)
    cand = cand.reshape(len(points), k)
    where = np.repeat(points, k, axis=0)
    near = trimesh.triangles.closest_point(fitted_skin.triangles[cand.ravel()], where)
    d = np.linalg.norm(near - where, axis=1).reshape(-1, k)
    facing = np.einsum("ij,ij->i", fitted_skin.face_normals[cand.ravel()], np.repeat(normals, k, axis=0)) >= 0
    return cand, d, facing.reshape(-1, k)


def _project(fitted_skin: trimesh.Trimesh, points: np.ndarray, normals: np.ndarray):
    """Closest skin triangle per point, preferring one that faces the same way (a vertex of the upper
    lip must not land on the lower lip that touches it)."""
    closest, dist, tri = trimesh.proximity.closest_point(fitted_skin, points)
    wrong = np.flatnonzero(np.einsum("ij,ij->i", fitted_skin.face_normals[tri], normals) < 0)
    if len(wrong):
        cand, d, facing = _candidates(fitted_skin, points[wrong], normals[wrong])
        best = np.argmin(np.where(facing, d, d + 1.0), axis=1)      # any facing triangle beats every other one
        rows = np.arange(len(wrong))
        tri[wrong], dist[wrong] = cand[rows, best], d[rows, best]
    return tri, dist


def _overshoot(barycentrics: np.ndarray) -> np.ndarray:
    """How far outside its triangle a projection lies (0 inside), in barycentric units."""
    u, v = barycentrics[..., 0], barycentrics[..., 1]
    return np.maximum(-np.minimum(np.minimum(u, v), 1 - u - v), 0.0)


def _rebind_outside(fitted_skin: trimesh.Trimesh, points: np.ndarray, normals: np.ndarray, tri: np.ndarray,
                    dist: np.ndarray) -> None:
    """Move vertices whose projection falls outside their closest triangle (a mouth corner bound
    across a crease) to a nearby same-facing triangle that holds it: within REBIND_REACH of the
    closest distance. A vertex left outside would fade (``_inside``) and shear against its
    neighbours, which move fully. In place."""
    bary, _ = _frame_coordinates(fitted_skin, tri, points)
    out = np.flatnonzero(_overshoot(bary) > OUTSIDE_FULL)
    if len(out) == 0:
        return
    cand, d, facing = _candidates(fitted_skin, points[out], normals[out])
    where = np.repeat(points[out], cand.shape[1], axis=0)
    over = _overshoot(_frame_coordinates(fitted_skin, cand.ravel(), where)[0]).reshape(cand.shape)
    usable = facing & (d <= dist[out, None] + REBIND_REACH)
    best = np.argmin(np.where(usable, over, np.inf), axis=1)
    rows = np.arange(len(out))
    better = usable[rows, best] & (over[rows, best] < _overshoot(bary[out]))
    tri[out[better]] = cand[rows, best][better]
    dist[out[better]] = d[rows, best][better]


def _frame_coordinates(fitted_skin: trimesh.Trimesh, tri: np.ndarray, points: np.ndarray):
    """(u, v) of the projection on each triangle's plane and the offset along its unit normal: exact."""
    corners = fitted_skin.triangles[tri]
    a, e1, e2 = corners[:, 0], corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    normal = fitted_skin.face_normals[tri]
    rel = points - a
    offset = np.einsum("ij,ij->i", rel, normal)
    planar = rel - offset[:, None] * normal
    gram = np.stack([np.einsum("ij,ij->i", e1, e1), np.einsum("ij,ij->i", e1, e2),
                     np.einsum("ij,ij->i", e2, e2)], axis=1)
    r1, r2 = np.einsum("ij,ij->i", planar, e1), np.einsum("ij,ij->i", planar, e2)
    det = gram[:, 0] * gram[:, 2] - gram[:, 1] ** 2
    u = (gram[:, 2] * r1 - gram[:, 1] * r2) / det
    v = (gram[:, 0] * r2 - gram[:, 1] * r1) / det
    return np.stack([u, v], axis=1), offset


def _falloff(distance: np.ndarray) -> np.ndarray:
    t = np.clip((NO_WEIGHT - distance) / (NO_WEIGHT - FULL_WEIGHT), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _inside(barycentrics: np.ndarray) -> np.ndarray:
    """1 for a projection on or near its triangle, fading to 0 for one far outside it (a vertex over a
    fold or the template's open edge, where the triangle's frame would swing it about)."""
    return np.clip(1.0 - (_overshoot(barycentrics) - OUTSIDE_FULL) / (OUTSIDE_NONE - OUTSIDE_FULL), 0.0, 1.0)


def _inverse(surface: trimesh.Trimesh, fitted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    closest, _, tri = trimesh.proximity.closest_point(surface, fitted)
    corners = surface.faces[tri]
    bary = trimesh.triangles.points_to_barycentric(surface.triangles[tri], closest)
    return corners.astype(np.int64), np.clip(bary, 0.0, 1.0) / np.clip(bary, 0.0, 1.0).sum(axis=1, keepdims=True)


def _residuals(template: Template, distance: np.ndarray) -> dict[str, float]:
    out = {}
    for name in REPORT_REGIONS:
        d = distance[template.regions[name]] * 1000.0
        out[f"{name}Median"] = round(float(np.median(d)), 4)
        out[f"{name}P95"] = round(float(np.percentile(d, 95)), 4)
    return out


def bind(mesh: CharacterMesh, *, landmarks: dict[str, int] | None = None,
         template: Template | None = None) -> Binding:
    """Fit the template to ``mesh`` and bind every vertex; raises BindingError for a failed fit."""
    template = template or default_template()
    similarity = align(template, mesh, landmarks)
    surface = trimesh.Trimesh(similarity.apply(mesh.points), mesh.triangles, process=False)
    main = _skin_part(template, surface)
    anchors = None if not landmarks else {template.landmarks[k]: surface.vertices[v] for k, v in landmarks.items()}
    fit = fit_template(template, trimesh.Trimesh(surface.vertices, mesh.triangles[main[mesh.triangles].all(axis=1)],
                                                 process=False), landmarks=anchors)
    residuals = _residuals(template, fit.distance)
    if residuals["faceMedian"] > FAILED_FIT * 1000:
        raise BindingError(f"{mesh.name}: the template fit failed: its face lies {residuals['faceMedian']:.1f} mm "
                           f"(median) from the mesh, more than {FAILED_FIT * 1000:.0f} mm; give --landmarks")
    skin = trimesh.Trimesh(fit.points, template.faces[template.skin_faces], process=False)
    normals = surface.vertex_normals * _winding(surface, skin)
    local, dist = _project(skin, surface.vertices, normals)
    _rebind_outside(skin, surface.vertices, normals, local, dist)
    barycentrics, offsets = _frame_coordinates(skin, local, surface.vertices)
    weights = np.where(main, _falloff(dist) * _inside(barycentrics), 0.0)
    triangles = template.skin_faces[local]
    inverse_vertices, inverse_weights = _inverse(surface, fit.points)
    pivot = similarity.invert(template.pivot + (fit.points - template.points)[template.skin].mean(axis=0))
    regions = derive_regions(template, fit.points, surface.vertices, triangles=triangles,
                             barycentrics=barycentrics, weights=weights, components=main)
    binding = Binding(template_points=template.points, template_faces=template.faces, fitted=fit.points,
                      triangles=triangles, barycentrics=barycentrics, offsets=offsets, weights=weights,
                      similarity=similarity, rest=mesh.points, inverse_vertices=inverse_vertices,
                      inverse_weights=inverse_weights, mesh_hash=mesh.hash, template_hash=template.hash,
                      pivot=pivot, regions=regions, residuals_mm=residuals)
    torn = torn_points(binding, mesh.triangles)
    if len(torn):
        band, band_weights = crease_band(rest_mm=binding.rest_mm, triangles=mesh.triangles,
                                         torn=torn, moving=weights > 0)
        binding = replace(binding, crease_blend=CreaseBlend.for_binding(binding, mesh.triangles, vertices=band,
                                                                        weights=band_weights))
    if not healed_blinks().applies_to(template.points):
        return binding          # the repair follows the shipped head's healed blinks
    repair = solve_blink_repair(rest=mesh.points, triangles=mesh.triangles,
                                carry=functools.partial(binding.transfer, repaired=False))
    return replace(binding, blink_repair=repair)


TORN = 3.0                  # bound motion across an edge past this many times its length: torn
TORN_POSES = ({"jawOpen": 1.0}, {"mouthSmileLeft": 1.0, "mouthSmileRight": 1.0}, {"mouthPucker": 1.0},
              {"mouthFunnel": 1.0})


def torn_points(binding: Binding, triangles: np.ndarray, *, limit: float = TORN) -> np.ndarray:
    """Ids of the character points on an edge whose ends, carried by the template points below
    them, move apart by more than ``limit`` times the edge's length at the shipped head's jaw and mouth
    poses: points bound across a fold of the template (a mesh finer than the template, smoothing
    over it). Their triangles would fold as the mouth moves; ``bind`` blends their motion with their
    neighbours' (``characters.creases``). Empty for a binding to another template."""
    from difface_usd.assets import default_head

    if binding.template_hash != default_template().hash:
        return np.zeros(0, np.int64)
    shapes = default_head().blendshapes
    motion = np.stack([sum(value * shapes[name].astype(np.float64) for name, value in pose.items())
                       for pose in TORN_POSES], axis=1)                                   # [Vt, P, 3]
    below = (binding._corners @ motion.reshape(len(motion), -1)).reshape(binding.vertex_count, len(TORN_POSES), 3)
    edges = unique_edges(triangles)
    edges = edges[(binding.weights[edges] > 0).all(axis=1)]
    length = np.linalg.norm(binding.rest[edges[:, 0]] - binding.rest[edges[:, 1]], axis=1) * binding.similarity.scale
    apart = np.linalg.norm(below[edges[:, 0]] - below[edges[:, 1]], axis=-1).max(axis=1)
    return np.unique(edges[apart > limit * np.maximum(length, 1e-12)])


def _skin_part(template: Template, surface: trimesh.Trimesh) -> np.ndarray:
    """The character's connected part that the aligned template skin lies on (its own skin)."""
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(template.points[template.skin]).query(surface.vertices)
    return main_component_mask(surface.faces, len(surface.vertices), dist < FULL_WEIGHT)


def _winding(surface: trimesh.Trimesh, skin: trimesh.Trimesh) -> float:
    from difface_usd.characters.fit import orientation_sign

    return orientation_sign(surface, skin.vertices, skin.vertex_normals) if len(surface.faces) else 1.0
