"""Renders a planned :class:`~deepao.engine.inference.plan.Pass` into GLSL source.

The scaffolding lives in ``glsl/nn_compute.glsl`` / ``glsl/nn_fragment.glsl`` (with the fetch
helpers of ``glsl/nn_common.glsl``); this module writes only what depends on the graph: the
declarations of the pass's textures, sizes, weight block and outputs, and its straight-line
body, in which every weight is a constant index into the pass's uniform block (mat4 per
(tap, out-group, in-group), so ``acc += W[k] * x``). Nothing here touches GL: the source can
be generated and inspected with no device (set ``DEEPAO_DUMP_SHADERS=DIR`` to dump it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from deepao.engine import shader_source
from deepao.model_export.format import FrozenModel

from .plan import Pass

@dataclass
class PassProgram:
    """Everything the runtime needs to run one pass."""
    name: str
    target: str
    source: object                   # shader_source.Source (compute) or (vs, fs) pair
    samplers: list                   # [(uniform, tensor, group)]; tensor "" = depth/normal
    outputs: list                    # [(tensor, group)] in output binding order
    mat4s: list                      # [(op_output, tap, out_group, in_group)] in W order
    biases: list                     # [(op_output, out_group)] in B order
    levels: dict                     # uniform name -> level (or "image")
    dispatch_level: int
    crop: bool
    has_input: bool
    defines: dict = field(default_factory=dict)


def _size_uniform(level) -> str:
    return f"u_size_{level}"


def generate(p: Pass, model: FrozenModel, target: str, fp16: bool = False) -> PassProgram:
    if target not in ("compute", "fragment"):
        raise ValueError(f"unknown target {target!r}")
    decl, body = [], []
    samplers, outputs, mat4s, biases = [], [], [], []
    levels = {"u_out_size": p.level if not p.crop else "image"}
    has_input = any(s.kind == "input" for s in p.sources) or p.mask
    # ---- sources: one fetch function per used input group
    fetchers = []   # (global input group index, function name)
    gi = 0
    for s in p.sources:
        for k in range(s.groups):
            use = p.in_groups is None or gi in p.in_groups
            if use:
                fname = f"f{gi}"
                size_u = _size_uniform(s.level)
                levels[size_u] = s.level
                if s.kind == "input":
                    body_f = f"return fetch_input(q, {size_u});"
                else:
                    tex = f"t_{s.tensor}_{k}"
                    if (tex, s.tensor, k) not in samplers:
                        samplers.append((tex, s.tensor, k))
                        decl.append(f"uniform sampler2D {tex};")
                    if s.kind == "direct":
                        body_f = f"return fetch_direct({tex}, q, {size_u});"
                    elif s.kind == "pool":
                        body_f = f"return fetch_pool({tex}, q, {size_u});"
                    else:
                        src_u = _size_uniform(s.level + 1)
                        levels[src_u] = s.level + 1
                        fn = "fetch_up" if s.kind == "upsample" else "fetch_up_pool"
                        body_f = f"return {fn}({tex}, q, {size_u}, {src_u});"
                decl.append(f"vec4 {fname}(ivec2 q) {{ {body_f} }}")
                fetchers.append((gi, fname))
            gi += 1
    if has_input:
        samplers = [("u_depth", "", "depth"), ("u_normal", "", "normal")] + samplers
    for u in sorted(levels):
        decl.insert(0, f"uniform ivec2 {u};")
    # ---- accumulate
    outs = p.out_groups
    if p.conv is not None:
        for o in outs:
            if p.bias:
                body.append(f"    vec4 acc{o} = B[{len(biases)}];")
                biases.append((p.conv.output, o))
            else:
                body.append(f"    vec4 acc{o} = vec4(0.0);")
            if p.partial_in:
                tex = f"t_{p.partial_in}_{o}"
                samplers.append((tex, p.partial_in, o))
                decl.append(f"uniform sampler2D {tex};")
                body.append(f"    acc{o} += texelFetch({tex}, p, 0);")
        body.append("    vec4 x;")
        if p.conv.kind == "conv1x1":
            for gi, fname in fetchers:
                body.append(f"    x = {fname}(p);")
                for o in outs:
                    body.append(f"    acc{o} += W[{len(mat4s)}] * x;")
                    mat4s.append((p.conv.output, 0, o, gi))
        else:
            # A loop over the 9 taps keeps the shader small: unrolled straight-line code made
            # llvmpipe's LLVM compile for minutes and ran no faster. Weights are indexed as
            # t * stride + constant.
            stride = len(fetchers) * len(outs)
            body.append("    for (int t = 0; t < 9; ++t) {")
            body.append("        ivec2 q = p + ivec2(t - 3 * (t / 3) - 1, t / 3 - 1);")
            k = 0
            for gi, fname in fetchers:
                body.append(f"        x = {fname}(q);")
                for o in outs:
                    body.append(f"        acc{o} += W[t * {stride} + {k}] * x;")
                    k += 1
            body.append("    }")
            for t in range(9):
                for gi, fname in fetchers:
                    for o in outs:
                        mat4s.append((p.conv.output, t, o, gi))
    else:
        if len(fetchers) != len(outs):
            raise ValueError(f"pass {p.name}: copy pass with {len(fetchers)} inputs, "
                             f"{len(outs)} outputs")
        for (gi, fname), o in zip(fetchers, outs):
            body.append(f"    vec4 acc{o} = {fname}(p);")
    if p.act is not None:
        for o in outs:
            body.append(f"    acc{o} = mix({float(p.act)!r} * acc{o}, acc{o}, "
                        f"vec4(greaterThanEqual(acc{o}, vec4(0.0))));")
    result = None
    if p.head is not None:
        body.append(f"    vec4 h = B[{len(biases)}];")
        biases.append((p.head.output, 0))
        for o in outs:
            body.append(f"    h += W[{len(mat4s)}] * acc{o};")
            mat4s.append((p.head.output, 0, 0, o))
        result = "h.x"
        if p.squash == "sigmoid":
            body.append("    float ao = 1.0 / (1.0 + exp(-h.x));")
            result = "ao"
        elif p.squash == "clamp01":
            body.append("    float ao = clamp(h.x, 0.0, 1.0);")
            result = "ao"
    elif p.squash == "sigmoid":
        for o in outs:
            body.append(f"    acc{o} = vec4(1.0) / (vec4(1.0) + exp(-acc{o}));")
    elif p.squash == "clamp01":
        for o in outs:
            body.append(f"    acc{o} = clamp(acc{o}, 0.0, 1.0);")
    if p.mask:
        v = result or f"acc{outs[0]}.x"
        body.append(f"    float ao_out = valid_depth(p) ? {v} : 1.0;")
        result = "ao_out"
    # ---- weights block
    if mat4s or biases:
        decl.append("layout(std140) uniform Weights {")
        if mat4s:
            decl.append(f"    mat4 W[{len(mat4s)}];")
        if biases:
            decl.append(f"    vec4 B[{len(biases)}];")
        decl.append("};")
    # ---- outputs
    fmt = "rgba16f" if fp16 else "rgba32f"
    if p.output == "ao":
        outputs.append(("ao", 0))
        if target == "compute":
            # the result goes to the host's layout (u_flip_y), like the inputs came from it
            decl.append("layout(r32f, binding = 0) writeonly uniform image2D o_0;")
            body.append(f"    imageStore(o_0, host_texel(p), vec4({result}, 0.0, 0.0, 1.0));")
        else:
            body.insert(0, "    p = host_texel(p);  // this fragment is a host-layout pixel")
            decl.append("out vec4 o_0;")
            body.append(f"    o_0 = vec4({result}, 0.0, 0.0, 1.0);")
    else:
        for k, o in enumerate(outs):
            outputs.append((p.output, o))
            v = f"fp16_saturate(acc{o})" if fp16 else f"acc{o}"
            if target == "compute":
                decl.append(f"layout({fmt}, binding = {k}) writeonly uniform image2D o_{k};")
                body.append(f"    imageStore(o_{k}, p, {v});")
            else:
                decl.append(f"out vec4 o_{k};")
                body.append(f"    o_{k} = {v};")
    defines = {}
    if has_input:
        norm = model.graph.norm
        defines.update(HAS_INPUT=True, DEPTH_CLAMP=float(norm["depth_clamp"]),
                       DEPTH_SCALE=float(norm["depth_scale"]))
    template = "nn_compute.glsl" if target == "compute" else "nn_fragment.glsl"
    text = shader_source.glsl_dir().joinpath(template).read_text()
    text = text.replace("//@generated declarations", "\n".join(decl))
    text = text.replace("//@generated body", "\n".join(body))
    name = f"{template[:-5]}:{p.name}"
    if target == "compute":
        src = shader_source.load_source(template, "COMPUTE_SHADER", defines, text=text)
    else:
        src = (shader_source.load_source(template, "VERTEX_SHADER", defines, text=text),
               shader_source.load_source(template, "FRAGMENT_SHADER", defines, text=text))
    return PassProgram(name, target, src, samplers, outputs, mat4s, biases, levels, p.level,
                       p.crop, has_input, defines)

