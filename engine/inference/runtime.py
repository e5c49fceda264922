"""Runs a frozen model as generated GLSL passes in a moderngl context.

Backends: ``compute`` (GL ≥ 4.3 compute shaders, images written with imageStore, one
``glMemoryBarrier`` between dependent dispatches) and ``fragment`` (GL 3.1 feature set:
render-to-texture passes with MRT). ``fused=False`` runs the unfused one-pass-per-op chain.

Weights: each pass gets its own uniform buffer holding exactly the ``mat4``s and bias
``vec4``s its code indexes, gathered from the model's packed blob at load time.

Textures of intermediate tensors are allocated per resolution and reused across frames;
``resize`` happens implicitly when the input size changes. ``release()`` frees everything.
"""

from __future__ import annotations

import numpy as np
import moderngl

from deepao.engine.context import release_framebuffers
from deepao.engine.context import make_current
from deepao.engine.errors import InputError
from deepao.model_export.format import FrozenModel

from . import codegen, plan as planner


def _limits(ctx, target) -> planner.Limits:
    info = ctx.info
    ubo = int(info.get("GL_MAX_UNIFORM_BLOCK_SIZE") or 16384)
    if target == "compute":
        tex = int(info.get("GL_MAX_COMPUTE_TEXTURE_IMAGE_UNITS") or 16)
        outs = 8  # GL 4.3 guarantees 8 image uniforms per compute shader
    else:
        tex = int(info.get("GL_MAX_TEXTURE_IMAGE_UNITS") or 16)
        outs = int(info.get("GL_MAX_DRAW_BUFFERS") or 8)
    return planner.Limits(max_outputs=max(1, outs), max_textures=max(4, tex),
                          max_ubo_bytes=ubo)


