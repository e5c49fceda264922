"""Runs a frozen model as generated GLSL passes in a moderngl context.

Backends: ``compute`` (GL ≥ 4.3 compute shaders, one ``glMemoryBarrier`` between dependent
dispatches; outputs written with imageStore, or — ``store="buffer"``, the default on llvmpipe —
to storage buffers copied into the textures after each dispatch; unfiltered reads as
texelFetch, or — ``reads="image"``, faster on llvmpipe — imageLoad from read-only image
units) and ``fragment`` (GL 3.1 feature set: render-to-texture passes with MRT).
``fused=False`` runs the unfused one-pass-per-op chain.

Weights: by default literals in the generated code (nothing to bind); with ``weights="ubo"``
each pass gets its own uniform buffer holding exactly the ``mat4``s and bias ``vec4``s its code
indexes, gathered from the model's packed blob at load time.

Textures of intermediate tensors are allocated per resolution and reused across frames, with
LINEAR filtering (pooling and upsampling read through the bilinear filter); ``resize`` happens
implicitly when the input size changes. A tensor's texture goes to a later tensor of the same
level and format once its last reader has run (:func:`texture_slots`), so a U-Net's up path
writes into its dead skips' textures. ``release()`` frees everything.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import moderngl

from deepao.engine import textures
from deepao.engine.ao_settings import check_turns
from deepao.engine.context import FIXED_FUNCTION_OFF, info, make_current, release_framebuffers
from deepao.engine.errors import InputError
from deepao.engine.footprint import FOOTPRINT_EXPONENT, net_radius
from deepao.engine.prior import check_given

from . import codegen, plan as planner
from .pack import WHOLE_FORMATS
from .reference import padded_size


def _limits(ctx, target) -> planner.Limits:
    gl = ctx.info
    ubo = int(gl.get("GL_MAX_UNIFORM_BLOCK_SIZE") or 16384)
    if target == "compute":
        tex = int(gl.get("GL_MAX_COMPUTE_TEXTURE_IMAGE_UNITS") or 16)
        outs = 8  # GL 4.3 guarantees 8 image uniforms per compute shader
    else:
        tex = int(gl.get("GL_MAX_TEXTURE_IMAGE_UNITS") or 16)
        outs = int(gl.get("GL_MAX_DRAW_BUFFERS") or 8)
    return planner.Limits(max_outputs=max(1, outs), max_textures=max(4, tex),
                          max_ubo_bytes=ubo)


# image uniforms a compute shader may declare on llvmpipe (measured: 32 link, 33 do not),
# where reads="auto" picks image reads; GL 4.3 guarantees 8
CPU_IMAGE_UNIFORMS = 32


def _image_uniforms(p, store: str) -> int:
    """The image uniforms pass ``p`` declares: its read-only images, and its outputs when they
    are stored as images."""
    outputs = len(p.outputs) if store == "image" and "compute" in p.shaders else 0
    return len(p.images or []) + outputs


def texture_slots(passes, textures: dict, staged: bool) -> dict:
    """Texture sharing by lifetime: ``{tensor: slot}``, tensors with the same slot share one
    texture. ``passes``: the pack's passes in run order (``samplers``, ``images``, ``outputs``);
    ``textures``: ``{tensor: {"level", "format"}}``. A texture is free for a pass's outputs once
    every reader of its tensor has run before that pass — or, when ``staged`` (compute passes
    storing into storage buffers copied into the textures after the dispatch), in that same
    compute pass, since its reads are over before the copies write. Host inputs never take part.
    """
    last = {}
    for k, p in enumerate(passes):
        for t in [t for _, t in p.samplers] + [t for _, t, _ in getattr(p, "images", None) or []]:
            if t in textures:
                last[t] = k
    slots, owner, free = {}, {}, {}       # tensor -> slot, slot -> tensor, key -> [slot]
    n_slots = 0
    for k, p in enumerate(passes):
        for slot, t in list(owner.items()):      # owners are read tensors (in ``last``)
            # a staged compute pass's reads end before its copies write; a fragment pass
            # (a classical pass of a compute pack too) samples while it writes
            if last[t] < k or (staged and last[t] == k and "compute" in p.shaders):
                key = _slot_key(textures[t])
                free.setdefault(key, []).append(slot)
                del owner[slot]
        for t in p.outputs:
            if t not in textures:          # "ao": the output texture
                continue
            key = _slot_key(textures[t])
            pool = free.get(key)
            if pool:
                slot = pool.pop(0)
            else:
                slot, n_slots = n_slots, n_slots + 1
            slots[t] = slot
            if t in last:                  # an output nobody reads keeps nothing alive
                owner[slot] = t
            else:
                free.setdefault(key, []).append(slot)
    return slots


def _slot_key(spec: dict) -> tuple:
    """Textures may share when they have the same size rule, level and format."""
    return spec.get("size", "level"), spec["level"], spec["format"]


class NeuralAO:
    """DeepAO inference in GLSL, executing a shader pack (see :mod:`.pack`).

    Args:
        ctx: moderngl context (compute needs GL ≥ 4.3).
        model: a loaded :class:`FrozenModel`, or a :class:`~.pack.Pack` / pack folder.
        backend: ``"compute"`` or ``"fragment"`` (ignored for a pack: it has its target).
        fused: fused plan (default) or the unfused reference chain.
        fp16: store intermediate tensors as RGBA16F (opt-in).
        limits: override the context's limits (tests use this to force splitting).
        weights: ``"literal"`` (default: weights as constants in the generated code, ~3× faster
            on llvmpipe) or ``"ubo"`` (uniform blocks indexed by the code).
        store: how compute passes write their outputs: ``"image"`` (imageStore), ``"buffer"``
            (a storage buffer per output binding, copied into the texture after the dispatch:
            the same bits, ~25% faster on llvmpipe, whose imageStore is slow) or ``"auto"``
            (default: ``"buffer"`` on a CPU rasteriser — llvmpipe, softpipe — else
            ``"image"``). Ignored for a pack (it has its store) and for the fragment backend.
        reads: how compute passes read tensors: ``"texture"`` (texelFetch and the bilinear
            filter), ``"image"`` (the unfiltered reads as imageLoad from read-only image
            units: about half a texelFetch's cost on llvmpipe; the same bits) or ``"auto"``
            (default: ``"image"`` on a CPU rasteriser, where the network was 14 % faster in
            the README's runs; ``"texture"`` elsewhere: GPUs read textures through their
            texture caches, and GL 4.3 guarantees only 8 image units). With ``"image"`` an
            R32F host depth and prior are loaded as images too; other formats are sampled by
            a second set of the same passes, built on first need. Ignored for a pack (its
            passes say).
        kernel: the compute 3×3 convs' kernel variant (``deepao bench inference`` compares
            them): ``"direct"``, ``"lerp"`` (direct, with upsampled inputs interpolated in the
            shader from unfiltered coarse texels), ``"tile"`` (a shared-memory input tile per
            work group), ``"winograd"`` (Winograd F(2×2, 3×3) on 2×2 blocks;
            :data:`codegen.KERNELS`) or ``"auto"`` (default: lerp with literal weights, else
            direct; :func:`codegen.pick_kernel` says why).
        keep_intermediates: give every intermediate tensor a texture of its own, so that
            :meth:`read_tensor` can read any of them after a run (debugging, parity tests);
            by default tensors share textures by lifetime (:func:`texture_slots`).
    """

    def __init__(self, ctx, model, backend: str = "compute", fused: bool = True,
                 fp16: bool = False, limits: planner.Limits | None = None,
                 weights: str = "literal", store: str = "auto",
                 keep_intermediates: bool = False, kernel: str = "auto",
                 reads: str = "auto"):
        from .pack import Pack, build_pack, load_pack

        if isinstance(model, (str, Path)):
            model = load_pack(model)
        if isinstance(model, Pack):
            backend, fp16, store = model.target, model.fp16, model.store
        if store not in ("auto",) + codegen.STORES:
            raise InputError(f"store={store!r}: expected 'auto' or one of "
                             f"{', '.join(codegen.STORES)}")
        if backend not in ("compute", "fragment"):
            raise InputError(f"backend={backend!r}: expected 'compute' or 'fragment'")
        if backend == "compute" and ctx.version_code < 430:
            raise InputError(f"the compute backend needs OpenGL >= 4.3, this context has "
                             f"{ctx.version_code // 100}.{ctx.version_code % 100 // 10}; use "
                             "backend='fragment' (or 'auto')")
        if ctx.version_code < 310:
            raise InputError(f"DeepAO needs OpenGL >= 3.1, this context has {ctx.version_code}")
        codegen.check_reads(reads, auto=True)
        cpu = info(ctx).cpu_rasteriser
        auto_reads = reads == "auto"
        if auto_reads:
            reads = "image" if backend == "compute" and cpu else "texture"
        codegen.check_reads(reads, None if isinstance(model, Pack) else backend,
                            needs="the compute backend")
        if store == "auto":
            store = "buffer" if backend == "compute" and cpu else "image"
        self.ctx, self.backend, self.fused, self.fp16 = ctx, backend, fused, fp16
        self.keep_intermediates = keep_intermediates
        if isinstance(model, Pack):
            self.pack = model
        else:
            self.limits = limits or _limits(ctx, backend)
            if weights not in codegen.WEIGHTS:
                raise InputError(f"weights={weights!r}: expected one of "
                                 f"{', '.join(codegen.WEIGHTS)}")
            def build(reads, host_images=False):
                return build_pack(model, backend, fused, fp16, self.limits, weights, store,
                                  kernel, reads, host_images=host_images)
            self.pack = build(reads, reads == "image")
            if auto_reads and reads == "image" and \
                    max(_image_uniforms(p, store) for p in self.pack.passes) > CPU_IMAGE_UNIFORMS:
                reads = "texture"       # a pass would need more image units than there are
                self.pack = build(reads)
        # reads="image": the passes that sample the host depth and prior instead of loading
        # them as R32F images, for textures of other formats (built on first need), as
        # [pack or rebuild, programs, vaos, ubos] of the variant not in use
        self._other = None
        self._loading_host = not isinstance(model, Pack) and reads == "image"
        if self._loading_host:
            self._other = [lambda: build("image"), None, None, None]
        make_current(ctx)
        # GL objects per pass, in pass order; a prior model's classical prior passes compile
        # on their first run (under AmbientOcclusion, which renders the prior, they never run)
        n = len(self.pack.passes)
        self._programs, self._vaos, self._ubos = [None] * n, [None] * n, [None] * n
        for k, p in enumerate(self.pack.passes):
            if not p.classical:
                self._compile(k)
        self._size = None
        self._tensors = {}                # tensor -> texture (shared by lifetime)
        self._textures = []               # the textures, each once
        self._fbos = []
        self._staging = []
        self._out = None
        self._turns = None                # two turns' textures and mean pass (first need)
        self._last_turns = 1

    @property
    def passes(self) -> list:
        """The passes this object runs (:class:`~deepao.engine.inference.plan.Pass`, planned
        once, with their programs), in run order."""
        return self.pack.passes

    # ------------------------------------------------------------------ setup
    def _compile(self, k: int):
        """Compile pass ``k``'s program (and its weights buffer) into slot ``k``."""
        ctx = self.ctx
        p = self.pack.passes[k]
        from deepao.engine.shader_source import Source, _compile
        if "compute" in p.shaders:
            src = Source(p.shaders["compute"], (p.name,))
            shader = _compile(ctx, p.name, lambda: ctx.compute_shader(src.text), (src,))
            self._set_units(p, shader)
            vao = None
        else:
            vs, fs = Source(p.shaders["vertex"], (p.name,)), Source(p.shaders["fragment"],
                                                                    (p.name,))
            outputs = {f"o_{k}": k for k in range(len(p.outputs))}
            shader = _compile(ctx, p.name, lambda: ctx.program(
                vertex_shader=vs.text, fragment_shader=fs.text, fragment_outputs=outputs),
                (vs, fs))
            vao = ctx.vertex_array(shader, [])
        ubo = None
        if p.weights:
            off, n = p.weights
            ubo = ctx.buffer(self.pack.blob[off:off + n])
            shader["Weights"].binding = 0
        if vao is not None:
            self._set_units(p, shader)
        self._programs[k], self._vaos[k], self._ubos[k] = shader, vao, ubo

    def _load_host_images(self, ok: bool):
        """Run the passes that load the host depth and prior as images (``ok``: both R32F)
        or those that sample them; the same values. Only with ``reads="image"``."""
        if self._other is None or ok == self._loading_host:
            return
        if callable(self._other[0]):
            pack = self._other[0]()
            self._other = [pack] + [[None] * len(pack.passes) for _ in range(3)]
        now = [self.pack, self._programs, self._vaos, self._ubos]
        self.pack, self._programs, self._vaos, self._ubos = self._other
        self._other = now
        self._loading_host = ok

    @staticmethod
    def _set_units(p, shader):
        for unit, (uname, _) in enumerate(p.samplers):
            if uname in shader:
                shader[uname].value = unit

    def _level_size(self, level):
        h, w = self._padded
        return (w >> level, h >> level)

    def _rule_size(self, size):
        """A size uniform's or dispatch's value: a level of the padded size, the image's
        (``"image"``) or half of it rounded up (``"half"``)."""
        if size not in planner.SIZE_RULES:
            return self._level_size(size)
        w, h = self._size
        return (w, h) if size == "image" else ((w + 1) // 2, (h + 1) // 2)

    def _allocate(self, w, h):
        ctx = self.ctx
        self._release_targets()
        m = self.pack.multiple
        self._padded = padded_size(h, w, m)
        self._size = (w, h)
        staged = self.backend == "compute" and self.pack.store == "buffer"
        slots = ({t: k for k, t in enumerate(self.pack.textures)} if self.keep_intermediates
                 else texture_slots(self.pack.passes, self.pack.textures, staged))
        by_slot = {}
        for name, spec in self.pack.textures.items():
            slot = slots[name]
            if slot not in by_slot:
                if spec.get("size") in planner.SIZE_RULES:      # a classical pass's whole texture
                    tex = ctx.texture(self._rule_size(spec["size"]),
                                      WHOLE_FORMATS[spec["format"]], dtype="f4")
                    tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
                else:
                    dtype = "f2" if spec["format"] == "rgba16f" else "f4"
                    tex = ctx.texture(self._level_size(spec["level"]), 4, dtype=dtype)
                    # pooling and upsampling read through the bilinear filter (nn_common.glsl)
                    tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
                tex.repeat_x = tex.repeat_y = False
                by_slot[slot] = tex
            self._tensors[name] = by_slot[slot]
        self._textures = list(by_slot.values())     # each texture once
        self._out = ctx.texture((w, h), 1, dtype="f4")
        self._out.filter = (moderngl.NEAREST, moderngl.NEAREST)
        if self.backend == "compute" and self.pack.store == "buffer":
            # one staging buffer per output binding, as big as the largest output bound there
            need = {}
            for p in self.pack.passes:
                if "compute" not in p.shaders:
                    continue
                for b, name in enumerate(p.outputs):
                    need[b] = max(need.get(b, 0), self._texture_bytes(
                        self._out if name == "ao" else self._tensors[name]))
            self._staging = [ctx.buffer(reserve=need[b]) for b in sorted(need)]
        # fragment passes (every pass of a fragment pack; a compute pack's classical ones)
        self._fbos = [None if "compute" in p.shaders else
                      ctx.framebuffer([self._out if t == "ao" else self._tensors[t]
                                       for t in p.outputs]) for p in self.pack.passes]

    def _texture_bytes(self, t) -> int:
        return t.width * t.height * t.components * (2 if t.dtype == "f2" else 4)

    def intermediate_bytes(self) -> int:
        """Bytes of the intermediate tensors' textures (each shared one once) plus any staging
        buffers."""
        return sum(self._texture_bytes(t) for t in self._textures) + \
            sum(b.size for b in self._staging)

    @property
    def n_passes(self) -> int:
        """The network's passes (a prior model's classical prior passes not counted: they run
        only when no ``prior_tex`` is given)."""
        return sum(not p.classical for p in self.pack.passes)

    @property
    def network_passes_last_run(self) -> int:
        """The network's passes the last :meth:`run` drew or dispatched: :attr:`n_passes`, or
        with ``turns=2`` twice that and the mean pass (the copy between is a blit)."""
        return self.n_passes * self._last_turns + (self._last_turns == 2)

    # ------------------------------------------------------------------- run
    @property
    def prior(self) -> dict | None:
        """The classical AO prior spec this model takes (:mod:`deepao.engine.prior`), or None."""
        return self.pack.prior

    def run(self, depth_tex, normal_tex, radius: float, flip_y: bool = False,
            focal_px: float | None = None, footprint_exponent: float = FOOTPRINT_EXPONENT,
            prior_tex=None, fov_y: float | None = None, ortho_height: float | None = None,
            depth_offset: float = 0.0, turns: int = 1):
        """Run on host textures (R32F-like depth, RGB(A) normal); returns the R32F AO texture.

        A model with a classical prior (:attr:`prior`) renders it with the pack's own prior
        passes, which need the camera: its vertical field of view ``fov_y`` (degrees), or
        ``ortho_height`` (world units) for an orthographic view; or pass ``prior_tex``, that
        classical AO already rendered (R32F, the depth's size and layout: what
        :class:`~deepao.engine.ao_pass.AmbientOcclusion` does), and they are skipped.

        ``focal_px``: the focal length in pixels of these textures' image
        (``Camera.focal_px``); with it the network gets R scaled for its training focal length
        (:func:`~deepao.engine.footprint.net_radius`), without it R as given.
        ``depth_offset`` is added to every geometry depth the network reads (0 for a
        perspective view; an orthographic one's from
        :func:`~deepao.engine.footprint.ortho_depth_offset`). ``turns=2`` runs the network a
        second time on the view mirrored left to right (its normals' x negated, the same prior
        mirrored; ``u_mirror_x``) and returns the mean of the two AOs, the second mirrored back:
        the network's answer depends a little on how a view is turned, and the mean is more
        accurate than either (:meth:`deepao.training.model.DeepAO.forward`'s ``turns``, the
        reference; the network's cost twice). The result is owned by this object and
        overwritten by the next call.
        """
        ctx = self.ctx
        if not radius > 0 or not np.isfinite(radius):
            raise InputError(f"radius must be a finite number > 0, got {radius}")
        check_turns(turns)
        world_radius = float(radius)
        radius = net_radius(radius, focal_px, self.pack.train_focal_px, footprint_exponent)
        w, h = depth_tex.size
        if tuple(normal_tex.size) != (w, h):
            raise InputError(f"normal texture is {normal_tex.size[0]}x{normal_tex.size[1]}, "
                             f"depth texture {w}x{h}: they must match")
        textures.check_dtype(depth_tex, "depth", textures.LINEAR_DEPTH_DTYPES,
                             textures.LINEAR_DEPTH_HINT)
        textures.check_dtype(normal_tex, "normal", textures.NORMAL_DTYPES, textures.NORMAL_HINT)
        classical = any(p.classical for p in self.pack.passes)
        if self.prior is None and prior_tex is not None:
            raise InputError("prior_tex: this model takes no prior")
        check_given(self.prior, prior_tex is not None or classical,
                    "pass prior_tex, or run it through AmbientOcclusion, which renders the prior")
        if prior_tex is not None:
            if tuple(prior_tex.size) != (w, h):
                raise InputError(f"prior texture is {prior_tex.size[0]}x{prior_tex.size[1]}, "
                                 f"depth texture {w}x{h}: they must match")
            textures.check_dtype(prior_tex, "prior", textures.LINEAR_DEPTH_DTYPES,
                                 "an R32F/R16F classical AO texture")
        elif classical and ortho_height is None and not (fov_y is not None and 0 < fov_y < 180):
            raise InputError(f"this model renders its classical prior ({self.prior['method']} "
                             f"{self.prior['preset']}), which needs the camera: pass fov_y "
                             f"(degrees, in (0, 180)) or ortho_height, got fov_y={fov_y!r}")
        if ortho_height is not None and not (math.isfinite(ortho_height) and ortho_height > 0):
            raise InputError(f"ortho_height must be a finite number > 0, got {ortho_height!r}")
        if not math.isfinite(depth_offset):
            raise InputError(f"depth_offset must be finite, got {depth_offset!r}")
        make_current(ctx)
        ctx.disable(FIXED_FUNCTION_OFF)     # once a run: no pass of it enables them
        self._load_host_images(textures.loads_as_r32f_image(depth_tex) and
                                (prior_tex is None or textures.loads_as_r32f_image(prior_tex)))
        if self._size != (w, h):
            self._allocate(w, h)
        inputs = {"input:depth": depth_tex, "input:normal": normal_tex}
        if prior_tex is not None:
            inputs["prior"] = prior_tex
        if ortho_height is not None:
            tan_half, ortho_half = 0.0, 0.5 * float(ortho_height)
        else:
            tan_half = math.tan(math.radians(fov_y) / 2) if fov_y else None
            ortho_half = 0.0
        view = (w, h, world_radius, radius, flip_y, tan_half, ortho_half, depth_offset)
        self._run_passes(inputs, view, skip_classical=prior_tex is not None, mirror=False)
        self._last_turns = turns
        if turns == 1:
            return self._out
        # the second turn: the network on the mirror image (the prior as rendered above)
        t = self._turn_targets(w, h)
        # a framebuffer blit: exact for R32F (a copy into the texture itself is not, here)
        ctx.copy_framebuffer(t["first_fbo"], t["out_fbo"])
        self._run_passes(inputs, view, skip_classical=True, mirror=True)
        t["first"].use(0)
        self._out.use(1)
        t["fbo"].use()
        t["fbo"].viewport = (0, 0, w, h)
        t["vao"].render(moderngl.TRIANGLES, vertices=3)
        return t["mean"]

    def _turn_targets(self, w, h) -> dict:
        """The second turn's textures at this size (made on first need): a copy of the first
        turn's AO, the mean, and the mean pass (``glsl/nn_turns.glsl``)."""
        if self._turns is None:
            from deepao.engine.shader_source import program
            ctx = self.ctx
            first = ctx.texture((w, h), 1, dtype="f4")
            mean = ctx.texture((w, h), 1, dtype="f4")
            for tex in (first, mean):
                tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            prog = program(ctx, "nn_turns.glsl")
            prog["u_first"].value, prog["u_second"].value = 0, 1
            self._turns = {"first": first, "mean": mean, "out_fbo": ctx.framebuffer([self._out]),
                           "first_fbo": ctx.framebuffer([first]), "fbo": ctx.framebuffer([mean]),
                           "vao": ctx.vertex_array(prog, [])}
        return self._turns

    def _run_passes(self, inputs: dict, view: tuple, skip_classical: bool, mirror: bool):
        """Every pass of the pack once (a prior model's classical passes unless
        ``skip_classical``), the network on the mirror image where ``mirror``."""
        ctx = self.ctx
        w, h, world_radius, radius, flip_y, tan_half, ortho_half, depth_offset = view
        n = len(self.pack.passes)
        for k, p in enumerate(self.pack.passes):
            if p.classical and skip_classical:
                continue            # the host gave the prior, or the first turn rendered it
            if self._programs[k] is None:
                self._compile(k)
            shader, vao, ubo = self._programs[k], self._vaos[k], self._ubos[k]
            for unit, (uname, tex) in enumerate(p.samplers):
                (inputs[tex] if tex in inputs else self._tensors[tex]).use(unit)
            for uname, tex, binding in p.images or []:
                (inputs[tex] if tex in inputs else self._tensors[tex]).bind_to_image(
                    binding, read=True, write=False)
            for uname, level in p.sizes.items():
                if uname in shader:
                    shader[uname].value = self._rule_size(level)
            if p.has_input:
                r = world_radius * p.radius_scale if p.radius_scale is not None else radius
                for uname, val in (("u_image_size", (w, h)), ("u_radius", float(r)),
                                   ("u_flip_y", int(flip_y)), ("u_mirror_x", int(mirror)),
                                   ("u_tan_half_fov", tan_half),
                                   ("u_ortho_half_height", ortho_half), ("u_aspect", w / h),
                                   ("u_depth_offset", float(depth_offset))):
                    if uname in shader and val is not None:
                        shader[uname].value = val
            for uname, val in (p.uniforms or {}).items():
                if uname in shader:
                    shader[uname].value = float(val)
            if ubo is not None:
                ubo.bind_to_uniform_block(0)
            ow, oh = self._rule_size(p.dispatch)
            if "compute" in p.shaders:
                targets = [self._out if t == "ao" else self._tensors[t] for t in p.outputs]
                staged = self.pack.store == "buffer"
                for b, tex in enumerate(targets):
                    if staged:
                        self._staging[b].bind_to_storage_buffer(b)
                    else:
                        tex.bind_to_image(b, read=False, write=True)
                side = 8 * p.block
                shader.run((ow + side - 1) // side, (oh + side - 1) // side, 1)
                if staged:
                    # the copies read what the dispatch stored; texture uploads are ordered
                    # before later fetches and host reads
                    ctx.memory_barrier(moderngl.PIXEL_BUFFER_BARRIER_BIT)
                    for b, tex in enumerate(targets):
                        tex.write(self._staging[b])
                else:
                    # Between passes the next one fetches what this one stored; after the
                    # last, the host may sample, attach or read back the result.
                    ctx.memory_barrier(moderngl.ALL_BARRIER_BITS if k == n - 1 else
                                       moderngl.TEXTURE_FETCH_BARRIER_BIT
                                       | moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT)
            else:
                fbo = self._fbos[k]
                fbo.use()
                fbo.viewport = (0, 0, ow, oh)
                vao.render(moderngl.TRIANGLES, vertices=3)

    def read_tensor(self, tensor: str, group: int) -> np.ndarray:
        """An intermediate tensor group as H×W×4 float32 (debugging and parity tests)."""
        key = f"{tensor}:{group}"
        if key not in self._tensors:
            raise InputError(f"no intermediate tensor {key!r} (run the model first; tensors: "
                             f"{', '.join(self.pack.textures)})")
        t = self._tensors[key]
        if not self.keep_intermediates and \
                sum(u is t for u in self._tensors.values()) > 1:
            raise InputError(f"{key!r} shares its texture with other tensors (by lifetime), so "
                             "a run may overwrite it: create NeuralAO(..., "
                             "keep_intermediates=True) to read intermediates")
        dtype = np.float16 if self.fp16 else np.float32
        return np.frombuffer(t.read(), dtype).astype(np.float32).reshape(t.height, t.width, 4)

    def run_arrays(self, depth: np.ndarray, normal: np.ndarray, radius: float,
                   focal_px: float | None = None,
                   footprint_exponent: float = FOOTPRINT_EXPONENT,
                   prior: np.ndarray | None = None, fov_y: float | None = None,
                   ortho_height: float | None = None, depth_offset: float = 0.0,
                   turns: int = 1) -> np.ndarray:
        """Convenience for tests and the CLI: upload H×W depth and H×W×3 normal (row 0 at the
        top), read AO. A prior model takes its H×W ``prior``, or renders it (``fov_y`` or
        ``ortho_height``)."""
        depth = np.ascontiguousarray(depth, np.float32)
        normal = np.ascontiguousarray(normal, np.float32)
        if depth.ndim != 2 or normal.shape != depth.shape + (3,):
            raise InputError(f"depth must be H×W and normal H×W×3 of the same size, got "
                             f"{depth.shape} and {normal.shape}")
        h, w = depth.shape
        make_current(self.ctx)
        dt = self.ctx.texture((w, h), 1, depth.tobytes(), dtype="f4")
        nt = self.ctx.texture((w, h), 3, normal.tobytes(), dtype="f4")
        pt = None
        if prior is not None:
            prior = np.ascontiguousarray(prior, np.float32)
            if prior.shape != depth.shape:
                raise InputError(f"prior must be H×W like depth {depth.shape}, got {prior.shape}")
            pt = self.ctx.texture((w, h), 1, prior.tobytes(), dtype="f4")
        try:
            out = self.run(dt, nt, radius, focal_px=focal_px,
                           footprint_exponent=footprint_exponent, prior_tex=pt, fov_y=fov_y,
                           ortho_height=ortho_height, depth_offset=depth_offset, turns=turns)
            ao = np.frombuffer(out.read(), np.float32).reshape(h, w).copy()
        finally:
            dt.release()
            nt.release()
            if pt is not None:
                pt.release()
        return ao

    # --------------------------------------------------------------- release
    def _release_targets(self):
        if any(self._fbos):
            release_framebuffers(self.ctx, *[f for f in self._fbos if f is not None])
        self._fbos = []
        for t in self._textures:
            t.release()
        self._tensors, self._textures = {}, []
        if self._turns is not None:
            t = self._turns
            release_framebuffers(self.ctx, t["out_fbo"], t["first_fbo"], t["fbo"])
            for o in (t["vao"], t["first"], t["mean"]):
                o.release()
            self._turns = None
        if self._out is not None:
            self._out.release()
            self._out = None
        for b in self._staging:
            b.release()
        self._staging = []
        self._size = None

    def release(self):
        make_current(self.ctx)
        self._release_targets()
        other = [] if self._other is None or callable(self._other[0]) else \
            self._other[1] + self._other[2] + self._other[3]
        for o in self._vaos + self._ubos + self._programs + other:
            if o is not None:
                o.release()
        self._programs, self._vaos, self._ubos = [], [], []
        self._other = None
