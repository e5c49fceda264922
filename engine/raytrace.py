"""Ground-truth ambient occlusion, ray traced on the CPU with Embree (embreex).

AO(p) = (1/π) ∫ V(p, ω) cos θ dω over the hemisphere of the *geometric* normal at p, where
V = 1 when no surface is hit within the world-space radius R. 1 = open, 0 = fully occluded,
1 where a pixel sees no geometry.

Sampling: each pixel draws one of ``N_TABLES`` cosine-weighted point sets (first coordinate
stratified into ``rays`` strata, second a randomly shifted radical inverse, i.e. a randomised
Hammersley set) and rotates it by a random angle about its normal. All randomness comes from
``numpy.random.default_rng(seed)``, so a seed gives bit-identical output. Directions are produced
by one SGEMM per (table, chunk) and rays are traced on ``threads`` threads (Embree releases the
GIL), which is what keeps ray generation cheaper than tracing.

Ray origins are offset along the facing geometric normal by a distance relative to the
magnitude of the hit position, so the offset is safe at any scene scale; positions are kept in
scene-local (centred) coordinates to keep float32 precision.

Standard error: with N rays the estimator's per-pixel standard error is at most 0.5/√N before
stratification (289 rays → ≤ 0.0294).
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .camera import Camera
from .errors import InputError
from .optional import require
from .scene import Mesh, Scene

N_TABLES = 16
CHUNK_RAYS = 1 << 20
OFFSET_REL = 2.0 ** -14
# Neighbouring depth-buffer pixels whose depths differ by more than this ratio are not joined
# (:func:`depth_buffer_triangles`): a jump read as a discontinuity.
DEPTH_BREAK = 1.1


@dataclass
class PrimaryHits:
    depth: np.ndarray       # H×W float32 linear view depth, 0 = miss
    position: np.ndarray    # H×W×3 float64 scene-local hit positions
    normal: np.ndarray      # H×W×3 float64 unit geometric normals facing the camera, world space
    mask: np.ndarray        # H×W bool


@dataclass
class TraceStats:
    rays: int = 0
    seconds: float = 0.0

    @property
    def rays_per_second(self) -> float:
        return self.rays / self.seconds if self.seconds > 0 else 0.0


def _radical_inverse2(n: np.ndarray) -> np.ndarray:
    n = n.astype(np.uint32)
    n = ((n << 16) | (n >> 16)).astype(np.uint32)
    n = (((n & 0x00FF00FF) << 8) | ((n & 0xFF00FF00) >> 8)).astype(np.uint32)
    n = (((n & 0x0F0F0F0F) << 4) | ((n & 0xF0F0F0F0) >> 4)).astype(np.uint32)
    n = (((n & 0x33333333) << 2) | ((n & 0xCCCCCCCC) >> 2)).astype(np.uint32)
    n = (((n & 0x55555555) << 1) | ((n & 0xAAAAAAAA) >> 1)).astype(np.uint32)
    return n.astype(np.float64) * (1.0 / 4294967296.0)


def sample_tables(rays: int, rng: np.random.Generator, n_tables: int = N_TABLES) -> np.ndarray:
    """``n_tables`` × rays × 3 cosine-weighted local directions (z = normal), float32."""
    i = np.arange(rays)
    u1 = (i[None, :] + rng.random((n_tables, rays))) / rays
    u2 = (_radical_inverse2(i)[None, :] + rng.random((n_tables, 1))) % 1.0
    r = np.sqrt(u1)
    phi = 2.0 * math.pi * u2
    z = np.sqrt(np.maximum(0.0, 1.0 - u1))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1).astype(np.float32)


def orthonormal_frames(n: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """P×3×3 frames whose rows are (tangent, bitangent, normal), rotated by ``angle`` about n."""
    # Duff et al. 2017, branchless ONB.
    sign = np.where(n[:, 2] >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + n[:, 2])
    b = n[:, 0] * n[:, 1] * a
    t = np.stack([1.0 + sign * n[:, 0] ** 2 * a, sign * b, -sign * n[:, 0]], axis=-1)
    bt = np.stack([b, sign + n[:, 1] ** 2 * a, -n[:, 1]], axis=-1)
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    t2 = c * t + s * bt
    b2 = -s * t + c * bt
    return np.stack([t2, b2, n], axis=1)


def depth_buffer_triangles(depth: np.ndarray, break_ratio: float = DEPTH_BREAK) -> np.ndarray:
    """The surface a depth buffer holds, as F×3 indices into its H·W pixels (row-major): every
    2×2 block of pixels is split into two triangles (top-left, top-right, bottom-right) and
    (top-left, bottom-right, bottom-left), and a triangle is kept where its three pixels have
    depth > 0 and its largest depth is at most ``break_ratio`` × its smallest (a larger jump
    is read as a discontinuity, across which the buffer says nothing)."""
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise InputError(f"depth: expected an H×W array, got shape {depth.shape}")
    if not break_ratio >= 1.0:
        raise InputError(f"break_ratio must be >= 1, got {break_ratio}")
    h, w = depth.shape
    idx = np.arange(h * w).reshape(h, w)
    corners = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    flat = depth.reshape(-1).astype(np.float64)
    out = []
    for tri in ((0, 1, 3), (0, 3, 2)):
        v = [corners[k].reshape(-1) for k in tri]
        d = np.stack([flat[i] for i in v])
        lo = d.min(axis=0)
        keep = (lo > 0) & (d.max(axis=0) <= break_ratio * lo)
        out.append(np.stack([i[keep] for i in v], axis=-1))
    return np.concatenate(out).astype(np.int64)


class AOTracer:
    """An Embree scene of a :class:`Scene`, for primary rays and AO rays.

    Args:
        scene: the geometry (all meshes).
        threads: tracing threads (default: CPU count).
    """

    def __init__(self, scene: Scene, threads: int | None = None,
                 centre: np.ndarray | None = None):
        rtcs = require("embreex.rtcore_scene", "the ground-truth ray tracer")
        TriangleMesh = require("embreex.mesh_construction", "the ground-truth ray tracer") \
            .TriangleMesh

        self.scene = scene
        tri = scene.triangles()
        # scene-local coordinates are relative to this point (another tracer's, to share its
        # positions)
        self.centre = scene.bounds().mean(axis=0) if centre is None else \
            np.asarray(centre, np.float64)
        # Non-robust traversal is ~20% faster here and gave identical AO in our checks; the
        # normal-direction origin offset keeps rays off their own surface.
        self._embree = rtcs.EmbreeScene(robust=False)
        TriangleMesh(self._embree, np.ascontiguousarray(tri - self.centre, dtype=np.float32))
        self.threads = threads or os.cpu_count() or 1
        self.stats = TraceStats()

    def cast(self, origins: np.ndarray, directions: np.ndarray, far: float = 3.0e38):
        """Nearest hits of arbitrary rays (world space): (t, triangle index; -1 = miss).

        ``t`` is inf for a miss. Triangle indices refer to ``scene.triangles()``.
        """
        o = np.ascontiguousarray(np.asarray(origins, np.float64) - self.centre, np.float32)
        d = np.ascontiguousarray(directions, np.float32)
        res = self._embree.run(o, d, dists=np.full(len(d), np.float32(far)), output=1)
        prim = np.where(res["geomID"] >= 0, res["primID"], -1)
        return np.where(prim >= 0, res["tfar"].astype(np.float64), np.inf), prim

    @property
    def face_normals(self) -> np.ndarray:
        """Unit normals of ``scene.triangles()`` from their winding (F×3 float64)."""
        if getattr(self, "_face_normals", None) is None:
            tri = self.scene.triangles()
            n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            ln = np.linalg.norm(n, axis=1, keepdims=True)
            self._face_normals = np.divide(n, ln, out=np.zeros_like(n), where=ln > 0)
        return self._face_normals

    # ----------------------------------------------------------------------- primary rays
    def primary(self, camera: Camera) -> PrimaryHits:
        """Cast one ray through each pixel centre."""
        eye, d = camera.world_rays()     # eye: (3,), or H×W×3 for an orthographic camera
        h, w = camera.height, camera.width
        d = d.reshape(-1, 3)
        o_local = np.broadcast_to(eye - self.centre, (h, w, 3)).reshape(-1, 3)
        origins = o_local.astype(np.float32)
        dists = np.full(len(d), np.float32(camera.far))
        res = self._embree.run(origins, d.astype(np.float32), dists=dists, output=1)
        hit = res["geomID"] >= 0
        t = res["tfar"].astype(np.float64)
        ng = res["Ng"].astype(np.float64)
        ln = np.linalg.norm(ng, axis=1, keepdims=True)
        ng = np.divide(ng, ln, out=np.zeros_like(ng), where=ln > 0)
        hit &= ln[:, 0] > 0
        ng = np.where((np.sum(ng * d, axis=1) > 0)[:, None], -ng, ng)
        fwd = -camera.basis()[2]
        depth = np.where(hit, t * (d @ fwd), 0.0)
        hit &= depth >= camera.near
        depth = np.where(hit, depth, 0.0)
        pos = o_local + t[:, None] * d
        return PrimaryHits(depth.reshape(h, w).astype(np.float32), pos.reshape(h, w, 3),
                           np.where(hit[:, None], ng, 0.0).reshape(h, w, 3), hit.reshape(h, w))

    def visible_triangles(self, camera: Camera, supersample: int = 4) -> np.ndarray:
        """Indices (into ``scene.triangles()``, sorted) of the triangles that the view shows:
        those hit by primary rays through a ``supersample`` × ``supersample`` grid in every
        pixel, so that triangles smaller than a pixel are found too."""
        if int(supersample) < 1:
            raise InputError(f"supersample must be >= 1, got {supersample}")
        s = int(supersample)
        fine = Camera.from_dict({**camera.to_dict(), "width": camera.width * s,
                                 "height": camera.height * s})
        eye, d = fine.world_rays()
        o = np.broadcast_to(eye, d.shape).reshape(-1, 3)
        _, prim = self.cast(o, d.reshape(-1, 3), fine.far)
        return np.unique(prim[prim >= 0])

    def visible_only(self, camera: Camera, supersample: int = 4) -> "AOTracer":
        """A tracer over only the triangles the view shows (:meth:`visible_triangles`), in
        this tracer's scene-local coordinates: AO rays from this tracer's primary hits find
        only visible occluders. AO against it is what a method that knows every visible
        surface (both of its sides, its whole triangle) but nothing hidden could reach; with
        the same seed it is never darker than this tracer's AO."""
        tri = self.scene.triangles()[self.visible_triangles(camera, supersample)]
        faces = np.arange(3 * len(tri), dtype=np.int64).reshape(-1, 3)
        sub = Scene([Mesh("visible", tri.reshape(-1, 3), faces)],
                    name=f"{self.scene.name} (visible)")
        return AOTracer(sub, self.threads, centre=self.centre)

    def depth_buffer_only(self, hits: PrimaryHits,
                          break_ratio: float = DEPTH_BREAK) -> "AOTracer":
        """A tracer over the surface that the view's depth buffer holds and nothing else: a
        vertex at every pixel's primary hit (``hits``, from :meth:`primary`), joined to its
        neighbours by :func:`depth_buffer_triangles`, in this tracer's scene-local
        coordinates. AO against it is what a screen-space method reaches that reads the
        buffer exactly as a thin two-sided surface, with every ray (no slices, steps or
        noise): less than :meth:`visible_only` knows (one sample a pixel, no back faces,
        nothing behind a discontinuity), although a joined small step can stand in for a
        wall that the buffer does not show, so it is not bounded by the GT."""
        faces = depth_buffer_triangles(hits.depth, break_ratio)    # 0 where a ray missed
        verts = hits.position.reshape(-1, 3) + self.centre
        sub = Scene([Mesh("depth buffer", verts, faces)], name=f"{self.scene.name} (depth buffer)")
        return AOTracer(sub, self.threads, centre=self.centre)

    # --------------------------------------------------------------------------- AO rays
    def ambient_occlusion(self, position: np.ndarray, normal: np.ndarray, radius: float,
                          rays: int, seed: int = 0, progress=None) -> np.ndarray:
        """AO at P points (scene-local positions, unit normals), float32 in [0, 1].

        Args:
            position: P×3 scene-local positions (as :meth:`primary` returns them).
            normal: P×3 unit normals of the hemisphere.
            radius: world-space occlusion radius R (> 0, may be inf).
            rays: rays per point (≥ 1).
            seed: RNG seed; the same seed gives bit-identical output.
            progress: optional callable(n_rays_done).
        """
        if not (radius > 0):
            raise InputError(f"radius must be > 0, got {radius}")
        if int(rays) < 1:
            raise InputError(f"rays must be >= 1, got {rays}")
        rays = int(rays)
        position = np.asarray(position, np.float64).reshape(-1, 3)
        normal = np.asarray(normal, np.float64).reshape(-1, 3)
        p_count = len(position)
        out = np.ones(p_count, np.float32)
        if p_count == 0:
            return out
        rng = np.random.default_rng(seed)
        tables = sample_tables(rays, rng)
        table_of = rng.integers(0, N_TABLES, p_count)
        angle = rng.random(p_count) * (2.0 * math.pi)
        frames = orthonormal_frames(normal, angle).astype(np.float32)
        scale = np.maximum(np.abs(position).max(axis=1), 1e-30)
        origins = (position + normal * (OFFSET_REL * scale)[:, None]).astype(np.float32)
        far = np.float32(min(radius, 3.0e38))
        # Jobs are blocks of neighbouring pixels (coherent rays); inside a block, pixels are
        # grouped by their table so each group's directions come from one SGEMM.
        per_chunk = max(1, CHUNK_RAYS // rays)
        jobs = [np.arange(s, min(s + per_chunk, p_count)) for s in range(0, p_count, per_chunk)]

        def run(block):
            order = block[np.argsort(table_of[block], kind="stable")]
            ks = table_of[order]
            bounds = np.flatnonzero(np.diff(ks)) + 1
            dirs, orgs, counts = [], [], []
            for grp in np.split(order, bounds):
                g = len(grp)
                f = frames[grp]                                        # G×3×3
                d = tables[table_of[grp[0]]] @ f.transpose(1, 0, 2).reshape(3, g * 3)
                dirs.append(d.reshape(rays * g, 3))                    # ray = (s, pixel)
                orgs.append(np.broadcast_to(origins[grp][None], (rays, g, 3)).reshape(-1, 3))
                counts.append(g)
            dirs = np.concatenate(dirs) if len(dirs) > 1 else dirs[0]
            orgs = np.concatenate(orgs) if len(orgs) > 1 else orgs[0]
            dist = np.full(len(dirs), far, np.float32)
            occ = self._embree.run(orgs, dirs, dists=dist, query="OCCLUDED") < 0
            vals, start = [], 0
            for g in counts:
                vals.append(occ[start:start + rays * g].reshape(rays, g).sum(axis=0))
                start += rays * g
            return order, (np.concatenate(vals) / rays).astype(np.float32)

        t0 = time.perf_counter()
        with ThreadPoolExecutor(self.threads) as ex:
            for idx, vals in ex.map(run, jobs):
                out[idx] = vals
                if progress is not None:
                    progress(len(idx) * rays)
        self.stats.seconds += time.perf_counter() - t0
        self.stats.rays += p_count * rays
        return out

    def render(self, camera: Camera, radius: float, rays: int, seed: int = 0,
               progress=None) -> tuple[PrimaryHits, np.ndarray]:
        """Primary hits and the H×W AO image (1 where no geometry)."""
        hits = self.primary(camera)
        ao = np.ones(hits.depth.shape, np.float32)
        m = hits.mask
        ao[m] = self.ambient_occlusion(hits.position[m], hits.normal[m], radius, rays, seed,
                                       progress)
        return hits, ao

