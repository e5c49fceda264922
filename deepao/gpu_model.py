"""``deepao bench inference --gpu-model``: what a frame should cost on a GPU, from a roofline.

Per pass: FLOPs, bytes read and written, arithmetic intensity (FLOP/byte), and a predicted time

    t_pass = max(FLOPs / peak_FLOPs, bytes / bandwidth)          (a roofline; summed over passes)

on stated GPUs. It is a model, not a measurement: launch overhead, occupancy and cache
behaviour beyond what is stated are left out.

* The network's passes are the planner's own (fused, split to default limits): FLOPs count the
  multiply-adds of every conv (and fused head) on padded channel lanes — what the generated
  direct-kernel code (the default) executes; Winograd's 3×3 convs do 16/36 of those products;
  bytes count each input texel once (a conv's 3×3 neighbourhood and a pooled or upsampled read
  come from the cache) and each output texel once, at 16 bytes a texel (8 with
  fp16 storage), 4 for the host's depth and the prior, 12 for normals.
* The classical passes are counted from their shaders' loops (``glsl/ao_*.glsl`` with the
  preset's sizes): every tap reads a depth texel; ``bytes`` counts two bounds, every tap from
  DRAM (``worst``: large radii in pixels, no reuse between neighbours) and every texel once
  (``best``); FLOPs per tap are estimates of each loop body, stated in ``TAP_FLOPS``. A pass
  that a denoise reads writes 8 bytes a pixel (AO and depth, RG32F), the others 4.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from deepao.engine.ao_settings import PRESETS, AOSettings, classical_passes
from deepao.engine.inference import plan as planner
from deepao.engine.inference.reference import padded_size

# name -> (fp32 FLOP/s, DRAM bytes/s), from the vendors' spec sheets
GPUS = {"RTX 2060": (6.45e12, 336e9), "H100 PCIe": (51.2e12, 2.0e12)}
# estimated FLOPs of one loop iteration (a tap) of each classical shader, and per pixel outside
# the loops (setup, normal, output): view-position reconstruction ~8, vector maths ~6-10,
# horizon or occlusion test ~4-8, falloff ~4
TAP_FLOPS = {"gtao": 24, "hbao": 22, "ssao": 26, "crytek": 20, "vbao": 40, "denoise": 10}
PIXEL_FLOPS = {"gtao": 60, "hbao": 40, "ssao": 30, "crytek": 20, "vbao": 80, "denoise": 6}


@dataclass
class PassCost:
    name: str
    flops: float
    bytes_read: float
    bytes_written: float
    bytes_worst: float | None = None       # classical: every tap from DRAM

    @property
    def intensity(self) -> float:
        return self.flops / max(self.bytes_read + self.bytes_written, 1.0)

    def ms(self, gpu: str, worst: bool = False) -> float:
        peak, bw = GPUS[gpu]
        b = (self.bytes_worst if worst and self.bytes_worst else self.bytes_read) \
            + self.bytes_written
        return 1e3 * max(self.flops / peak, b / bw)


def network_costs(frozen, width: int, height: int, fp16: bool = False) -> list[PassCost]:
    g = frozen.graph
    hp, wp = padded_size(height, width, g.multiple)
    texel = 8 if fp16 else 16
    passes = planner.split(planner.fused_plan(frozen), g, planner.Limits())

    def px(level):
        return (hp >> level) * (wp >> level)

    out = []
    for p in passes:
        level_px = px(p.level)
        read = 0.0
        in_groups = 0
        sources = [(s, planner._groups_used(s, g0, p.in_groups)) for s, g0 in p._starts()]
        sources += [(s, s.groups) for s in p.head_extra or []]
        for s, groups in sources:
            if groups == 0:
                continue
            if s.kind == "input":
                read += level_px * (4 + 12)          # depth + normal, one texel each
            elif s.kind == "prior":
                read += level_px * 4
            else:
                read += px(g.tensor(s.tensor).level) * groups * texel
            in_groups += groups
        flops = 0.0
        if p.conv is not None:
            cout = 4 * len(p.out_groups) if p.output != "ao" else 4 * max(1, len(p.out_groups))
            flops += 2.0 * level_px * p.conv.taps * 4 * in_groups * cout
        if p.head is not None:
            flops += 2.0 * level_px * p.head.params["cin"]
        written = level_px * (4 if p.output == "ao" else len(p.out_groups) * texel)
        out.append(PassCost(p.name, flops, read, written))
    return out


def classical_costs(method: str, preset: str, width: int, height: int,
                    denoise: bool = True, denoise_filter: str = "5x5",
                    steps: int | None = None, denoise_normals: int = 0,
                    denoise_radius: int = 2) -> list[PassCost]:
    n = width * height
    # the method's own passes: the preset's sizes, with a prior's own step count (spec "steps"),
    # and what each pass writes (ClassicalPass.components: AO; (AO, depth) for a denoise to
    # read; (AO, depth, normal) for a denoise that weighs normals), 4 bytes a channel
    passes = classical_passes(AOSettings(method=method, preset=preset, steps=steps,
                                         denoise=denoise, denoise_filter=denoise_filter,
                                         denoise_normals=denoise_normals,
                                         denoise_radius=denoise_radius))
    sizes = passes[0].defines
    taps = {"gtao": lambda s: s["SLICES"] * 2 * s["STEPS"],
            "vbao": lambda s: s["SLICES"] * 2 * s["STEPS"],
            "hbao": lambda s: s["DIRECTIONS"] * s["STEPS"],
            "ssao": lambda s: s["SAMPLES"], "crytek": lambda s: s["SAMPLES"]}[method](sizes)
    flops = n * (PIXEL_FLOPS[method] + taps * TAP_FLOPS[method])
    best = n * (4 + 12)                       # each depth and normal texel once
    worst = n * (taps * 4 + 4 + 12)           # every tap a DRAM read
    label = f"{method} {preset}" + ("" if steps is None else f", {steps} steps")
    written = [n * 4 * cp.components for cp in passes]
    # a normal weight: an octahedral decode (~12 FLOPs) and a dot with squarings per tap
    nw = 0 if not denoise_normals else 17 + int(denoise_normals).bit_length()
    out = [PassCost(label, flops, best, written[0], worst)]
    # each denoise reads the pass before it, its taps from the cache (no worst-case bound):
    # a 5×5 neighbourhood, or two passes of 2r + 1 taps (x, then y over the x pass's output)
    for k, cp in enumerate(passes[1:], 1):
        name = f"{method} denoise" + ("" if cp.tag == "denoise" else f" {cp.tag[-1]}")
        per_tap = TAP_FLOPS["denoise"] + nw
        line = 2 * denoise_radius + 1
        out.append(PassCost(name, n * (PIXEL_FLOPS["denoise"] + (25 if cp.tag == "denoise"
                                                                 else line) * per_tap),
                            written[k - 1], written[k]))
    return out


def prior_costs(spec: dict, width: int, height: int) -> list[PassCost]:
    """A prior model's prior passes: the classical method at the image size, or for a
    half-resolution prior at ⌈W/2⌉×⌈H/2⌉ between the 2×2 downsample (reads 4 depth and 1
    normal texel, writes a depth and an RGBA32F normal per half-size pixel) and the depth-aware
    upsample (reads the depth, 4 AO + 4 depth taps from the cache, writes the prior)."""
    half = spec.get("resolution", 1.0) != 1.0
    hw, hh = ((width + 1) // 2, (height + 1) // 2) if half else (width, height)
    passes = classical_costs(spec["method"], spec["preset"], hw, hh, spec.get("denoise", True),
                             spec.get("denoise_filter", "5x5"), spec.get("steps"),
                             spec.get("denoise_normals", 0), spec.get("denoise_radius", 2))
    if not half:
        return passes
    lo, n = hw * hh, width * height
    return [PassCost("prior downsample", lo * 8, lo * (4 * 4 + 12), lo * (4 + 16))] + \
        [dataclasses.replace(c, name=f"{c.name} (half res)") for c in passes] + \
        [PassCost("prior upsample", n * 40, n * 4 + lo * 8, n * 4)]


def turn_costs(width: int, height: int) -> list[PassCost]:
    """What two turns (``AOSettings.turns = 2``) add besides the network's passes again: the
    first AO's copy (a framebuffer blit, R32F) and the mean pass (``glsl/nn_turns.glsl``:
    two R32F reads, an add and a multiply)."""
    n = width * height
    return [PassCost("first turn's AO copy (blit)", 0.0, 4 * n, 4 * n),
            PassCost("mean of the turns", 2.0 * n, 8 * n, 4 * n)]


def frame_costs(frozen, width: int, height: int, name: str = "deepao (shipped)",
                more: tuple = ()) -> dict:
    """Every method's frame: the model ``frozen`` (its prior's passes + the network) under
    ``name``, each of ``more`` ((name, frozen) pairs: e.g. the other shipped preset), each of
    those with two turns (the prior once, the network twice, a copy and the mean: ``name, 2
    turns``), and each classical method and preset."""
    frames = {}
    for label, model in ((name, frozen),) + tuple(more):
        prior = model.graph.prior_spec
        net = network_costs(model, width, height)
        first = prior_costs(prior, width, height) if prior is not None else []
        frames[label] = first + net
        frames[f"{label}, 2 turns"] = first + net + \
            [dataclasses.replace(c, name=f"{c.name} (turn 2)") for c in net] + \
            turn_costs(width, height)
    for method, presets in PRESETS.items():
        for preset in presets:
            frames[f"{method} {preset}"] = classical_costs(method, preset, width, height)
    return frames


def format_gpu_model(frozen, width: int = 1920, height: int = 1080,
                     name: str = "deepao (shipped)", more: tuple = ()) -> str:
    frames = frame_costs(frozen, width, height, name, more)
    gpus = list(GPUS)
    lines = [f"GPU cost model at {width}x{height} (a roofline, not a measurement): "
             "t = Σ_passes max(FLOPs / peak, bytes / bandwidth)",
             "GPUs: " + "; ".join(f"{k}: {p / 1e12:.2f} TFLOP/s fp32, {b / 1e9:.0f} GB/s"
                                  for k, (p, b) in GPUS.items()), "",
             "| frame | pass | GFLOP | MB read | MB written | FLOP/byte | "
             + " | ".join(f"{g} ms" for g in gpus) + " |",
             "|---|---|---|---|---|---|" + "---|" * len(gpus)]
    for frame, passes in frames.items():
        for p in passes:
            rd = f"{p.bytes_read / 1e6:.1f}" + (f"–{p.bytes_worst / 1e6:.1f}"
                                                 if p.bytes_worst else "")
            ms = " | ".join(f"{p.ms(g):.3f}" + (f"–{p.ms(g, True):.3f}" if p.bytes_worst else "")
                            for g in gpus)
            lines.append(f"| {frame} | {p.name} | {p.flops / 1e9:.2f} | {rd} | "
                         f"{p.bytes_written / 1e6:.1f} | {p.intensity:.1f} | {ms} |")
        tot = " | ".join(
            f"**{sum(p.ms(g) for p in passes):.3f}**"
            + (f"–{sum(p.ms(g, True) for p in passes):.3f}"
               if any(p.bytes_worst for p in passes) else "") for g in gpus)
        lines.append(f"| **{frame}** | **{len(passes)} passes** | "
                     f"{sum(p.flops for p in passes) / 1e9:.2f} | | | | {tot} |")
    lines += ["", "Ranges: classical taps from cache (each texel once) – every tap from DRAM. "
              "Network bytes: each input and output texel once (16 B a texel, fp32). Network "
              "FLOPs: the direct kernel's multiply-adds (the default); Winograd F(2x2, 3x3), an "
              "option, does 16 of every 36 of a 3x3 conv's products (plus its transforms), so "
              "its compute bound is lower and its bytes the same."]
    return "\n".join(lines)
