"""G-buffer pass: single-sample float32 linear depth and view-space normals, at any resolution.

Output conventions are those of :mod:`deepao.engine.exr`: depth = positive distance along −Z
(0 = background), normal = camera-facing view-space unit vector ((0,0,0) = background),
row 0 at the top.

Normals are the mesh's authored normals where it has them, face normals otherwise, or always
face normals with ``face_normals=True``.
"""

from __future__ import annotations

from dataclasses import dataclass

import moderngl
import numpy as np

from . import shader_source
from .camera import Camera
from .context import release_framebuffers
from .context import make_current
from .scene import Scene


@dataclass
class GBuffer:
    depth: np.ndarray   # H×W float32
    normal: np.ndarray  # H×W×3 float32

    @property
    def mask(self) -> np.ndarray:
        return self.depth > 0


def corner_attributes(scene: Scene, face_normals: bool = False):
    """Per-corner positions (scene-local, float64) and normals (float32), plus the local origin."""
    centre = scene.bounds().mean(axis=0)
    pos, nrm = [], []
    for m in scene.meshes:
        tri = m.vertices[m.faces] - centre        # F×3×3
        fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        ln = np.linalg.norm(fn, axis=1, keepdims=True)
        fn = np.divide(fn, ln, out=np.zeros_like(fn), where=ln > 0)
        if m.normals is not None and not face_normals:
            n = m.normals[m.faces].astype(np.float64)
        else:
            n = np.repeat(fn[:, None, :], 3, axis=1)
        pos.append(tri.reshape(-1, 3))
        nrm.append(n.reshape(-1, 3))
    return np.concatenate(pos), np.concatenate(nrm).astype(np.float32), centre


class GBufferRenderer:
    """Renders a Scene's G-buffer in a moderngl context; geometry is uploaded once.

    Args:
        ctx: a moderngl context (see :func:`deepao.engine.context.create_context`).
        scene: the scene to draw.
        face_normals: force face normals even where the asset has authored ones.
    """

    def __init__(self, ctx: moderngl.Context, scene: Scene, face_normals: bool = False):
        self.ctx = ctx
        self.scene = scene
        pos, nrm, self.centre = corner_attributes(scene, face_normals)
        make_current(ctx)
        self.prog = shader_source.program(ctx, "gbuffer.glsl")
        self._vbo = ctx.buffer(np.ascontiguousarray(pos, np.float32))
        self._nbo = ctx.buffer(np.ascontiguousarray(nrm, np.float32))
        self._vao = ctx.vertex_array(self.prog, [(self._vbo, "3f", "in_position"),
                                                 (self._nbo, "3f", "in_normal")])
        self._fbo = None
        self._size = None

    def _targets(self, w, h):
        if self._size == (w, h):
            return
        self._release_targets()
        ctx = self.ctx
        self._depth_tex = ctx.texture((w, h), 1, dtype="f4")
        self._normal_tex = ctx.texture((w, h), 4, dtype="f4")
        self._zbuf = ctx.depth_renderbuffer((w, h))
        self._fbo = ctx.framebuffer([self._depth_tex, self._normal_tex], self._zbuf)
        self._size = (w, h)

    def draw(self, camera: Camera):
        """Draw into this renderer's own textures (GL layout, row 0 at the bottom) without
        reading back; returns (depth R32F texture, normal RGBA32F texture) — what a host
        renderer hands to :class:`deepao.engine.ao_pass.AmbientOcclusion`."""
        ctx = self.ctx
        w, h = camera.width, camera.height
        make_current(ctx)
        self._targets(w, h)
        view = camera.view_matrix()
        model = np.eye(4)
        model[:3, 3] = self.centre
        self.prog["u_model_view"].write((view @ model).T.astype(np.float32).tobytes())
        self.prog["u_projection"].write(camera.projection_matrix().T.astype(np.float32)
                                        .tobytes())
        self._fbo.use()
        self._fbo.viewport = (0, 0, w, h)
        self._fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE)
        self._vao.render(moderngl.TRIANGLES)
        return self._depth_tex, self._normal_tex

    def render(self, camera: Camera) -> GBuffer:
        """Draw the scene from ``camera`` and read the buffers back (row 0 at the top)."""
        w, h = camera.width, camera.height
        depth_tex, normal_tex = self.draw(camera)
        depth = np.frombuffer(depth_tex.read(), np.float32).reshape(h, w)
        normal = np.frombuffer(normal_tex.read(), np.float32).reshape(h, w, 4)
        return GBuffer(np.ascontiguousarray(depth[::-1]),
                       np.ascontiguousarray(normal[::-1, :, :3]))

    def _release_targets(self):
        if self._fbo is not None:
            release_framebuffers(self.ctx, self._fbo, self._depth_tex, self._normal_tex,
                                 self._zbuf)
            self._fbo = None
            self._size = None

    def release(self):
        make_current(self.ctx)
        self._release_targets()
        for o in (self._vao, self._vbo, self._nbo):
            o.release()


def render_gbuffer(ctx, scene: Scene, camera: Camera, face_normals: bool = False) -> GBuffer:
    """One-shot convenience: upload, draw, read back, release."""
    r = GBufferRenderer(ctx, scene, face_normals)
    try:
        return r.render(camera)
    finally:
        r.release()
