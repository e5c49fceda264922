"""Effects on demand: a scene file (JSON, or YAML when PyYAML is installed) declares the
effects it needs, and the pipeline builds and runs only the passes those effects need.

    {"scene": "builtin:room" | "path/to/model.obj",
     "camera": {...camera JSON...} | "camera.json",          (default: the demo camera)
     "effects": {"ao": {"method": "gtao", "radius": 0.5, "preset": "high"},   (or null)
                 "blur": {"sharpness": 0.05},                 (depth-aware, on the AO)
                 "composite": {"multibounce": true},
                 "debug": ["ao", "depth", "normal"]}}

Passes: the G-buffer (always), the AO method's own passes (none when no AO is requested; no
normal reconstruction since the G-buffer has normals), one blur pass, one composite pass.
Debug views read existing textures and cost no pass. ``passes_last_frame`` counts what ran.
"""

from __future__ import annotations

import json
from pathlib import Path

import moderngl

from . import shader_source
from .ao_pass import AmbientOcclusion
from .camera import Camera
from .composite import Composite
from .context import make_current, release_framebuffers
from .errors import InputError
from .gbuffer import GBufferRenderer

KNOWN_EFFECTS = ("ao", "blur", "composite", "debug")
DEBUG_VIEWS = ("ao", "depth", "normal")


def load_scene_file(path) -> dict:
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: scene file does not exist")
    text = p.read_text()
    try:
        if p.suffix.lower() in (".yaml", ".yml"):
            try:
                import yaml
            except ImportError:
                raise InputError(f"{p}: YAML scene files need PyYAML; use JSON") from None
            d = yaml.safe_load(text)
        else:
            d = json.loads(text)
    except (json.JSONDecodeError, ValueError) as exc:
        raise InputError(f"{p}: not a valid scene file ({exc})") from None
    return validate(d, str(p), p.parent)


def validate(d, where: str, base: Path = Path(".")) -> dict:
    if not isinstance(d, dict):
        raise InputError(f"{where}: a scene file is a mapping with 'scene' and 'effects'")
    unknown = set(d) - {"scene", "camera", "effects"}
    if unknown:
        raise InputError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
    effects = d.get("effects") or {}
    if not isinstance(effects, dict):
        raise InputError(f"{where}: 'effects' must be a mapping")
    bad = set(effects) - set(KNOWN_EFFECTS)
    if bad:
        raise InputError(f"{where}: unknown effect(s) {', '.join(sorted(bad))}; expected "
                         f"{', '.join(KNOWN_EFFECTS)}")
    for v in effects.get("debug") or []:
        if v not in DEBUG_VIEWS:
            raise InputError(f"{where}: unknown debug view {v!r}; expected {DEBUG_VIEWS}")
    if effects.get("blur") is not None and "blur" in effects and not effects.get("ao"):
        raise InputError(f"{where}: 'blur' filters the AO, but no 'ao' effect is requested")
    cam = d.get("camera")
    if isinstance(cam, str):
        d["camera"] = Camera.load(base / cam).to_dict()
    src = d.get("scene", "builtin:room")
    if src != "builtin:room" and not Path(src).is_absolute():
        d["scene"] = str(base / src)        # a model path is relative to the scene file
    return d


class Pipeline:
    """Runs a validated scene file's effects in a moderngl context."""

    def __init__(self, ctx, spec: dict, size: int | None = None):
        from .procedural import default_scene
        from .scene import load_scene
        from .camera import check_pixels, demo_camera

        if size is not None:
            size = check_pixels(size, "size (--size)")
        self.ctx = ctx
        self.spec = spec
        src = spec.get("scene", "builtin:room")
        self.scene = default_scene() if src == "builtin:room" else load_scene(src)
        if spec.get("camera"):
            self.camera = Camera.from_dict(spec["camera"])
            if size is not None:
                self.camera = self.camera.resized(size, size)
        else:
            self.camera = demo_camera(self.scene, 256 if size is None else size)
        fx = spec.get("effects") or {}
        self.gbuffer = GBufferRenderer(ctx, self.scene)
        self.ao = None
        if fx.get("ao"):
            a = dict(fx["ao"])
            method = a.pop("method", "deepao")
            radius = a.pop("radius", 0.05 * self.scene.diagonal)
            self.ao = AmbientOcclusion(ctx, method, radius=radius, **a)
        self.blur = dict(fx["blur"] or {}) if fx.get("blur") is not None and \
            fx.get("blur") is not False else None
        if self.blur is not None:
            make_current(ctx)
            self._blur_prog = shader_source.program(ctx, "ao_denoise.glsl")
            self._blur_vao = ctx.vertex_array(self._blur_prog, [])
            self._blur_tex = self._blur_fbo = None
        self.composite = Composite(ctx, **(fx.get("composite") or {})) \
            if fx.get("composite") is not None and fx.get("composite") is not False else None
        self.debug = list(fx.get("debug") or [])
        self.passes_last_frame = 0
        self.ran = []

    def frame(self) -> dict:
        """Render one frame; returns the textures of the effects that were asked for.
        ``ran`` lists (pass, count) of what ran, ``passes_last_frame`` their sum."""
        ran = [("gbuffer", 1)]
        depth, normal = self.gbuffer.draw(self.camera)
        out = {"depth": depth, "normal": normal}
        ao = None
        if self.ao is not None:
            ao = self.ao.render(depth, normal, self.camera)
            ran.append((f"ao {self.ao.settings.method}", self.ao.passes_last_frame))
            if self.blur is not None:
                ao = self._blur(ao, depth)
                ran.append(("blur", 1))
            out["ao"] = ao
        if self.composite is not None:
            out["shaded"] = self.composite.render(ao, depth, normal)
            ran.append(("composite", 1))
        self.ran = ran
        self.passes_last_frame = sum(n for _, n in ran)
        return out

    def _blur(self, ao, depth):
        ctx = self.ctx
        if self._blur_tex is None or self._blur_tex.size != ao.size:
            if self._blur_fbo is not None:
                release_framebuffers(ctx, self._blur_fbo, self._blur_tex)
            self._blur_tex = ctx.texture(ao.size, 1, dtype="f4")
            self._blur_fbo = ctx.framebuffer([self._blur_tex])
        ao.use(0)
        depth.use(1)
        p = self._blur_prog
        for k, v in {"u_ao": 0, "u_depth": 1, "u_size": ao.size,
                     "u_sharpness": float(self.blur.get("sharpness", 0.05))}.items():
            if k in p:
                p[k].value = v
        self._blur_fbo.use()
        self._blur_fbo.viewport = (0, 0) + ao.size
        self._blur_vao.render(moderngl.TRIANGLES, vertices=3)
        return self._blur_tex

    def release(self) -> None:
        make_current(self.ctx)
        for part in (self.ao, self.composite, self.gbuffer):
            if part is not None:
                part.release()
        if self.blur is not None:
            if self._blur_fbo is not None:
                release_framebuffers(self.ctx, self._blur_fbo, self._blur_tex)
            self._blur_vao.release()
            self._blur_prog.release()
