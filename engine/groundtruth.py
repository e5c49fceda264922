"""One view's ground truth: the GL G-buffer plus ray-traced AO at the same pixel centres.

The depth/normal buffers come from the G-buffer pass (what a host renderer would hand the AO
pass); the AO comes from :mod:`deepao.engine.raytrace`, whose primary rays go through the same
pixel centres. A pixel the rasteriser covers but the primary ray misses (a silhouette sliver)
gets AO 1, as background does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import Camera
from .gbuffer import GBuffer, GBufferRenderer
from .raytrace import AOTracer
from .scene import Scene


@dataclass
class GroundTruth:
    gbuffer: GBuffer
    ao: np.ndarray          # H×W float32, 1 = open
    radius: float
    rays: int
    seed: int


class GroundTruthRenderer:
    """G-buffer renderer and AO tracer for one scene, reused across cameras."""

    def __init__(self, ctx, scene: Scene, face_normals: bool = False, threads: int | None = None):
        self.scene = scene
        self.gbuffer = GBufferRenderer(ctx, scene, face_normals)
        self.tracer = AOTracer(scene, threads)

    def render(self, camera: Camera, radius: float, rays: int, seed: int = 0,
               progress=None) -> GroundTruth:
        gb = self.gbuffer.render(camera)
        hits, ao = self.tracer.render(camera, radius, rays, seed, progress)
        ao = np.where(gb.depth > 0, ao, 1.0).astype(np.float32)
        return GroundTruth(gb, ao, float(radius), int(rays), int(seed))

    def release(self):
        self.gbuffer.release()


def default_radius(scene: Scene, fraction: float = 0.05) -> float:
    """An AO radius relative to scene scale: ``fraction`` of the bounding-box diagonal."""
    return float(fraction * scene.diagonal)
