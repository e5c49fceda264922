"""A typical moderngl-window deferred renderer, as a host has it before DeepAO: a G-buffer pass
(linear view depth, world-space normals, albedo), its own SSAO pass and a lighting pass.
``deepao.patch`` ports it to DeepAO in three changed lines (import, creation, render):

    cd samples/moderngl_window
    patch -o deferred_deepao.py deferred_ssao.py < deepao.patch
    python deferred_ssao.py                     # a window (or, with no display:
    python deferred_deepao.py --window headless --backend egl --frames 3 --screenshot out.png)
"""

from pathlib import Path

import glm
import moderngl
import moderngl_window as mglw
import numpy as np
from moderngl_window import geometry
from moderngl_window.scene.camera import OrbitCamera
from PIL import Image

from ssao_pass import SSAO


class DeferredRenderer(mglw.WindowConfig):
    title = "deferred renderer"
    gl_version = (3, 3)
    window_size = (320, 240)
    aspect_ratio = None             # the viewport is the whole window
    resource_dir = Path(__file__).parent / "resources"

    @classmethod
    def add_arguments(cls, parser):
        parser.add_argument("--frames", type=int, default=None, help="quit after N frames")
        parser.add_argument("--screenshot", default=None, help="PNG of the last frame")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        w, h = self.wnd.buffer_size
        self.camera = OrbitCamera(target=(0.0, 0.4, 0.0), radius=3.2, angles=(60.0, -62.0),
                                  aspect_ratio=w / h, near=0.1, far=50.0)
        self.meshes = [(geometry.cube(size=(4.0, 0.2, 4.0), center=(0.0, -0.1, 0.0)),
                        (0.8, 0.8, 0.8)),
                       (geometry.cube(size=(0.6, 0.6, 0.6), center=(-0.6, 0.3, 0.2)),
                        (0.9, 0.5, 0.4)),
                       (geometry.sphere(radius=0.45), (0.4, 0.6, 0.9)),
                       (geometry.cube(size=(0.2, 1.6, 2.0), center=(1.0, 0.8, -0.4)),
                        (0.7, 0.8, 0.6))]
        self.sphere_model = glm.translate(glm.vec3(0.2, 0.45, -0.5))
        size = self.wnd.buffer_size
        self.g_view_z = self.ctx.texture(size, 1, dtype="f4")
        self.g_normal = self.ctx.texture(size, 4, dtype="f2")
        self.g_albedo = self.ctx.texture(size, 4)
        self.g_depth = self.ctx.depth_texture(size)
        self.gbuffer = self.ctx.framebuffer([self.g_view_z, self.g_normal, self.g_albedo],
                                            self.g_depth)
        self.geometry_prog = self.load_program("geometry.glsl")
        self.shading_prog = self.load_program(vertex_shader="fullscreen.vert",
                                              fragment_shader="shading.frag")
        self.quad = geometry.quad_fs()
        self.ao = SSAO(self.ctx, self.load_program, radius=0.5)
        self.frames = 0

    def on_render(self, time: float, frame_time: float):
        proj, view = self.camera.projection.matrix, self.camera.matrix
        self.gbuffer.clear()
        self.gbuffer.use()
        self.ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        self.geometry_prog["m_proj"].write(proj)
        self.geometry_prog["m_view"].write(view)
        for k, (mesh, albedo) in enumerate(self.meshes):
            model = self.sphere_model if k == 2 else glm.mat4(1.0)
            self.geometry_prog["m_model"].write(model)
            self.geometry_prog["albedo"].value = albedo
            mesh.render(self.geometry_prog)
        self.ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)

        ao_tex = self.ao.render(self.g_view_z, self.g_normal, proj, view)

        self.wnd.use()
        self.g_normal.use(0)
        self.g_albedo.use(1)
        ao_tex.use(2)
        self.shading_prog["g_normal"].value = 0
        self.shading_prog["g_albedo"].value = 1
        self.shading_prog["ao"].value = 2
        self.shading_prog["light_dir"].value = tuple(glm.normalize(glm.vec3(-0.4, -1.0, -0.3)))
        self.quad.render(self.shading_prog)
        self.frames += 1
        if self.argv.frames is not None and self.frames >= self.argv.frames:
            if self.argv.screenshot:
                fbo = self.wnd.fbo
                img = np.frombuffer(fbo.read(components=3), np.uint8)
                img = img.reshape(fbo.height, fbo.width, 3)[::-1]
                Image.fromarray(img).save(self.argv.screenshot)
            self.wnd.close()


if __name__ == "__main__":
    mglw.run_window_config(DeferredRenderer)
