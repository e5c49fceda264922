"""Shader packs: the network as plain data any GL host can run (``deepao pack``).

A pack folder holds one GLSL file per pass (``#version`` included), ``weights.bin`` (all the
passes' uniform blocks, little-endian float32, each block starting on a 256-byte boundary:
``mat4 W[n]`` column-major then ``vec4 B[m]``, std140) and ``pack.json``, which lists in order
every pass with its shader file(s), the textures it samples (``input:depth``,
``input:normal`` or an intermediate) and writes, its size uniforms, its weight range and its
dispatch/draw size — plus the intermediate textures (format, level: size = padded / 2^level,
padded = input rounded up to ``multiple``), the normalisation, the format version and a
checksum. The Python runtime (:class:`~deepao.engine.inference.runtime.NeuralAO`) executes
exactly this description, in memory or loaded from a folder.

pack.json fields per pass: ``name``, ``shaders`` ({"compute": file} or {"vertex", "fragment"}),
``samplers`` ([uniform, texture] in unit order), ``images`` ([uniform, texture, binding]:
intermediate textures a compute pass reads with imageLoad, bound read-only with
``glBindImageTexture`` at that binding in their own format; empty unless the pack was built
with ``reads="image"``), ``outputs`` (textures in image-binding /
draw-buffer order), ``sizes`` ({uniform: level, "image" or "half"}), ``weights`` ([offset,
bytes] or null: the weights are literals in the code; else bind at uniform block binding 0),
``dispatch`` (level, "image" or "half": the size W×H to cover; "half" is ⌈W/2⌉×⌈H/2⌉ of the
image), ``block`` (compute: each invocation of
the 8×8 local size computes a block×block pixel block, so dispatch ⌈W / (8·block)⌉ ×
⌈H / (8·block)⌉ groups; fragment: one full-screen triangle into W×H, block 1).
Top-level ``store`` says how compute passes write their outputs: ``"image"`` — output k is
bound as image unit k (``glBindImageTexture``); ``"buffer"`` — output k is a shader storage
buffer at binding k holding the output texture row-major (RGBA32F: 16 bytes a texel; RGBA16F:
8; the R32F AO: 4), which the host copies into the texture after the dispatch
(``glMemoryBarrier(GL_PIXEL_BUFFER_BARRIER_BIT)``, then ``glTexSubImage2D`` from it bound as
``GL_PIXEL_UNPACK_BUFFER``); llvmpipe runs the whole chain ~25% faster that way.
Intermediate textures must be sampled with LINEAR filtering and CLAMP_TO_EDGE wrapping:
pooling and upsampling read through the bilinear filter. Inputs also need ``u_image_size``
(W, H), ``u_radius`` and ``u_flip_y`` (1 when row 0 is the bottom) where present; ``u_radius``
is the AO radius R scaled for the image's focal length as ``footprint`` says
(:mod:`deepao.engine.footprint`).

Self-contained (since version 4): a model with a classical prior carries it as ordinary passes at
the head of the list (:func:`prior_passes`): fragment passes (whatever the pack's target) that
add ``uniforms`` (their constant uniforms) and ``radius_scale`` (``u_radius`` = R as given ×
it), read ``u_tan_half_fov``, ``u_ortho_half_height`` and ``u_aspect`` from the host's camera
(``projection`` in pack.json: perspective or orthographic), and write the image-size
R32F texture ``prior`` (``textures``: ``"size": "image"``) that the network passes sample.
A half-resolution prior's passes also write half-size textures (``"size": "half"``, R32F, the
downsampled normals RGBA32F; sampled NEAREST like ``prior``). Since version 6 the pass a
denoise reads (``prior_raw``, a separable denoise's ``prior_denoise_x``) writes RG32F: (AO,
depth), so each denoise tap is one fetch; a prior whose denoise weighs normals (spec
``denoise_normals``) writes RGBA32F there: (AO, depth, the octahedral view-space normal). A
host that allocates each texture in its listed format needs nothing new. So a host runs one
list from depth and normals alone (``host_uniforms`` in pack.json).

Two turns (``AOSettings.turns = 2``; optional): ``turns`` in pack.json lists the steps (the
network passes again with ``u_mirror_x = 1``, then a mean pass, ``turns_mean.vert`` /
``turns_mean.frag`` in the folder) and the two R32F image-size textures they add
(:func:`turns_entry`). A host that runs one turn ignores it.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from deepao.engine.atomic import atomic_write_text
from deepao.engine.errors import InputError
from deepao.engine.footprint import FOOTPRINT_EXPONENT, ORTHO_FALLBACK_FOCAL_PX
from deepao.engine.format import FrozenModel

from . import codegen, plan as planner

PACK_VERSION = 6
# whole-texture formats of classical passes (pack.json "textures" with a "size" rule) -> channels
WHOLE_FORMATS = {"r32f": 1, "rg32f": 2, "rgba32f": 4}
FORMAT_OF_CHANNELS = {c: f for f, c in WHOLE_FORMATS.items()}
ALIGN = 256


@dataclass
class Pack:
    target: str
    fp16: bool
    multiple: int
    norm: dict
    textures: dict                # name -> {"level": L, "format": "rgba32f"|"rgba16f"}
    passes: list                  # [plan.Pass] with their programs (codegen.generate)
    blob: bytes = field(repr=False, default=b"")
    store: str = "image"          # compute outputs: "image" (imageStore) | "buffer" (SSBO + copy)
    train_focal_px: float | None = None   # training images' focal length (engine.footprint)
    prior: dict | None = None     # classical AO prior spec (engine.prior) the host renders


def _gather(model: FrozenModel, p: planner.Pass) -> np.ndarray | None:
    ops = {op.output: op for op in model.graph.ops}
    rows = [codegen.weight_mat4(model, ops[name], t, o, i) for name, t, o, i in p.mat4s]
    rows += [codegen.bias_vec4(model, ops[name], o)[None] for name, o in p.biases]
    return np.concatenate(rows).astype("<f4") if rows else None


def build_pack(model: FrozenModel, target: str, fused: bool = True, fp16: bool = False,
               limits: planner.Limits | None = None, weights: str = "literal",
               store: str = "image", kernel: str = "auto", reads: str = "texture",
               host_images: bool = False) -> Pack:
    """Plan, split and generate every pass; ``weights``: ``"literal"`` (in the shader code,
    the fast default) or ``"ubo"`` (uniform blocks from ``weights.bin``); ``store`` (compute):
    ``"image"`` (imageStore) or ``"buffer"`` (storage buffers the host copies into the
    textures, faster on llvmpipe; see :func:`codegen.generate`); ``kernel``: the compute 3×3
    convs' kernel variant (:data:`codegen.KERNELS`: direct, tile, winograd, lerp; ``"auto"``,
    the default: :func:`codegen.pick_kernel`, lerp with literal weights, else direct;
    :func:`codegen.check_kernel` checks it); ``reads`` (compute): ``"texture"`` (the
    default: GPUs read textures through their texture caches) or ``"image"`` (the unfiltered
    reads as imageLoad, faster on llvmpipe; :data:`codegen.READS`); ``host_images``
    (``reads="image"``): the host depth and prior loaded as R32F images too, for a runtime
    that knows its host textures' formats (:class:`~.runtime.NeuralAO`); packs written for
    other hosts keep them sampled, which any depth format allows."""
    if target != "compute":
        store = "image"     # fragment passes write their render targets
    codegen.check_reads(reads, target)
    kernel = codegen.check_kernel(kernel, target, weights)
    passes = planner.fused_plan(model) if fused else planner.unfused_plan(model)
    passes = planner.split(passes, model.graph, limits or planner.Limits())
    fmt = "rgba16f" if fp16 else "rgba32f"
    textures, out, blob = {}, [], bytearray()
    if model.graph.prior_spec is not None:
        out, prior_tex = prior_passes(model.graph.prior_spec)
        textures.update(prior_tex)
    for p in passes:
        p = codegen.generate(p, model, target, fp16, weights, store=store,
                             kernel=kernel, reads=reads, host_images=host_images)
        # the network reads the prior the pack's own prior passes rendered
        p.samplers = [[u, PRIOR if t == HOST_PRIOR else t] for u, t in p.samplers]
        p.images = [[u, PRIOR if t == HOST_PRIOR else t, b] for u, t, b in p.images]
        w = _gather(model, p)
        if w is not None:
            blob += b"\0" * ((-len(blob)) % ALIGN)
            p.weights = [len(blob), w.nbytes]
            blob += w.tobytes()
        for t in p.outputs:
            if t != "ao":
                textures[t] = {"level": p.level, "format": fmt}
        out.append(p)
    return Pack(target, fp16, model.graph.multiple, dict(model.graph.norm), textures, out,
                bytes(blob), store, model.train_focal_px, model.graph.prior_spec)


# a pass as pack.json lists it (the C host reads these fields); classical passes add
# CLASSICAL_FIELDS
PASS_FIELDS = ("name", "shaders", "samplers", "images", "outputs", "sizes", "weights",
               "dispatch", "has_input", "block")
CLASSICAL_FIELDS = ("uniforms", "radius_scale")
HOST_PRIOR = "input:prior"      # what a network pass samples for the prior (codegen)
PRIOR = "prior"                 # the texture the pack's prior passes write
PRIOR_HALF, PRIOR_HALF_DEPTH, PRIOR_HALF_NORMAL = "prior_half", "prior_half_depth", \
    "prior_half_normal"         # a half-resolution prior's textures (half size)


def prior_passes(spec: dict) -> tuple:
    """A prior model's classical prior as pack passes and the whole textures they write
    (pack.json ``textures`` entries: :func:`prior_textures`): the AO pass's own passes
    (:func:`~deepao.engine.ao_settings.classical_passes`: shader, defines, uniforms) as
    fragment passes — the method's pass into ``prior_raw`` and, for a denoised method, the
    depth-aware denoise into :data:`PRIOR` (else the first pass writes it), at image size; a
    separable denoise (spec ``denoise_filter: "separable"``) is two passes, ``prior_denoise_x``
    into a texture of that name, then ``prior_denoise_y`` into :data:`PRIOR`.
    A half-resolution prior (spec ``resolution: 0.5``) runs them at the half size
    (``"half"``: ⌈W/2⌉×⌈H/2⌉) on the inputs' 2×2 nearest-geometry downsample and upsamples the
    result depth-aware into :data:`PRIOR`: the chain the AO pass runs for it. A pass that a
    denoise reads writes (AO, depth) into an RG32F texture (``ClassicalPass.packed``)."""
    from deepao.engine import shader_source
    from deepao.engine.ao_settings import AOSettings, classical_passes
    from deepao.engine.prior import resolve, with_defaults

    s = AOSettings(**with_defaults(resolve(spec)))
    passes = classical_passes(s)
    if "SAMPLES" in passes[0].defines:
        raise InputError(f"prior {s.method}: packs carry gtao, hbao and vbao priors (this "
                         "method's kernel is a uniform array)")
    half = s.resolution != 1.0
    size = "half" if half else "image"

    def stages(name, defs):
        return {stage: shader_source.load_source(name, kind, defs).text
                for stage, kind in (("vertex", "VERTEX_SHADER"), ("fragment", "FRAGMENT_SHADER"))}

    def classical(name, shader, defs, samplers, output, sizes, uniforms, radius_scale=None,
                  on=size):
        return planner.Pass(name, 0, [], output, None, crop=True, shaders=stages(shader, defs),
                            samplers=samplers, sizes=sizes, has_input=True, uniforms=uniforms,
                            radius_scale=radius_scale, half=on == "half")
    depth, normal = "input:depth", "input:normal"
    out = []
    packed = {}         # targets holding (AO, depth[, normal]) -> their format (prior_textures)
    if half:
        out.append(classical("prior_downsample", "ao_downsample.glsl", {},
                             [["u_depth", depth], ["u_normal", normal]],
                             [PRIOR_HALF_DEPTH, PRIOR_HALF_NORMAL], {"u_src_size": "image"}, {}))
        depth, normal = PRIOR_HALF_DEPTH, PRIOR_HALF_NORMAL
    prev = None
    for k, cp in enumerate(passes):
        last = k == len(passes) - 1
        # a denoise reads the pass before it, its AO and depth (a separable one's y pass reads
        # its x pass)
        samplers = [["u_ao", prev]] if cp.denoise else [["u_depth", depth], ["u_normal", normal]]
        name = f"prior_{cp.tag}" if cp.denoise else f"prior_{s.method}"
        target = (PRIOR_HALF if half else PRIOR) if last else \
            "prior_raw" if not cp.denoise else name
        out.append(classical(name, cp.shader, cp.defines, samplers, target, {"u_size": size},
                             cp.uniforms, None if cp.denoise else float(cp.radius_scale)))
        if cp.packed:
            packed[target] = FORMAT_OF_CHANNELS[cp.components]
        prev = target
    if half:
        out.append(classical("prior_upsample", "ao_upsample.glsl", {},
                             [["u_ao", PRIOR_HALF], ["u_depth_lo", PRIOR_HALF_DEPTH],
                              ["u_depth", "input:depth"]], PRIOR, {"u_lo_size": "half"},
                             {"u_sharpness": float(s.denoise_sharpness)}, on="image"))
    return out, prior_textures(out, packed)


def prior_textures(passes: list, packed=None) -> dict:
    """The whole textures ``passes`` (:func:`prior_passes`) write: pack.json ``textures``
    entries (R32F; ``packed``, {target: format}, for those a denoise reads: RG32F (AO, depth),
    or RGBA32F (AO, depth, normal) for a denoise that weighs normals; the half-size normals
    RGBA32F; ``"size"``: their size rule)."""
    packed = packed or {}
    out = {}
    for p in passes:
        for t in p.outputs:
            fmt = "rgba32f" if t == PRIOR_HALF_NORMAL else packed.get(t, "r32f")
            out[t] = {"level": 0, "format": fmt, "size": p.dispatch}
    return out


# what the host sets in every pass whose program has the uniform (pack.json "host_uniforms")
HOST_UNIFORMS = {
    "u_image_size": "(W, H) of the input",
    "u_radius": "classical passes (with radius_scale): R * radius_scale, R as given; network "
                "passes: the footprint rule",
    "u_flip_y": "1 when row 0 of the inputs is the bottom, else 0",
    "u_mirror_x": "network passes: 0 (GL's default). Two turns (AOSettings.turns = 2): run the "
                  "network passes again with 1, not the classical ones, and average the two "
                  "AOs (pack.json \"turns\")",
    "u_tan_half_fov": "tan(fov_y / 2) of the camera (classical passes); 0 when orthographic",
    "u_ortho_half_height": "orthographic camera: half its view height in world units; 0 for a "
                           "perspective camera (classical passes)",
    "u_depth_offset": "network input passes: 0 for a perspective camera; orthographic: the "
                      "offset of \"projection\" in pack.json",
    "u_aspect": "W / H (classical passes)",
    "uniforms": "a pass's own constant uniforms, as listed (float)"}


# how a host passes its camera's projection (pack.json "projection"; engine/footprint.py)
PROJECTION_DOC = {
    "perspective": "u_tan_half_fov = tan(fov_y / 2), u_ortho_half_height = 0, u_depth_offset = 0;"
                   " u_radius of the network passes by the footprint rule",
    "orthographic": "u_ortho_half_height = ortho_height / 2 (world units), u_tan_half_fov = 0; "
                    "the network passes get u_radius = R as given and u_depth_offset = "
                    "max(z0 - median(d), z0 / 4 - min(d)) over the frame's geometry depths d, "
                    f"z0 = train_focal_px * ortho_height / H (train_focal_px null: "
                    f"{ORTHO_FALLBACK_FOCAL_PX:.4f}); "
                    "depth is linear view depth, > 0 for every surface"}


def _pass_entry(p: planner.Pass, files: dict) -> dict:
    d = {k: files if k == "shaders" else getattr(p, k) for k in PASS_FIELDS}
    d["images"] = d["images"] or []
    if p.classical:
        d.update({k: getattr(p, k) for k in CLASSICAL_FIELDS})
    return d


def _pass_from_entry(d: dict, shaders: dict) -> planner.Pass:
    """A pack.json pass as a :class:`~deepao.engine.inference.plan.Pass` (program fields
    only)."""
    outputs = d["outputs"]
    if outputs == ["ao"]:
        output, groups = "ao", [0]
    elif "uniforms" in d:                   # a classical pass: whole textures
        if not outputs or not all(isinstance(t, str) for t in outputs):
            raise InputError(f"pass {d['name']}: a classical pass writes whole textures, got "
                             f"{outputs!r}")
        output, groups = outputs[0] if len(outputs) == 1 else list(outputs), None
    else:
        try:
            parsed = [planner.parse_texture(t) for t in outputs]
        except ValueError:
            parsed = []
        if not parsed or len({t for t, _ in parsed}) != 1:
            raise InputError(f"pass {d['name']}: outputs {outputs!r}: expected [\"ao\"] or "
                             "groups of one tensor, as [\"tensor:0\", \"tensor:1\", …]")
        output, groups = parsed[0][0], [g for _, g in parsed]
    image = d["dispatch"] in planner.SIZE_RULES
    uniforms = d.get("uniforms")
    if uniforms is not None and not (isinstance(uniforms, dict) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in uniforms.values())):
        raise InputError(f"pass {d['name']}: 'uniforms' must map names to numbers")
    return planner.Pass(d["name"], 0 if image else d["dispatch"], [], output, groups,
                        crop=image, shaders=shaders, samplers=[list(s) for s in d["samplers"]],
                        images=_images(d),
                        sizes=d["sizes"], weights=d["weights"], has_input=d["has_input"],
                        block=d["block"], uniforms=uniforms, radius_scale=d.get("radius_scale"),
                        half=d["dispatch"] == "half")


def _images(d: dict) -> list:
    """A pack.json pass's ``images``, checked: [[uniform, texture, binding]]."""
    images = d.get("images")
    if not isinstance(images, list) or not all(
            isinstance(i, list) and len(i) == 3 and isinstance(i[0], str)
            and isinstance(i[1], str) and isinstance(i[2], int) and not isinstance(i[2], bool)
            and i[2] >= 0 for i in images):
        raise InputError(f"pass {d['name']}: 'images' must be a list of [uniform, texture, "
                         f"binding], got {images!r}")
    return [list(i) for i in images]


