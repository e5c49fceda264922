"""The host's own SSAO pass (what DeepAO replaces in ``deferred_deepao.py``): a 32-sample
hemisphere kernel in view space over the G-buffer's linear depth and world normals."""

import moderngl
import numpy as np
from moderngl_window import geometry


class SSAO:
    def __init__(self, ctx, load_program, radius: float):
        self.ctx, self.radius = ctx, radius
        self.prog = load_program(vertex_shader="fullscreen.vert", fragment_shader="ssao.frag")
        rng = np.random.default_rng(7)
        k = rng.normal(size=(32, 3))
        k[:, 2] = np.abs(k[:, 2])
        k /= np.linalg.norm(k, axis=1, keepdims=True)
        k *= (0.1 + 0.9 * (np.arange(32) / 32.0) ** 2)[:, None]
        self.prog["kernel"].write(k.astype("f4").tobytes())
        self.quad = geometry.quad_fs()
        self.target = None

    def render(self, view_z, normal, proj, view):
        if self.target is None or self.target.size != view_z.size:
            self.out = self.ctx.texture(view_z.size, 1, dtype="f4")
            self.target = self.ctx.framebuffer([self.out])
        self.target.use()
        view_z.use(0)
        normal.use(1)
        self.prog["g_view_z"].value = 0
        self.prog["g_normal"].value = 1
        self.prog["m_proj"].write(proj)
        self.prog["m_view"].write(view)
        self.prog["radius"].value = self.radius
        self.ctx.disable(moderngl.DEPTH_TEST)
        self.quad.render(self.prog)
        return self.out
