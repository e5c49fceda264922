"""Pass planning: fusion rules over the frozen graph, and limits-driven splitting.

Rules (fused plan):

* a conv's input parts are read inside the conv pass: the ``input`` features are computed from
  the depth/normal textures (a ``prior`` is read from the host's prior texture), an
  ``avgpool2`` part averages four texels of the finer tensor, an ``upsample2`` part
  interpolates the coarser tensor, a ``concat`` is just its parts;
* the bottleneck's upsample of a pooled tensor reads both inside the consumer;
* a ``leaky_relu`` whose only producer is a conv is applied in that conv's pass;
* ``conv1x1`` → ``sigmoid``/``clamp01`` → ``output`` after a conv pass is fused into it, which
  then writes the final AO at image size (a head over concat(that conv, prior) reads the prior
  there too).

So only conv outputs are materialised: one pass per conv, i.e. two per U-Net level.
The unfused plan runs one pass per op (conv, activation, pool, upsample, head, sigmoid, mask).

Splitting: a pass is split when it would write more output groups than ``max_outputs``
(draw buffers / image units), read more textures than ``max_textures``, or need more weight
``mat4``s than fit in one uniform block. Input chunks accumulate through a partial-sum tensor.
"""

from __future__ import annotations

from dataclasses import dataclass

from deepao.engine.format import FrozenModel
from deepao.engine.graph import Graph


@dataclass
class PassInput:
    """One input of a network pass: what it reads (a materialised tensor, or the host's input
    or prior texture) and how (directly, pooled, upsampled, or upsampled then pooled)."""
    kind: str           # "input" | "prior" | "direct" | "pool" | "upsample" | "up_pool"
    tensor: str         # materialised tensor read ("" for input)
    groups: int
    level: int          # level of the value *as consumed*


@dataclass
class Limits:
    max_outputs: int = 8
    max_textures: int = 16
    max_ubo_bytes: int = 65536


@dataclass
class Pass:
    """One pass of the network, from planning to the runtime: the planner fills the first
    group of fields, :func:`~deepao.engine.inference.codegen.generate` returns a copy with the
    program's fields, a pack stores the program's fields and the runtime runs them. A pass
    loaded from a pack folder carries only what the pack stores (its planning fields are empty:
    ``sources == []``, ``conv is None``)."""
    # ---- planned (what the pass computes)
    name: str
    level: int
    sources: list                     # list[PassInput], in input-group order
    output: str                       # materialised tensor name, or "ao"
    out_groups: list                  # output group indices this pass writes
    conv: object = None               # graph Op or None (copy pass)
    in_groups: list | None = None     # input group indices used (None = all)
    partial_in: str | None = None     # partial-sum tensor added to the accumulator
    bias: bool = True
    act: float | None = None          # leaky slope, applied at the end
    squash: str | None = None         # "sigmoid" | "clamp01", applied last
    head: object = None               # fused conv1x1 Op (implies 1 output channel)
    mask: bool = False                # write AO = 1 on background, crop to image size
    crop: bool = False                # dispatch over the image size (final pass)
    head_extra: list | None = None    # fused head: sources after this pass's own output
    # ---- generated (the program: what a pack stores and the runtime binds)
    shaders: dict | None = None       # stage -> source text (in memory) / file name (on disk)
    samplers: list | None = None      # [[uniform, texture]] in unit order: "input:depth",
    #                                   "input:normal", "input:prior" or "tensor:group"
    sizes: dict | None = None         # size uniform -> level | "image" | "half"
    weights: list | None = None       # [offset, nbytes] in the pack's blob; None = literals
    has_input: bool = False           # reads the host inputs (u_image_size, u_radius, …)
    block: int = 1                    # compute: output pixels per invocation side
    images: list | None = None        # compute: [[uniform, texture, binding]] read-only image
    #                                   units read with imageLoad (``reads="image"``)
    mat4s: list | None = None         # ubo weights: [(op output, tap, out group, in group)]
    biases: list | None = None        # ubo weights: [(op output, out group)]
    # ---- classical passes (a prior model's prior, :func:`pack.prior_passes`) only
    uniforms: dict | None = None      # constant uniforms: {name: number}
    radius_scale: float | None = None  # u_radius = R (as given) × this, not the footprint rule
    half: bool = False                # covers the half size ⌈W/2⌉×⌈H/2⌉ (a half-res prior)

    @property
    def outputs(self) -> list:
        """The textures this pass writes, in image-binding / draw-buffer order: "ao", the
        groups of a tensor, or (``out_groups`` None: a classical pass) whole textures (one, or
        a list of them)."""
        if self.output == "ao":
            return ["ao"]
        if self.out_groups is None:
            return list(self.output) if isinstance(self.output, (list, tuple)) else [self.output]
        return [tensor_texture(self.output, g) for g in self.out_groups]

    @property
    def classical(self) -> bool:
        """A classical AO pass (a fragment pass with its own constant uniforms)."""
        return self.uniforms is not None

    @property
    def dispatch(self):
        """The size the pass covers: its level, ``"image"`` (the final, cropped pass) or
        ``"half"`` (⌈W/2⌉×⌈H/2⌉: a half-resolution prior's passes)."""
        return "half" if self.half else "image" if self.crop else self.level

    @property
    def texture_units(self) -> int:
        """Texture units the pass samples (host inputs, tensor groups, partial sums, mask)."""
        used = self.used_sources() + list(self.head_extra or [])
        return sum(2 if s.kind == "input" else 1 if s.kind == "prior" else 0 for s in used) \
            + sum(_groups_used(s, g0, self.in_groups) for s, g0 in self._starts()
                  if s.kind not in HOST_SOURCES) \
            + (len(self.out_groups) if self.partial_in else 0) + (1 if self.mask else 0)

    def _starts(self):
        g0 = 0
        for s in self.sources:
            yield s, g0
            g0 += s.groups

    def used_sources(self):
        return [s for s, g0 in self._starts() if _groups_used(s, g0, self.in_groups)]


