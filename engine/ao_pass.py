"""The drop-in AO pass: ``AmbientOcclusion(ctx, method=..., radius=R)`` then
``ao.render(depth, normal, camera)`` → a single-channel (R32F) texture in the host's context.

Methods: ``deepao`` (the network, generated GLSL; compute where GL ≥ 4.3, else fragment),
``gtao`` (with a depth-aware spatial denoise), ``hbao``, ``ssao`` (hemisphere), ``crytek``;
each classical one with ``low``/``medium``/``high`` presets and radius/power defaults
calibrated against the ray-traced ground truth (``calibration.json``). deepao's presets pick
its shipped model: ``medium`` (the default; about a GTAO medium frame) or ``high`` (a richer
classical prior; about 0.6× a GTAO high frame); ``model=`` runs another. ``turns=2`` runs
deepao's network a second time on the view mirrored left to right and returns the mean of the
two AOs (the network's answer depends a little on how a view is turned; the mean is more
accurate on every metric measured, for the network's cost twice; its prior is rendered once).

Inputs: ``depth`` is linear view depth (R32F, 0 = background) or, with
``depth_mode="hardware"``, the depth buffer (needs the camera's near/far; ``reversed_z``);
``normal`` is the G-buffer's view-space normal texture, or None to reconstruct normals from
depth. Either may be a moderngl texture or a raw GL texture id from a PyOpenGL host
(``ctx.external_texture``). Textures are taken in GL layout (row 0 at the bottom) unless
``flip_y=False`` (row 0 at the top, as images read from EXR files).

Only the passes a configuration needs run: no pre-pass for linear depth with normals, a
pre-pass for hardware depth or missing normals, one AO pass (+ a denoise pass for GTAO and
VBAO; two with ``denoise_filter="separable"``: ~half its time on llvmpipe), and
the network's own passes for deepao; ``resolution=0.5`` adds a 2×2 downsample before and a
depth-aware upsample after the AO (which then runs on a quarter of the pixels).
``passes_last_frame`` counts what ran.

A deepao model with a classical AO prior (:mod:`.prior`; its ``.deepao`` file records the
spec) runs that classical pass first, with the recorded settings and R as given, and the
network reads its output as a fifth input.

For deepao the network gets the radius scaled for the focal length in pixels of the image it
runs on relative to its training images' (``footprint_exponent``; :mod:`.footprint`): a model
trained at 256² then loses less accuracy at 1080p or at half resolution.

Orthographic cameras (``Camera(projection="orthographic", ortho_height=...)`` or an
orthographic ``projection=`` matrix) work with every method: the classical passes reconstruct
positions with parallel rays; the network gets the orthographic footprint rule of
:mod:`.footprint`, whose depth offset is read from the frame's depth (one readback per frame).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import moderngl
import numpy as np

from . import shader_source, textures
from .camera import Camera
from .context import FIXED_FUNCTION_OFF, info, make_current, release_framebuffers
from .errors import InputError
from .ao_settings import (CALIBRATION_FILE, DENOISE_FILTERS, METHODS, PRESETS, AOSettings,
                          calibration, check_denoise_normals, check_denoise_radius,
                          check_step_power, check_steps, check_tap_plane, check_turns,
                          classical_passes)
from .footprint import check_exponent, network_view
from .prior import with_defaults

__all__ = ["AmbientOcclusion", "AOSettings", "CALIBRATION_FILE", "METHODS", "PRESETS",
           "calibration"]

@functools.lru_cache(maxsize=None)
def _kernel(n: int, hemisphere: bool, seed: int = 7) -> bytes:
    """SSAO/Crytek sample kernel (``vec3[n]``, packed): points in the unit ball (upper half for
    the hemisphere), scaled towards the centre by 0.1 + 0.9 (i/n)². Made once per shape, not
    per frame."""
    rng = np.random.default_rng(seed)
    pts = []
    while len(pts) < n:
        p = rng.uniform(-1, 1, 3)
        if hemisphere:
            p[2] = abs(p[2])
        if 0.05 < np.linalg.norm(p) <= 1.0:
            s = len(pts) / n
            pts.append(p * (0.1 + 0.9 * s * s))
    return np.asarray(pts, np.float32).tobytes()


_READ_AS = {"f4": (np.float32, 1.0), "f2": (np.float16, 1.0), "ni1": (np.int8, 127.0),
            "ni2": (np.int16, 32767.0)}


def _read_floats(tex) -> np.ndarray:
    """A texture's texels as float32 (the formats :mod:`.textures` accepts)."""
    kind, scale = _READ_AS[getattr(tex, "dtype", "f4")]
    return (np.frombuffer(tex.read(), kind).astype(np.float32) / scale)


