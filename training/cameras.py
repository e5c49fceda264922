"""Camera paths for the dataset: several cameras per scene, each moving along a path.

Two path styles: ``walk`` (an eye moving along a segment inside the scene, looking along a
slowly turning direction — rooms, halls, stairs) and ``orbit`` (an arc around a point of
interest, looking at it — objects, clutter, terrain). A path is rejected, and another drawn,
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
PROBE = 16               # probe image size for the checks
MIN_COVERAGE = 0.85      # fraction of probe pixels that must see geometry
MAX_BACKFACE = 0.1       # fraction of sphere probe rays allowed to hit back faces
MIN_STRUCTURE = 0.2      # fraction of probe pixels whose normal differs from the dominant one
MAX_TRIES = 400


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


def view_ok(tracer: AOTracer, cam: Camera) -> bool:
    probe = cam.resized(PROBE, PROBE)
    eye, d = probe.world_rays()
    t, prim = tracer.cast(np.broadcast_to(eye, (PROBE * PROBE, 3)), d.reshape(-1, 3),
                          far=probe.far)
    hit = (prim >= 0) & (t < probe.far)
    if hit.mean() < MIN_COVERAGE:
        return False
    # Reject views of one bare plane (a wall or floor filling the frame): too little to learn.
    n = tracer.face_normals[prim[hit]]
    n = n * np.sign(np.sum(n * -d.reshape(-1, 3)[hit], axis=1, keepdims=True) + 1e-30)
    dominant = np.median(n, axis=0)
    dominant /= max(np.linalg.norm(dominant), 1e-12)
    differs = np.sum(n * dominant, axis=1) < math.cos(math.radians(30))
    tt = t[hit]
    return differs.mean() >= MIN_STRUCTURE and tt.max() / max(tt.min(), 1e-30) > 1.3


def _unit(v):
    return v / np.linalg.norm(v)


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
        u = np.linspace(0, 1, frames)[:, None]
        eyes = a + (b - a) * u
        yaw = yaw0 + (yaw1 - yaw0) * u[:, 0]
        look = np.stack([np.cos(yaw) * math.cos(pitch), np.full_like(yaw, math.sin(pitch)),
                         np.sin(yaw) * math.cos(pitch)], -1)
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


def camera_path(tracer: AOTracer, rng: np.random.Generator, kind: str, frames: int,
                resolution: int, fov_y: float, near: float, far: float,
                roll: float = 0.0) -> list[Camera]:
    """``frames`` valid cameras along one path, or RuntimeError after MAX_TRIES draws."""
    lo, hi = tracer.scene.bounds()
    diag = float(np.linalg.norm(hi - lo))
    for _ in range(MAX_TRIES):
        style = "walk" if kind in INTERIOR_KINDS and rng.random() < 0.8 else (
            "orbit" if kind not in INTERIOR_KINDS or rng.random() < 0.5 else "walk")
        path = _draw_path(rng, lo, hi, style, frames, diag)
        cams = []
        for e, t in zip(path.eyes, path.targets):
            if np.linalg.norm(t - e) < 1e-9 * diag:
                break
            cam = Camera(eye=tuple(e), target=tuple(t), up=(0, 1, 0), fov_y=fov_y,
                         width=resolution, height=resolution, near=near, far=far)
            if not (eye_ok(tracer, e, 2 * near) and view_ok(tracer, cam)):
                break
            cams.append(cam)
        if len(cams) == frames:
            return cams
    raise RuntimeError(f"scene {tracer.scene.name}: no valid camera path in {MAX_TRIES} tries")