# whole-texture size rules of classical passes (a prior model's prior): the image's size, or
# half of it rounded up (⌈W/2⌉×⌈H/2⌉, a half-resolution prior)
SIZE_RULES = ("image", "half")
HOST_SOURCES = ("input", "prior")     # read from the host's textures, not a tensor


def tensor_texture(tensor: str, group: int) -> str:
    """The name of one group of an intermediate tensor as a pack texture ("tensor:group")."""
    return f"{tensor}:{group}"


def parse_texture(name: str) -> tuple[str, int]:
    """(tensor, group) of a pack texture name (the inverse of :func:`tensor_texture`)."""
    tensor, _, group = name.rpartition(":")
    return tensor, int(group)


def _groups_used(src, g0, in_groups):
    if in_groups is None:
        return src.groups
    return sum(1 for g in range(g0, g0 + src.groups) if g in in_groups)


def _source_of(graph: Graph, name: str, materialised: set) -> PassInput:
    t = graph.tensor(name)
    op = graph.producer(name)
    if op.kind in HOST_SOURCES and name not in materialised:
        return PassInput(op.kind, "", 1, t.level)
    if name in materialised:
        return PassInput("direct", name, t.groups, t.level)
    if op.kind == "avgpool2" and op.inputs[0] in materialised:
        return PassInput("pool", op.inputs[0], t.groups, t.level)
    if op.kind == "upsample2" and op.inputs[0] in materialised:
        return PassInput("upsample", op.inputs[0], t.groups, t.level)
    if op.kind == "upsample2":
        inner = graph.producer(op.inputs[0])
        if inner.kind == "avgpool2" and inner.inputs[0] in materialised:
            # the bottleneck: upsample of a pooled tensor, both read inside the consumer
            return PassInput("up_pool", inner.inputs[0], t.groups, t.level)
    raise ValueError(f"tensor {name!r} ({op.kind}) is neither materialised nor fusable")


def fused_plan(model: FrozenModel) -> list:
    g = model.graph
    passes = []
    materialised: set = set()
    ops = g.ops
    fused_into: set = set()
    i = 0
    while i < len(ops):
        op = ops[i]
        if op.kind in ("conv3x3", "conv1x1") and op.output not in fused_into:
            srcs = [_source_of(g, p, materialised) for inp in op.inputs for p in g.parts(inp)]
            out_name, act = op.output, None
            cons = g.consumers(op.output)
            if len(cons) == 1 and cons[0].kind == "leaky_relu":
                act = cons[0].params["slope"]
                out_name = cons[0].output
            p = Pass(f"conv_{op.output}", g.tensor(op.output).level, srcs, out_name,
                     list(range(g.tensor(op.output).groups)), conv=op, act=act)
            nxt = g.consumers(out_name)
            extra = None
            if len(nxt) == 1 and nxt[0].kind == "concat" and nxt[0].inputs[0] == out_name \
                    and all(g.producer(i).kind == "prior" for i in nxt[0].inputs[1:]):
                # a head over concat(this conv, prior): the prior is read in the head
                extra = [_source_of(g, i, materialised) for i in nxt[0].inputs[1:]]
                nxt = g.consumers(nxt[0].output)
            if len(nxt) == 1 and nxt[0].kind == "conv1x1":
                head = nxt[0]
                sig = g.consumers(head.output)
                outp = g.consumers(sig[0].output) if len(sig) == 1 and \
                    sig[0].kind in ("sigmoid", "clamp01") else []
                if outp and outp[0].kind == "output":
                    p.head, p.squash, p.mask, p.crop, p.output = head, sig[0].kind, True, True, "ao"
                    p.head_extra = extra
                    fused_into.add(head.output)
            passes.append(p)
            materialised.add(out_name)
        i += 1
    if passes and passes[-1].output != "ao":
        raise ValueError("graph's head (conv1x1 → sigmoid|clamp01 → output) could not be fused")
    return passes


