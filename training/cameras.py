"""Camera paths for the dataset: several cameras per scene, each moving along a path.

Path styles: ``walk`` (an eye moving along a segment inside the scene, looking along a
slowly turning direction — rooms, halls, stairs), ``orbit`` (an arc around a point of
interest, looking at it — clutter, terrain), and for the real-scene kinds ``eye`` (a walk at
eye height above the floor found below the eye: ``interior`` scenes need a ceiling above it
too) and ``object`` (an arc around a normalised object on its ground plane, at a distance
drawn from close-up to the whole object in view, the eye above the ground). A path is rejected, and another drawn,
when any of its frames has the eye inside geometry (most probe rays hit back faces), too close
to a surface, or sees too little geometry ("looking at nothing").

Deterministic: everything is drawn from the generator passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from deepao.engine.camera import Camera
from deepao.engine.raytrace import AOTracer

INTERIOR_KINDS = ("room", "corridor", "atrium", "stairs", "asset")
OBJECT_MIN_COVERAGE = 0.35   # an orbited object may show sky behind it
PROBE = 16               # probe image size for the checks
MIN_COVERAGE = 0.85      # fraction of probe pixels that must see geometry
MAX_BACKFACE = 0.1       # fraction of sphere probe rays allowed to hit back faces
MIN_STRUCTURE = 0.2      # fraction of probe pixels whose normal differs from the dominant one
MAX_TRIES = 400
RELAXED_STRUCTURE = 0.05  # the relaxed search's structure fraction (after MAX_TRIES strict)


class NoCameraPath(RuntimeError):
    """No path passed the checks, strict or relaxed."""


@dataclass
class PathSpec:
    style: str
    eyes: np.ndarray      # K×3
    targets: np.ndarray   # K×3


def _sphere_dirs(n=26):
    d = [(x, y, z) for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1) if (x, y, z) != (0, 0, 0)]
    d = np.asarray(d, float)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


_SPHERE = _sphere_dirs()


def eye_ok(tracer: AOTracer, eye, min_clearance: float) -> bool:
    """Eye not inside a closed object and at least ``min_clearance`` from every surface."""
    o = np.broadcast_to(np.asarray(eye, float), _SPHERE.shape)
    t, prim = tracer.cast(o, _SPHERE)
    hit = prim >= 0
    if np.any(t[hit] < min_clearance):
        return False
    back = np.sum(tracer.face_normals[prim[hit]] * _SPHERE[hit], axis=1) > 0
    return back.sum() <= MAX_BACKFACE * len(_SPHERE)


def view_ok(tracer: AOTracer, cam: Camera, min_coverage: float = MIN_COVERAGE,
            min_structure: float = MIN_STRUCTURE) -> bool:
    probe = cam.resized(PROBE, PROBE)
    eye, d = probe.world_rays()
    t, prim = tracer.cast(np.broadcast_to(eye, (PROBE * PROBE, 3)), d.reshape(-1, 3),
                          far=probe.far)
    hit = (prim >= 0) & (t < probe.far)
    if hit.mean() < min_coverage:
        return False
    # Reject views of one bare plane (a wall or floor filling the frame): too little to learn.
    n = tracer.face_normals[prim[hit]]
    n = n * np.sign(np.sum(n * -d.reshape(-1, 3)[hit], axis=1, keepdims=True) + 1e-30)
    dominant = np.median(n, axis=0)
    dominant /= max(np.linalg.norm(dominant), 1e-12)
    differs = np.sum(n * dominant, axis=1) < math.cos(math.radians(30))
    tt = t[hit]
    return differs.mean() >= min_structure and tt.max() / max(tt.min(), 1e-30) > 1.3


def _unit(v):
    return v / np.linalg.norm(v)


def _walk(a, b, yaw0, yaw1, pitch, frames):
    """Eyes from ``a`` to ``b`` and unit look directions turning from yaw0 to yaw1 at
    ``pitch`` (radians), one per frame."""
    u = np.linspace(0, 1, frames)[:, None]
    eyes = a + (b - a) * u
    yaw = yaw0 + (yaw1 - yaw0) * u[:, 0]
    look = np.stack([np.cos(yaw) * math.cos(pitch), np.full_like(yaw, math.sin(pitch)),
                     np.sin(yaw) * math.cos(pitch)], -1)
    return eyes, look


def _draw_path(rng, lo, hi, style, frames, scene_diag):
    ext = hi - lo
    centre = (lo + hi) / 2
    if style == "walk":
        a = lo + ext * rng.uniform([0.1, 0.15, 0.1], [0.9, 0.75, 0.9])
        step = _unit(rng.normal(size=3) * [1, 0.2, 1]) * rng.uniform(0.05, 0.25) * np.linalg.norm(
            ext * [1, 0, 1])
        b = np.clip(a + step, lo + 0.05 * ext, hi - 0.05 * ext)
        # look roughly towards the middle of the scene, with a wide jitter
        to_c = centre - a
        yaw0 = math.atan2(to_c[2], to_c[0]) + rng.normal(0, 0.9)
        yaw1 = yaw0 + rng.uniform(-0.8, 0.8)
        pitch = rng.uniform(-0.6, 0.15)
        eyes, look = _walk(a, b, yaw0, yaw1, pitch, frames)
        targets = eyes + look * 0.1 * scene_diag
    else:
        poi = lo + ext * rng.uniform([0.3, 0.0, 0.3], [0.7, 0.4, 0.7])
        r = rng.uniform(0.15, 0.6) * np.linalg.norm(ext * [1, 0, 1]) / 2
        h = rng.uniform(0.1, 0.6) * max(ext[1], 0.3 * r)
        th0 = rng.uniform(0, 2 * math.pi)
        th = th0 + np.linspace(0, rng.uniform(0.3, 1.2), frames)
        eyes = np.stack([poi[0] + r * np.cos(th), np.full_like(th, poi[1] + h),
                         poi[2] + r * np.sin(th)], -1)
        targets = np.broadcast_to(poi, eyes.shape).copy()
    return PathSpec(style, eyes, targets)


def _vertical(tracer, x, y, z):
    """Distances to the surfaces straight below and above (x, y, z) (inf: none)."""
    t, _ = tracer.cast(np.array([[x, y, z], [x, y, z]], float),
                       np.array([[0, -1, 0], [0, 1, 0]], float))
    return float(t[0]), float(t[1])


def _draw_eye_path(tracer, rng, lo, hi, frames, eye_height, interior):
    """A short walk at eye height: the floor below a random point, the eye above it."""
    ext = hi - lo
    x, z = lo[[0, 2]] + ext[[0, 2]] * rng.uniform(0.05, 0.95, 2)
    y = lo[1] + ext[1] * rng.uniform(0.05, 0.95) if interior else hi[1] + 0.01 * ext[1]
    down, up = _vertical(tracer, x, y, z)
    if not np.isfinite(down) or (interior and not np.isfinite(up)):
        return None
    floor = y - down
    gap = down + up if np.isfinite(up) else np.inf
    h = (eye_height if eye_height is not None else 0.1 * float(np.linalg.norm(ext))) \
        * rng.uniform(0.85, 1.15)
    h = min(h, 0.7 * gap)
    a = np.array([x, floor + h, z])
    yaw0 = rng.uniform(0, 2 * math.pi)
    walk = rng.uniform(0.3, 1.5) * (eye_height or h)
    b = a + walk * np.array([math.cos(yaw0 + rng.normal(0, 0.5)), 0.0,
                             math.sin(yaw0 + rng.normal(0, 0.5))])
    yaw1 = yaw0 + rng.uniform(-0.7, 0.7)
    pitch = rng.uniform(-0.55, 0.12)
    eyes, look = _walk(a, b, yaw0, yaw1, pitch, frames)
    return PathSpec("eye", eyes, eyes + look * h)


def _draw_object_path(rng, lo, hi, frames, fov_y):
    """An arc around a normalised object (bounds of everything above the ground plane)."""
    ext = hi - lo
    size = float(ext.max())
    poi = (lo + hi) / 2 + ext * rng.uniform(-0.25, 0.25, 3)
    poi[1] = max(poi[1], 0.02 * size)
    # distance: from a close-up (k = 0.35) to the whole object with room around it (k = 1.6)
    k = math.exp(rng.uniform(math.log(0.35), math.log(1.6)))
    dist = k * size / math.tan(math.radians(fov_y) / 2)
    elev = rng.uniform(math.radians(3), math.radians(50))
    th0 = rng.uniform(0, 2 * math.pi)
    th = th0 + np.linspace(0, rng.uniform(0.2, 0.9), frames)
    eyes = np.stack([poi[0] + dist * math.cos(elev) * np.cos(th),
                     np.full_like(th, poi[1] + dist * math.sin(elev)),
                     poi[2] + dist * math.cos(elev) * np.sin(th)], -1)
    eyes[:, 1] = np.maximum(eyes[:, 1], 0.03 * size)
    return PathSpec("object", eyes, np.broadcast_to(poi, eyes.shape).copy())


def camera_path(tracer: AOTracer, rng: np.random.Generator, kind: str, frames: int,
                resolution: int, fov_y: float, near: float, far: float,
                roll: float = 0.0, eye_height: float | None = None) -> list[Camera]:
    """``frames`` valid cameras along one path: the first of MAX_TRIES strict draws that passes
    the checks, else of MAX_TRIES relaxed ones; :class:`NoCameraPath` when none does.

    ``eye_height`` (world units) is the eye's height above the floor for the ``interior`` and
    ``exterior`` kinds (None: a tenth of the scene diagonal, at most 0.7 of the room height).
    """
    lo, hi = tracer.scene.bounds()
    diag = float(np.linalg.norm(hi - lo))
    if kind == "object":      # the object's bounds, not the ground plane's
        tri = tracer.scene.triangles()
        above = tri[(tri[..., 1] > 1e-6).any(axis=1)].reshape(-1, 3)
        olo, ohi = above.min(0), above.max(0)
    min_cov = OBJECT_MIN_COVERAGE if kind == "object" else MIN_COVERAGE
    strict = (min_cov, MIN_STRUCTURE, False)
    # after MAX_TRIES strict draws, MAX_TRIES relaxed ones (a scene where few views pass, e.g.
    # an open diorama or a thin aircraft on a large ground plane); a path found by the strict
    # search is the same as before the relaxed one existed
    relaxed = (0.6 * min_cov, RELAXED_STRUCTURE, True)
    for cov, structure, loose in (strict, relaxed):
        for _ in range(MAX_TRIES):
            cams = _try_path(tracer, rng, kind, frames, resolution, fov_y, near, far, eye_height,
                             lo, hi, diag, olo if kind == "object" else None,
                             ohi if kind == "object" else None, cov, structure, loose)
            if cams is not None:
                return cams
    raise NoCameraPath(f"scene {tracer.scene.name}: no valid camera path in {2 * MAX_TRIES} "
                       "tries")


def _try_path(tracer, rng, kind, frames, resolution, fov_y, near, far, eye_height, lo, hi,
              diag, olo, ohi, min_cov, min_structure, loose):
    """One drawn path's cameras, or None when a frame fails the checks."""
    if kind == "object":
        path = _draw_object_path(rng, olo, ohi, frames, fov_y)
    elif kind == "interior" or (kind == "exterior" and rng.random() < 0.6):
        path = _draw_eye_path(tracer, rng, lo, hi, frames, eye_height, kind == "interior"
                              and not loose)
        if path is None:
            return None
    else:
        style = "walk" if kind in INTERIOR_KINDS and rng.random() < 0.8 else (
            "orbit" if kind not in INTERIOR_KINDS or rng.random() < 0.5 else "walk")
        path = _draw_path(rng, lo, hi, style, frames, diag)
    cams = []
    for e, t in zip(path.eyes, path.targets):
        if np.linalg.norm(t - e) < 1e-9 * diag:
            return None
        cam = Camera(eye=tuple(e), target=tuple(t), up=(0, 1, 0), fov_y=fov_y,
                     width=resolution, height=resolution, near=near, far=far)
        if not (eye_ok(tracer, e, 2 * near) and view_ok(tracer, cam, min_cov, min_structure)):
            return None
        cams.append(cam)
    return cams