def _checksum(pack: Pack) -> str:
    h = hashlib.sha256(pack.blob)
    h.update(pack.store.encode())
    for p in pack.passes:
        for stage in sorted(p.shaders):
            h.update(p.shaders[stage].encode())
    return h.hexdigest()


# two turns (AOSettings.turns = 2) in a host: pack.json "turns" (turns_entry)
TURNS_STEPS = ("run every pass (the first turn; its AO in \"ao\")",
               "copy \"ao\" into \"first\" (a framebuffer blit: exact for R32F)",
               "run the passes without \"uniforms\" (the network's, not the classical prior's: "
               "its output is still in place) again with u_mirror_x = 1: the view mirrored left "
               "to right, its AO written back into \"ao\" in the host's layout",
               "draw \"mean\" (a fragment pass, a full-screen triangle, image size) into "
               "\"output\": the two turns' mean, the frame's AO")


def turns_entry() -> dict:
    """pack.json ``turns``: how a host runs two turns, with the mean pass's shaders
    (``glsl/nn_turns.glsl``, GL 3.1 feature set; ``sources``: their text, written beside the
    passes) and the two R32F image-size textures it adds (``first``, ``output``)."""
    from deepao.engine import shader_source
    files = {"vertex": "turns_mean.vert", "fragment": "turns_mean.frag"}
    return {"mirror_uniform": "u_mirror_x", "first": "ao_first", "output": "ao_mean",
            "textures": {t: {"format": "r32f", "size": "image"} for t in ("ao_first", "ao_mean")},
            "mean": {"shaders": files, "samplers": [["u_first", "ao_first"], ["u_second", "ao"]]},
            "steps": list(TURNS_STEPS),
            "sources": {stage: shader_source.load_source("nn_turns.glsl", kind).text
                        for stage, kind in (("vertex", "VERTEX_SHADER"),
                                            ("fragment", "FRAGMENT_SHADER"))}}


