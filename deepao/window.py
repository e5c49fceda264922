"""Interactive window (GLFW) for the demos: fly through a scene and switch AO methods.

Keys: 1–6 select the methods in ``METHODS`` order (deepao, gtao, hbao, ssao, crytek,
vbao), 0 = no AO, Shift+A = AO only / shaded, W/S or ↑/↓ move, ←/→ turn, Esc quits.
Needs a display (use ``xvfb-run -a`` headless); ``frames`` and ``screenshot`` make it
scriptable for tests.
"""

from __future__ import annotations

import math

import moderngl
import numpy as np

from deepao.engine.ao_pass import METHODS, AmbientOcclusion
from deepao.engine.camera import Camera
from deepao.engine.composite import Composite
from deepao.engine.errors import DeepAOError
from deepao.engine.gbuffer import GBufferRenderer
from deepao.engine import images, shader_source


def run_window(scene, camera: Camera, radius: float, frames: int | None = None,
               screenshot=None, method: str = "gtao") -> dict:
    try:
        import glfw
    except ImportError as exc:
        raise DeepAOError("the window mode needs the glfw package (pip install glfw)") from exc
    if not glfw.init():
        raise DeepAOError("GLFW could not initialise: no display (run under `xvfb-run -a`)")
    glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
    glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
    glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
    glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
    win = glfw.create_window(camera.width, camera.height, "DeepAO-GL", None, None)
    if not win:
        glfw.terminate()
        raise DeepAOError("GLFW could not open a GL 3.3 core window")
    glfw.make_context_current(win)
    ctx = moderngl.create_context(require=330)
    renderer = ctx.info["GL_RENDERER"]
    gbuf = GBufferRenderer(ctx, scene)
    shade = Composite(ctx)
    passes = {}
    state = {"method": method, "ao_only": False, "frames": 0}
    eye = np.array(camera.eye, float)
    fwd = np.subtract(camera.target, camera.eye)
    yaw = math.atan2(fwd[2], fwd[0])
    pitch = math.asin(fwd[1] / np.linalg.norm(fwd))
    step = 0.02 * scene.diagonal
    keys = {getattr(glfw, f"KEY_{k + 1}"): m for k, m in enumerate(METHODS)}
    keys[glfw.KEY_0] = None

    def on_key(w, key, sc, action, mods):
        nonlocal eye, yaw
        if action not in (glfw.PRESS, glfw.REPEAT):
            return
        if key in keys:
            state["method"] = keys[key]
        elif key == glfw.KEY_ESCAPE:
            glfw.set_window_should_close(w, True)
        elif key == glfw.KEY_A and mods & glfw.MOD_SHIFT:
            state["ao_only"] = not state["ao_only"]
        d = np.array([math.cos(yaw) * math.cos(pitch), math.sin(pitch),
                      math.sin(yaw) * math.cos(pitch)])
        if key in (glfw.KEY_W, glfw.KEY_UP):
            eye = eye + d * step
        elif key in (glfw.KEY_S, glfw.KEY_DOWN):
            eye = eye - d * step
        elif key in (glfw.KEY_LEFT,):
            yaw -= 0.05
        elif key in (glfw.KEY_RIGHT,):
            yaw += 0.05

    glfw.set_key_callback(win, on_key)
    blit = shader_source.program(ctx, "blit.glsl")
    vao = ctx.vertex_array(blit, [])
    try:
        while not glfw.window_should_close(win):
            d = np.array([math.cos(yaw) * math.cos(pitch), math.sin(pitch),
                          math.sin(yaw) * math.cos(pitch)])
            cam = Camera(eye=tuple(eye), target=tuple(eye + d), fov_y=camera.fov_y,
                         width=camera.width, height=camera.height, near=camera.near,
                         far=camera.far)
            depth, normal = gbuf.draw(cam)
            m = state["method"]
            if m is not None and m not in passes:
                passes[m] = AmbientOcclusion(ctx, m, radius=radius)
            ao = passes[m].render(depth, normal, cam) if m else None
            shaded = shade.render(ao, depth, normal)
            ctx.screen.use()
            ctx.viewport = (0, 0, camera.width, camera.height)
            (ao if state["ao_only"] and ao is not None else shaded).use(0)
            blit["u_tex"].value = 0
            blit["u_grey"].value = int(state["ao_only"] and ao is not None)
            vao.render(moderngl.TRIANGLES, vertices=3)
            state["frames"] += 1
            if frames is not None and state["frames"] >= frames:
                if screenshot:
                    raw = ctx.screen.read(components=3)
                    img = np.frombuffer(raw, np.uint8).reshape(camera.height, camera.width, 3)
                    images.write_png(screenshot, img[::-1].copy())
                break
            glfw.swap_buffers(win)
            glfw.poll_events()
    finally:
        for p in passes.values():
            p.release()
        glfw.destroy_window(win)
        glfw.terminate()
    return {"frames": state["frames"], "method": state["method"], "renderer": renderer}