def unfused_plan(model: FrozenModel) -> list:
    g = model.graph
    passes = []
    materialised: set = set()
    for op in g.ops:
        t = g.tensor(op.output)
        if op.kind in HOST_SOURCES:
            passes.append(Pass(op.kind, 0, [PassInput(op.kind, "", 1, 0)], op.output, [0]))
        elif op.kind in ("conv3x3", "conv1x1"):
            srcs = [PassInput("direct", p, g.tensor(p).groups, t.level)
                    for inp in op.inputs for p in g.parts(inp)]
            passes.append(Pass(f"conv_{op.output}", t.level, srcs, op.output,
                               list(range(t.groups)), conv=op))
        elif op.kind == "leaky_relu":
            passes.append(Pass(f"act_{op.output}", t.level,
                               [PassInput("direct", op.inputs[0], t.groups, t.level)], op.output,
                               list(range(t.groups)), act=op.params["slope"]))
        elif op.kind == "avgpool2":
            passes.append(Pass(f"pool_{op.output}", t.level,
                               [PassInput("pool", op.inputs[0], t.groups, t.level)], op.output,
                               list(range(t.groups))))
        elif op.kind == "upsample2":
            passes.append(Pass(f"up_{op.output}", t.level,
                               [PassInput("upsample", op.inputs[0], t.groups, t.level)], op.output,
                               list(range(t.groups))))
        elif op.kind in ("sigmoid", "clamp01"):
            passes.append(Pass(f"{op.kind}_{op.output}", t.level,
                               [PassInput("direct", op.inputs[0], t.groups, t.level)], op.output,
                               list(range(t.groups)), squash=op.kind))
        elif op.kind == "output":
            passes.append(Pass("output", 0, [PassInput("direct", op.inputs[0], 1, 0)], "ao", [0],
                               mask=True, crop=True))
        elif op.kind == "concat":
            continue
        materialised.add(op.output)
    return passes


def _mat4s(p: Pass, graph: Graph) -> int:
    if p.conv is None:
        return 0
    taps = p.conv.taps
    n_in = len(p.in_groups) if p.in_groups is not None else sum(s.groups for s in p.sources)
    return taps * len(p.out_groups) * n_in


def split(passes: list, graph: Graph, limits: Limits) -> list:
    """Split passes that exceed ``limits`` (outputs, textures, uniform-block size)."""
    out = []
    max_mat4 = max(1, (limits.max_ubo_bytes - 16 * 64) // 64)
    for p in passes:
        if p.head is not None or p.crop:
            out.append(p)  # single output group; inputs checked below
            if p.texture_units > limits.max_textures or _mat4s(p, graph) > max_mat4:
                raise ValueError(f"pass {p.name}: the fused head needs {p.texture_units} "
                                 f"textures / {_mat4s(p, graph)} mat4s, over this context's "
                                 "limits; use the unfused plan")
            continue
        og_chunks = [p.out_groups[i:i + limits.max_outputs]
                     for i in range(0, len(p.out_groups), limits.max_outputs)]
        for oc in og_chunks:
            # a copy pass reads exactly the groups it writes
            q = Pass(p.name + (f"_o{oc[0]}" if len(og_chunks) > 1 else ""), p.level, p.sources,
                     p.output, oc, p.conv, None if p.conv is not None else oc, None, p.bias,
                     p.act, p.squash)
            if p.conv is None or (q.texture_units <= limits.max_textures
                                  and _mat4s(q, graph) <= max_mat4):
                out.append(q)
                continue
            # split the input groups into chunks accumulated through a partial sum
            n_in = sum(s.groups for s in p.sources)
            taps = p.conv.taps
            per = max(1, min(limits.max_textures - len(oc) - 2,
                             max_mat4 // (taps * len(oc))))
            chunks = [list(range(i, min(i + per, n_in))) for i in range(0, n_in, per)]
            partial = None
            for k, ic in enumerate(chunks):
                last = k == len(chunks) - 1
                name = p.output if last else f"{p.output}__partial{k}_o{oc[0]}"
                out.append(Pass(f"{q.name}_i{k}", p.level, p.sources, name, oc, p.conv, ic,
                                partial, bias=(k == 0), act=p.act if last else None,
                                squash=p.squash if last else None))
                partial = name
    return out