def save_pack(pack: Pack, folder) -> Path:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    ext = {"compute": "comp", "vertex": "vert", "fragment": "frag"}
    passes = []
    for i, p in enumerate(pack.passes):
        files = {}
        for stage, text in p.shaders.items():
            name = f"pass_{i:02d}_{p.name}.{ext[stage]}"
            atomic_write_text(folder / name, text)
            files[stage] = name
        passes.append(_pass_entry(p, files))
    (folder / "weights.bin").write_bytes(pack.blob)
    turns = turns_entry()
    for stage, text in turns.pop("sources").items():
        atomic_write_text(folder / turns["mean"]["shaders"][stage], text)
    doc = {"format": "deepao-pack", "version": PACK_VERSION, "target": pack.target,
           "fp16": pack.fp16, "store": pack.store, "multiple": pack.multiple,
           "norm": pack.norm,
           "inputs": {"depth": "r32f linear view depth, 0 = background",
                      "normal": "rgb(a)32f view-space normal"},
           "prior": pack.prior,
           "host_uniforms": HOST_UNIFORMS,
           "output": {"texture": "ao", "format": "r32f", "size": "image"},
           "textures": pack.textures,
           "weights": {"file": "weights.bin", "bytes": len(pack.blob),
                       "sha256": hashlib.sha256(pack.blob).hexdigest()},
           "footprint": {"train_focal_px": pack.train_focal_px,
                         "exponent": FOOTPRINT_EXPONENT,
                         "ortho_focal_px": pack.train_focal_px or ORTHO_FALLBACK_FOCAL_PX,
                         "rule": "u_radius = R * (f / train_focal_px)^exponent, f = H / "
                                 "(2 tan(fov_y / 2)) of the image the pack runs on; R as is "
                                 "when train_focal_px is null"},
           "projection": PROJECTION_DOC,
           "passes": passes, "turns": turns, "checksum": _checksum(pack)}
    atomic_write_text(folder / "pack.json", json.dumps(doc, indent=1))
    return folder / "pack.json"