class AmbientOcclusion:
    """A drop-in screen-space AO pass in the host's moderngl context.

    Args:
        ctx: the host's moderngl context.
        method: one of METHODS.
        radius: world-space AO radius R (the same R the ray-traced ground truth uses).
        model: deepao model (.deepao path or FrozenModel); default: the shipped one.
        **settings: fields of :class:`AOSettings`.
    """

    def __init__(self, ctx, method: str = "deepao", radius: float = 1.0, model=None,
                 **settings):
        self.ctx = ctx
        self._model_arg = model
        self.settings = AOSettings(method=method, radius=radius)
        self._programs: dict = {}
        self._neural = None
        self._prior_settings = None
        self._targets = {}
        self._size = None
        self._facing_checked = False
        self._projection_key = None
        self._projection_camera = None
        self.passes_last_frame = 0
        self.configure(**settings)

    # ------------------------------------------------------------------ settings
    def configure(self, **changes) -> None:
        """Change settings; only what depends on a changed setting is rebuilt. A rejected
        change leaves every setting as it was."""
        for k in changes:
            if k not in AOSettings.__dataclass_fields__:
                raise InputError(f"unknown AO setting {k!r}; expected one of "
                                 f"{', '.join(AOSettings.__dataclass_fields__)}")
        s = dataclasses.replace(self.settings, **changes)
        self._validate(s)
        image_reads = self._classical_image_reads(s)
        if s.method == "deepao" and self._model_arg is not None and s.preset != "medium":
            raise InputError(f"preset={s.preset!r} picks one of the shipped models; with "
                             f"model= given, leave the preset at 'medium'")
        if s.method == "deepao" and ("backend" in changes or "fp16" in changes
                                     or "fused" in changes or "method" in changes
                                     or "kernel" in changes or "reads" in changes
                                     or "preset" in changes or self._neural is None):
            self._build_neural(s)       # may raise (e.g. compute on GL < 4.3): nothing applied
        self.settings = s
        self._image_reads = image_reads
        # a prior model's classical pass: these settings with its recorded spec (derived here,
        # not per frame)
        spec = self._neural.prior if s.method == "deepao" and self._neural is not None else None
        # (its resolution is relative to the network's: full unless the spec says half; its
        # denoise filter the spec's, not this pass's)
        self._prior_settings = None if spec is None else dataclasses.replace(
            s, **with_defaults(spec))

    @staticmethod
    def _validate(s: AOSettings) -> None:
        if s.method not in METHODS:
            raise InputError(f"method={s.method!r}: expected one of {', '.join(METHODS)}")
        if not (isinstance(s.radius, (int, float)) and math.isfinite(s.radius) and s.radius > 0):
            raise InputError(f"radius must be a finite number > 0, got {s.radius!r}")
        if s.method == "deepao":
            from .inference.model_file import check_preset
            check_preset(s.preset)
        elif s.preset not in PRESETS[s.method]:
            raise InputError(f"preset={s.preset!r}: expected one of "
                             f"{', '.join(PRESETS[s.method])}")
        check_steps(s.method, s.steps)
        check_step_power(s.method, s.step_power)
        check_tap_plane(s.method, s.tap_plane)
        if s.resolution not in (1.0, 0.5):
            raise InputError(f"resolution={s.resolution!r}: expected 1.0 (full) or 0.5 (half)")
        if s.denoise_filter not in DENOISE_FILTERS:
            raise InputError(f"denoise_filter={s.denoise_filter!r}: expected one of "
                             f"{', '.join(DENOISE_FILTERS)}")
        check_denoise_normals(s.denoise_normals)
        check_denoise_radius(s.denoise_radius, s.denoise_filter)
        check_exponent(s.footprint_exponent)
        check_turns(s.turns)
        if s.turns != 1 and s.method != "deepao":
            raise InputError(f"turns={s.turns}: applies to deepao (the network) only, not "
                             f"{s.method}")
        if not (isinstance(s.thickness, (int, float)) and math.isfinite(s.thickness)
                and s.thickness > 0):
            raise InputError(f"thickness must be a finite number > 0 (a fraction of R), got "
                             f"{s.thickness!r}")
        from .inference.codegen import check_kernel, check_reads
        check_kernel(s.kernel)
        check_reads(s.reads, auto=True)
        if s.normal_space not in ("view", "world"):
            raise InputError(f"normal_space={s.normal_space!r}: expected 'view' or 'world'")
        if s.depth_mode not in ("linear", "hardware"):
            raise InputError(f"depth_mode={s.depth_mode!r}: expected 'linear' or 'hardware'")

    def _classical_image_reads(self, s: AOSettings) -> bool:
        """Whether the classical passes load depth (and a denoise its (AO, depth)) as images:
        ``reads="image"``, or ``"auto"`` on a CPU rasteriser (llvmpipe's imageLoad costs about
        half a texelFetch; GPUs' texture caches serve fetches), with GL >= 4.2. The same
        values either way."""
        if s.reads == "texture":
            return False
        if self.ctx.version_code < 420:
            if s.reads == "image":
                raise InputError(f"reads='image' needs OpenGL >= 4.2 (image loads), this "
                                 f"context has {self.ctx.version_code // 100}."
                                 f"{self.ctx.version_code % 100 // 10}; use reads='auto'")
            return False
        return s.reads == "image" or info(self.ctx).cpu_rasteriser

    def _build_neural(self, s: AOSettings):
        from .inference.model_file import load_frozen, pick_backend
        from .inference.runtime import NeuralAO

        frozen = load_frozen(self._model_arg, s.preset)
        backend = pick_backend(self.ctx, s.backend)
        neural = NeuralAO(self.ctx, frozen, backend, fused=s.fused, fp16=s.fp16, kernel=s.kernel,
                          reads=s.reads)
        if self._neural is not None:
            self._neural.release()
        self._neural = neural

    # ------------------------------------------------------------------ programs
    def _program(self, name, defines):
        key = (name, tuple(sorted(defines.items())))
        if key not in self._programs:
            prog = shader_source.program(self.ctx, name, defines)
            self._programs[key] = (prog, self.ctx.vertex_array(prog, []))
        return self._programs[key]

    def _target(self, key, size, *components):
        """Float textures (``components`` channels each; default one R32F) and one framebuffer
        over them, kept under ``key`` and reallocated when the size or the channels change
        (a pass that a denoise follows writes two: ``configure(denoise=...)`` switches)."""
        components = components or (1,)
        texs, fbo = self._targets.get(key, ((), None))
        if not texs or texs[0].size != size or \
                tuple(t.components for t in texs) != tuple(components):
            if fbo is not None:
                release_framebuffers(self.ctx, fbo, *texs)
            texs = []
            for c in components:
                tex = self.ctx.texture(size, c, dtype="f4")
                tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
                texs.append(tex)
            fbo = self.ctx.framebuffer(texs)
            self._targets[key] = (texs, fbo)
        return texs, fbo

    @staticmethod
    def _draw(vao, fbo, size):
        """One full-screen pass into ``fbo``."""
        fbo.use()
        fbo.viewport = (0, 0) + tuple(size)
        vao.render(moderngl.TRIANGLES, vertices=3)

    def _wrap(self, tex, what, components):
        if tex is None:
            return None
        if isinstance(tex, (int, np.integer)):
            raise InputError(f"{what}: a raw GL texture id needs its size: wrap it with "
                             f"ctx.external_texture(id, (w, h), {components}, 0, 'f4')")
        if not hasattr(tex, "size") or not hasattr(tex, "use"):
            raise InputError(f"{what}: expected a moderngl texture, got {type(tex).__name__}")
        return tex

    # ------------------------------------------------------------------------ run
    def render(self, depth, normal, camera: Camera | None = None, *, projection=None,
               view=None):
        """AO of the host's buffers, as an R32F texture owned by this pass (reused per frame).

        Pass either a deepao ``camera`` or the host's ``projection`` matrix (PyGLM ``mat4``,
        numpy 4×4 or 16 numbers in OpenGL order; :mod:`.projection`). ``view`` (the same kinds)
        is needed with ``normal_space="world"`` unless ``camera`` gives it.

        Its passes draw with blending, the depth test and face culling disabled, and leave
        them so: a host's context often has them on (a blend would mix the AO into whatever
        the target held), and moderngl cannot read them back to restore them; a host sets what
        its next draw needs."""
        s = self.settings
        ctx = self.ctx
        make_current(ctx)
        ctx.disable(FIXED_FUNCTION_OFF)
        depth = self._wrap(depth, "depth", 1)
        normal = self._wrap(normal, "normal", 3)
        camera = self._camera_of(camera, projection, view, depth.size)
        view_rot = self._view_rotation(camera, view) if s.normal_space == "world" else None
        w, h = depth.size
        if normal is not None and tuple(normal.size) != (w, h):
            raise InputError(f"normal texture is {normal.size[0]}x{normal.size[1]}, depth "
                             f"{w}x{h}: they must match")
        if (camera.width, camera.height) != (w, h):
            raise InputError(f"camera is {camera.width}x{camera.height}, textures {w}x{h}")
        if depth.components != 1 and s.depth_mode == "linear":
            raise InputError(f"depth texture has {depth.components} components; expected a "
                             "single-channel linear depth (R32F) or depth_mode='hardware'")
        if s.depth_mode == "linear":
            textures.check_dtype(depth, "depth", textures.LINEAR_DEPTH_DTYPES,
                                 textures.LINEAR_DEPTH_HINT)
        else:
            textures.check_dtype(depth, "depth", textures.HARDWARE_DEPTH_DTYPES,
                                 textures.HARDWARE_DEPTH_HINT)
        if normal is not None:
            textures.check_dtype(normal, "normal", textures.NORMAL_DTYPES, textures.NORMAL_HINT)
            if normal.components < 3:
                raise InputError(f"normal texture has {normal.components} components; expected "
                                 "3 or 4 (view-space x, y, z)")
        passes = 0
        common = {"u_size": (w, h), "u_aspect": w / h, "u_flip_y": int(s.flip_y),
                  **camera.projection_uniforms()}
        # ---- pre-pass only when needed
        need_linear = s.depth_mode == "hardware"
        need_normals = normal is None
        need_rotate = view_rot is not None and not need_normals
        if need_linear or need_normals or need_rotate:
            defines = {}
            if need_linear:
                defines["LINEARIZE"] = True
                if s.reversed_z:
                    defines["REVERSED_Z"] = True
            if need_normals:
                defines["RECONSTRUCT_NORMALS"] = True
            if need_rotate:
                defines["WORLD_NORMALS"] = True
            prog, vao = self._program("depth_prepass.glsl", defines)
            (dtex, ntex), fbo = self._target("prepass", (w, h), 1, 4)
            depth.use(0)
            values = dict(common, u_depth=0, u_near=camera.near, u_far=camera.far)
            if need_rotate:
                normal.use(1)
                values.update(u_normal=1, u_view_rot=tuple(view_rot.T.ravel()))  # column-major
            self._set(prog, values)
            self._draw(vao, fbo, (w, h))
            passes += 1
            depth = dtex
            if need_normals or need_rotate:
                normal = ntex
        if not self._facing_checked and normal is not None:
            self._facing_checked = True
            self._warn_if_facing_away(depth, normal, camera)
        # ---- AO, at half resolution on a nearest-geometry 2×2 downsample (aspect and FOV
        # unchanged; normals exist here: reconstructed above if absent)
        if s.resolution != 1.0:
            out, n = self._half_res(depth, normal, common, s.denoise_sharpness, "",
                                    lambda d, nm, c: self._ao(d, nm, camera, c))
        else:
            out, n = self._ao(depth, normal, camera, common)
        self.passes_last_frame = passes + n
        return out

    def _ao(self, depth, normal, camera, common):
        """The method's passes on these buffers (a prior model's classical prior first) →
        (texture, passes)."""
        s = self.settings
        if s.method != "deepao":
            return self._classical(depth, normal, camera, common)
        prior, passes = None, 0
        if self._prior_settings is not None:
            # a prior model: its classical pass first, from R as given, on the same buffers
            prior, passes = self._prior(depth, normal, camera, common)
        # the focal length of the image the network runs on (half of it at half-res); an
        # orthographic view has none: the network gets its depth offset instead
        focal, offset = network_view(camera, lambda: _read_floats(depth),
                                     self._neural.pack.train_focal_px, depth.size[1])
        out = self._neural.run(depth, normal, s.radius, flip_y=s.flip_y, focal_px=focal,
                               footprint_exponent=s.footprint_exponent, prior_tex=prior,
                               depth_offset=offset, turns=s.turns)
        return out, passes + self._neural.network_passes_last_run

    def _prior(self, depth, normal, camera, common):
        """A prior model's classical prior at the network's resolution → (texture, passes):
        its passes on the network's buffers, or for a half-resolution prior (spec
        ``resolution: 0.5``) through :meth:`_half_res`, as the AO pass runs a classical
        method at half resolution."""
        ps = self._prior_settings
        if ps.resolution == 1.0:
            return self._classical(depth, normal, camera, common, ps)
        return self._half_res(depth, normal, common, ps.denoise_sharpness, "prior_",
                              lambda d, nm, c: self._classical(d, nm, camera, c, ps, "prior_"))

    def _half_res(self, depth, normal, common, sharpness, key, run):
        """``run(depth, normal, common) → (texture, passes)`` on the buffers' 2×2 downsample,
        upsampled depth-aware back to their size → (texture, passes incl. the two)."""
        d_lo, n_lo = self._downsample(depth, normal, key + "half")
        lo, n = run(d_lo, n_lo, dict(common, u_size=d_lo.size))
        return self._upsample(lo, d_lo, depth, sharpness, key + "full"), n + 2

    def _downsample(self, depth, normal, key="half"):
        w, h = depth.size
        size = ((w + 1) // 2, (h + 1) // 2)
        prog, vao = self._program("ao_downsample.glsl", {})
        (dtex, ntex), fbo = self._target(key, size, 1, 4)
        depth.use(0)
        normal.use(1)
        self._set(prog, {"u_depth": 0, "u_normal": 1, "u_src_size": (w, h)})
        self._draw(vao, fbo, size)
        return dtex, ntex

    def _upsample(self, ao_lo, depth_lo, depth, sharpness, key="full"):
        w, h = depth.size
        prog, vao = self._program("ao_upsample.glsl", {})
        (out,), fbo = self._target(key, (w, h))
        ao_lo.use(0)
        depth_lo.use(1)
        depth.use(2)
        # the upsample's depth similarity uses the same sharpness as the GTAO denoise
        self._set(prog, {"u_ao": 0, "u_depth_lo": 1, "u_depth": 2, "u_lo_size": depth_lo.size,
                         "u_sharpness": sharpness})
        self._draw(vao, fbo, (w, h))
        return out

    def _set(self, prog, values):
        for k, v in values.items():
            if k in prog:
                prog[k].value = v

    def _classical(self, depth, normal, camera, common, s=None, key=""):
        """The classical method's passes (:func:`~.ao_settings.classical_passes`) → (AO
        texture, passes run); ``key`` prefixes its targets' names."""
        s = s or self.settings
        w, h = depth.size
        out = None
        passes = classical_passes(s)
        for k, cp in enumerate(passes):
            # image loads of what the pass reads most (see _classical_image_reads): a
            # denoise's packed target (ours: RG32F, or RGBA32F with normals); the depth where
            # it is R32F
            image = self._image_reads and (cp.denoise or (textures.loads_as_r32f_image(depth)
                                                          and hasattr(depth, "bind_to_image")))
            defines = dict(cp.defines, **{"AO_IMAGE" if cp.denoise else "DEPTH_IMAGE": 1}) \
                if image else cp.defines
            prog, vao = self._program(cp.shader, defines)
            last = k == len(passes) - 1
            # the last denoise writes "ao_denoised"; a separable denoise's x pass its own target
            name = "ao_raw" if not cp.denoise else "ao_denoised" if last else f"ao_{cp.tag}"
            # a pass that a denoise follows writes (AO, depth) into an RG target (cp.packed),
            # and its normal too into an RGBA one where the denoise weighs normals
            (tex,), fbo = self._target(key + name, (w, h), cp.components)
            if cp.denoise:
                out.use(0)         # (AO, depth) of the pass before
                values = {"u_ao": 0, "u_size": (w, h)}
            else:
                depth.use(0)
                normal.use(1)
                values = dict(common, u_depth=0, u_normal=1,
                              u_radius=float(s.radius) * cp.radius_scale)
            if image:              # image unit 0, read-only, in the texture's own format
                (out if cp.denoise else depth).bind_to_image(0, read=True, write=False)
                values["u_ao_img" if cp.denoise else "u_depth_img"] = 0
            self._set(prog, dict(values, **cp.uniforms))
            if "SAMPLES" in cp.defines and "u_kernel" in prog:
                prog["u_kernel"].write(_kernel(cp.defines["SAMPLES"], s.method == "ssao"))
            self._draw(vao, fbo, (w, h))
            out = tex
        return out, len(passes)

    def _camera_of(self, camera, projection, view, size) -> Camera:
        w, h = size
        if (camera is None) == (projection is None):
            raise InputError("render: pass either camera= (a deepao Camera) or projection= (the "
                             "host's 4×4 projection matrix), not both or neither")
        if camera is None:
            key = (np.asarray(projection if type(projection).__module__ != "glm"
                              else np.array(projection), dtype=np.float64).tobytes(), w, h)
            if self._projection_key != key:
                from .camera import camera_from_matrices
                self._projection_camera = camera_from_matrices(projection, w, h)
                self._projection_key = key
            camera = self._projection_camera
        if not isinstance(camera, Camera):
            raise InputError(f"camera: expected a deepao Camera, got {type(camera).__name__}")
        return camera

    def _view_rotation(self, camera: Camera, view) -> np.ndarray:
        from .projection import view_rotation
        if view is not None:
            return view_rotation(view)
        if self._projection_camera is camera:
            raise InputError("normal_space='world' needs the view matrix: render(..., view=V)")
        return camera.basis()

    def _warn_if_facing_away(self, depth, normal, camera: Camera) -> None:
        """Once per pass: warn when most normals face away from the camera (world-space
        normals passed as view-space ones give dark halos along silhouettes)."""
        import warnings
        try:
            w, h = normal.size
            n, d = _read_floats(normal), _read_floats(depth).reshape(h, w, -1)[..., 0]
        except Exception:  # noqa: BLE001 - an unreadable host texture: no check, no harm
            return
        n = n.reshape(h, w, -1)[..., :3]
        if self.settings.flip_y:                # GL layout: row 0 at the bottom
            n, d = n[::-1], d[::-1]
        rays = camera.resized(w, h).view_rays()
        valid = (d > 0) & np.isfinite(d) & np.any(n != 0, axis=-1)
        if valid.sum() < 16:
            return
        away = float((np.sum(n * rays, axis=-1)[valid] > 0).mean())
        if away > 0.5:
            warnings.warn(f"AmbientOcclusion: {away:.0%} of the normals face away from the "
                          "camera; world-space normals? Pass normal_space='world' and "
                          "render(..., view=V) (view-space normals are expected by default)",
                          stacklevel=3)

    def warmup(self, size) -> None:
        """Compile every shader and allocate every target this configuration uses at
        ``size`` (w, h), so the host's first real frame does not stall (a cold compile takes
        seconds on some drivers)."""
        w, h = (int(x) for x in size)
        ctx = self.ctx
        make_current(ctx)
        s = self.settings
        depth = np.full((h, w), 0.5 if s.depth_mode == "hardware" else 1.0, np.float32)
        normal = np.zeros((h, w, 3), np.float32)
        normal[..., 2] = 1.0
        dt = ctx.texture((w, h), 1, depth.tobytes(), dtype="f4")
        nt = ctx.texture((w, h), 3, normal.tobytes(), dtype="f4")
        checked, self._facing_checked = self._facing_checked, True
        try:
            self.render(dt, nt, Camera(width=w, height=h))
            ctx.finish()
        finally:
            self._facing_checked = checked
            dt.release()
            nt.release()

    def render_arrays(self, depth: np.ndarray, normal: np.ndarray | None,
                      camera: Camera | None = None, *, projection=None, view=None):
        """Convenience: H×W depth and H×W×3 normals (row 0 at the top) → H×W AO array."""
        ctx = self.ctx
        make_current(ctx)
        depth = np.ascontiguousarray(depth, np.float32)
        if depth.ndim != 2 or 0 in depth.shape:
            raise InputError(f"depth: expected an H×W array, got shape {depth.shape}")
        h, w = depth.shape
        if normal is not None and np.shape(normal) != (h, w, 3):
            raise InputError(f"normal: expected shape {(h, w, 3)} (H×W×3, as depth's "
                             f"{(h, w)}), got {np.shape(normal)}")
        flip = self.settings.flip_y
        self.settings.flip_y = False
        dt = ctx.texture((w, h), 1, depth.tobytes(), dtype="f4")
        nt = None if normal is None else ctx.texture(
            (w, h), 3, np.ascontiguousarray(normal, np.float32).tobytes(), dtype="f4")
        try:
            out = self.render(dt, nt, camera, projection=projection, view=view)
            ao = np.frombuffer(out.read(), np.float32).reshape(h, w).copy()
        finally:
            self.settings.flip_y = flip
            dt.release()
            if nt is not None:
                nt.release()
        return ao

    def release(self) -> None:
        make_current(self.ctx)
        release_framebuffers(self.ctx, *(fbo for _, fbo in self._targets.values()))
        for texs, _ in self._targets.values():
            for t in texs:
                t.release()
        self._targets = {}
        for prog, vao in self._programs.values():
            vao.release()
        self._programs = {}
        if self._neural is not None:
            self._neural.release()
            self._neural = None
        self._prior_settings = None
