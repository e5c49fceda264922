"""Composite pass: AO applied to ambient light (multi-bounce optional) plus a directional
light, so AO can be judged in context. Reads the host's depth/normal and an AO texture."""

from __future__ import annotations

import moderngl
import numpy as np

from . import shader_source
from .context import make_current, release_framebuffers


class Composite:
    def __init__(self, ctx, ambient=0.6, direct=0.5, albedo=0.8, multibounce=False,
                 light_dir=(0.4, 0.8, 0.45)):
        self.ctx = ctx
        self.values = {"u_ambient": ambient, "u_direct": direct, "u_albedo": albedo,
                       "u_multibounce": int(multibounce), "u_light_dir": tuple(light_dir)}
        make_current(ctx)
        self.prog = shader_source.program(ctx, "composite.glsl")
        self.vao = ctx.vertex_array(self.prog, [])
        self._tex = self._fbo = None

    def render(self, ao_tex, depth_tex, normal_tex):
        """RGBA8 texture of the shaded image (GL layout); ``ao_tex=None`` shades without AO."""
        ctx = self.ctx
        make_current(ctx)
        size = depth_tex.size
        if self._tex is None or self._tex.size != size:
            if self._fbo is not None:
                release_framebuffers(ctx, self._fbo, self._tex)
            self._tex = ctx.texture(size, 4)
            self._fbo = ctx.framebuffer([self._tex])
        (ao_tex or depth_tex).use(0)
        depth_tex.use(1)
        normal_tex.use(2)
        for k, v in dict(self.values, u_ao=0, u_depth=1, u_normal=2,
                         u_has_ao=int(ao_tex is not None)).items():
            if k in self.prog:
                self.prog[k].value = v
        self._fbo.use()
        self._fbo.viewport = (0, 0) + size
        ctx.disable(moderngl.DEPTH_TEST)
        self.vao.render(moderngl.TRIANGLES, vertices=3)
        return self._tex

    def read(self) -> np.ndarray:
        """The last image as H×W×3 uint8, row 0 at the top."""
        w, h = self._tex.size
        return np.frombuffer(self._tex.read(), np.uint8).reshape(h, w, 4)[::-1, :, :3].copy()

    def release(self):
        make_current(self.ctx)
        if self._fbo is not None:
            release_framebuffers(self.ctx, self._fbo, self._tex)
        self.vao.release()