def load_pack(folder) -> Pack:
    folder = Path(folder)
    f = folder / "pack.json"
    if not f.is_file():
        raise InputError(f"{folder}: no pack.json")
    try:
        doc = json.loads(f.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"{f}: not valid JSON ({exc.msg})") from None
    if doc.get("format") != "deepao-pack" or doc.get("version") != PACK_VERSION:
        raise InputError(f"{f}: pack format {doc.get('format')!r} version "
                         f"{doc.get('version')!r}; this runtime reads deepao-pack v{PACK_VERSION}")
    blob_file = folder / doc["weights"]["file"]
    if not blob_file.is_file():
        raise InputError(f"{f}: weights file {blob_file.name} is missing")
    blob = blob_file.read_bytes()
    if len(blob) != doc["weights"]["bytes"]:
        raise InputError(f"{blob_file}: {len(blob)} bytes, pack.json says "
                         f"{doc['weights']['bytes']}")
    passes = []
    for d in doc["passes"]:
        shaders = {}
        for stage, name in d["shaders"].items():
            sf = folder / name
            if not sf.is_file():
                raise InputError(f"{f}: shader file {name} of pass {d['name']} is missing")
            shaders[stage] = sf.read_text()
        if d["weights"] and d["weights"][0] + d["weights"][1] > len(blob):
            raise InputError(f"{f}: pass {d['name']} weights lie outside weights.bin")
        passes.append(_pass_from_entry(d, shaders))
    if doc.get("store") not in codegen.STORES:
        raise InputError(f"{f}: store {doc.get('store')!r}: expected one of "
                         f"{', '.join(codegen.STORES)}")
    focal = (doc.get("footprint") or {}).get("train_focal_px")
    if focal is not None and not (isinstance(focal, (int, float)) and focal > 0):
        raise InputError(f"{f}: footprint.train_focal_px must be a number > 0 or null, "
                         f"got {focal!r}")
    for name, spec in doc["textures"].items():
        if "size" in spec and spec.get("format") not in WHOLE_FORMATS:
            raise InputError(f"{f}: texture {name}: format {spec.get('format')!r}; whole-image "
                             f"textures are {', '.join(WHOLE_FORMATS)}")
    prior = doc.get("prior")
    if prior is not None:
        from deepao.engine.prior import resolve
        prior = resolve(prior, f"{f}: prior")
    pack = Pack(doc["target"], doc["fp16"], doc["multiple"], doc["norm"], doc["textures"],
                passes, blob, doc["store"], None if focal is None else float(focal), prior)
    if _checksum(pack) != doc["checksum"]:
        raise InputError(f"{f}: checksum mismatch (edited or corrupt pack)")
    return pack