class NeuralAO:
    """DeepAO inference in GLSL.

    Args:
        ctx: moderngl context (compute needs GL ≥ 4.3).
        model: a loaded :class:`FrozenModel`.
        backend: ``"compute"`` or ``"fragment"``.
        fused: fused plan (default) or the unfused reference chain.
        fp16: store intermediate tensors as RGBA16F (opt-in).
        limits: override the context's limits (tests use this to force splitting).
    """

    def __init__(self, ctx, model: FrozenModel, backend: str = "compute", fused: bool = True,
                 fp16: bool = False, limits: planner.Limits | None = None):
        if backend not in ("compute", "fragment"):
            raise InputError(f"backend={backend!r}: expected 'compute' or 'fragment'")
        if backend == "compute" and ctx.version_code < 430:
            raise InputError(f"the compute backend needs OpenGL >= 4.3, this context has "
                             f"{ctx.version_code // 100}.{ctx.version_code % 100 // 10}; use "
                             "backend='fragment' (or 'auto')")
        if ctx.version_code < 310:
            raise InputError(f"DeepAO needs OpenGL >= 3.1, this context has {ctx.version_code}")
        self.ctx, self.model, self.backend, self.fused, self.fp16 = ctx, model, backend, fused, fp16
        self.limits = limits or _limits(ctx, backend)
        passes = planner.fused_plan(model) if fused else planner.unfused_plan(model)
        self.passes = planner.split(passes, model.graph, self.limits)
        self.programs = [codegen.generate(p, model, backend, fp16) for p in self.passes]
        self._gl = []
        make_current(ctx)
        for prog in self.programs:
            self._gl.append(self._compile(prog))
        self._size = None
        self._tensors = {}
        self._fbos = []
        self._out = None

    # ------------------------------------------------------------------ setup
    def _weights(self, prog):
        g = self.model.graph
        ops = {op.output: op for op in g.ops}
        rows = []
        for name, t, o, i in prog.mat4s:
            op = ops[name]
            og, ig = g.tensor(op.output).groups, g.input_groups(op)
            k = ((t * og + o) * ig + i) * 4
            rows.append(self.model.conv_block(op)[k:k + 4])
        for name, o in prog.biases:
            op = ops[name]
            taps = 9 if op.kind == "conv3x3" else 1
            og, ig = g.tensor(op.output).groups, g.input_groups(op)
            rows.append(self.model.conv_block(op)[taps * og * ig * 4 + o][None])
        return np.concatenate(rows).astype(np.float32) if rows else None

    def _compile(self, prog):
        ctx = self.ctx
        from deepao.engine.shader_source import _compile
        if prog.target == "compute":
            shader = _compile(ctx, prog.name, lambda: ctx.compute_shader(prog.source.text),
                              (prog.source,))
            vao = None
        else:
            vs, fs = prog.source
            outputs = {f"o_{k}": k for k in range(len(prog.outputs))}
            shader = _compile(ctx, prog.name, lambda: ctx.program(
                vertex_shader=vs.text, fragment_shader=fs.text, fragment_outputs=outputs),
                (vs, fs))
            vao = ctx.vertex_array(shader, [])
        w = self._weights(prog)
        ubo = ctx.buffer(w.tobytes()) if w is not None else None
        if ubo is not None:
            shader["Weights"].binding = 0
        for unit, (uname, _, _) in enumerate(prog.samplers):
            if uname in shader:
                shader[uname].value = unit
        return shader, vao, ubo

    def _level_size(self, level):
        h, w = self._padded
        return (w >> level, h >> level)

    def _allocate(self, w, h):
        ctx = self.ctx
        self._release_targets()
        m = self.model.graph.multiple
        self._padded = (h + (-h) % m, w + (-w) % m)
        self._size = (w, h)
        dtype = "f2" if self.fp16 else "f4"
        need = {}
        for prog, p in zip(self.programs, self.passes):
            for name, grp in prog.outputs:
                if name != "ao":
                    need[(name, grp)] = p.level
        for (name, grp), level in need.items():
            tex = ctx.texture(self._level_size(level), 4, dtype=dtype)
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self._tensors[(name, grp)] = tex
        self._out = ctx.texture((w, h), 1, dtype="f4")
        self._out.filter = (moderngl.NEAREST, moderngl.NEAREST)
        if self.backend == "fragment":
            self._fbos = []
            for prog in self.programs:
                atts = [self._out if n == "ao" else self._tensors[(n, g)]
                        for n, g in prog.outputs]
                self._fbos.append(ctx.framebuffer(atts))

    def intermediate_bytes(self) -> int:
        bpp = 8 if self.fp16 else 16
        return sum(t.width * t.height * bpp for t in self._tensors.values())

    @property
    def n_passes(self) -> int:
        return len(self.programs)

    # ------------------------------------------------------------------- run
    def run(self, depth_tex, normal_tex, radius: float, flip_y: bool = False):
        """Run on host textures (R32F-like depth, RGB(A) normal); returns the R32F AO texture.

        The result is owned by this object and overwritten by the next call.
        """
        ctx = self.ctx
        if not radius > 0 or not np.isfinite(radius):
            raise InputError(f"radius must be a finite number > 0, got {radius}")
        w, h = depth_tex.size
        if tuple(normal_tex.size) != (w, h):
            raise InputError(f"normal texture is {normal_tex.size[0]}x{normal_tex.size[1]}, "
                             f"depth texture {w}x{h}: they must match")
        make_current(ctx)
        if self._size != (w, h):
            self._allocate(w, h)
        for k, (prog, (shader, vao, ubo)) in enumerate(zip(self.programs, self._gl)):
            for unit, (uname, tensor, grp) in enumerate(prog.samplers):
                if uname == "u_depth":
                    depth_tex.use(unit)
                elif uname == "u_normal":
                    normal_tex.use(unit)
                else:
                    self._tensors[(tensor, grp)].use(unit)
            for uname, level in prog.levels.items():
                if uname in shader:
                    shader[uname].value = (w, h) if level == "image" else \
                        self._level_size(level)
            if prog.has_input:
                for uname, val in (("u_image_size", (w, h)), ("u_radius", float(radius)),
                                   ("u_flip_y", int(flip_y))):
                    if uname in shader:
                        shader[uname].value = val
            if ubo is not None:
                ubo.bind_to_uniform_block(0)
            ow, oh = (w, h) if prog.crop else self._level_size(prog.dispatch_level)
            if self.backend == "compute":
                for b, (name, grp) in enumerate(prog.outputs):
                    tex = self._out if name == "ao" else self._tensors[(name, grp)]
                    tex.bind_to_image(b, read=False, write=True)
                shader.run((ow + 7) // 8, (oh + 7) // 8, 1)
                last = k == len(self.programs) - 1
                # Between passes the next one fetches what this one stored; after the last,
                # the host may sample, attach or read back the result.
                ctx.memory_barrier(moderngl.ALL_BARRIER_BITS if last else
                                   moderngl.TEXTURE_FETCH_BARRIER_BIT
                                   | moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT)
            else:
                fbo = self._fbos[k]
                fbo.use()
                fbo.viewport = (0, 0, ow, oh)
                ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND)
                vao.render(moderngl.TRIANGLES, vertices=3)
        return self._out

    def run_arrays(self, depth: np.ndarray, normal: np.ndarray, radius: float) -> np.ndarray:
        """Convenience for tests and the CLI: upload H×W depth and H×W×3 normal, read AO."""
        depth = np.ascontiguousarray(depth, np.float32)
        normal = np.ascontiguousarray(normal, np.float32)
        if depth.ndim != 2 or normal.shape != depth.shape + (3,):
            raise InputError(f"depth must be H×W and normal H×W×3 of the same size, got "
                             f"{depth.shape} and {normal.shape}")
        h, w = depth.shape
        make_current(self.ctx)
        dt = self.ctx.texture((w, h), 1, depth.tobytes(), dtype="f4")
        nt = self.ctx.texture((w, h), 3, normal.tobytes(), dtype="f4")
        try:
            out = self.run(dt, nt, radius)
            ao = np.frombuffer(out.read(), np.float32).reshape(h, w).copy()
        finally:
            dt.release()
            nt.release()
        return ao

    # --------------------------------------------------------------- release
    def _release_targets(self):
        if self._fbos:
            release_framebuffers(self.ctx, *self._fbos)
            self._fbos = []
        for t in self._tensors.values():
            t.release()
        self._tensors = {}
        if self._out is not None:
            self._out.release()
            self._out = None
        self._size = None

    def release(self):
        make_current(self.ctx)
        self._release_targets()
        for shader, vao, ubo in self._gl:
            for o in (vao, ubo, shader):
                if o is not None:
                    o.release()
        self._gl = []
