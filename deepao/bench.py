"""Benchmarks (``deepao bench gt``, ``inference`` and ``fma``): they print what they
measured and on which renderer; nothing here is asserted by tests.

* ``gt`` — end-to-end ray-traced AO throughput (ray generation included) and peak memory.
* ``inference`` — per backend and resolution: GL-timer ms after warm-up, wall ms with
  ``finish()``, dispatch/draw count, intermediate bytes, torch CPU time in the same run, and the
  achieved GFLOP/s.
* ``fma`` — the GL implementation's fp32 FMA ceiling (a shader of FMAs alone), beside the
  CPU's peak: what any generated kernel can reach at best on this renderer.
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import warnings
import time
from pathlib import Path

import numpy as np

from deepao.engine.atomic import atomic_write_text
from deepao.engine.context import create_context, info, make_current
from deepao.engine.errors import InputError


def gl_timer_ms(gl_ms: float | None, wall_ms: float) -> float | None:
    """The GL_TIME_ELAPSED reading, or None where the query saw under 1% of the wall time:
    llvmpipe's timer query covers compute dispatches only partly or not at all (it has read
    ~1 ns for a whole frame), and a timer that saw nothing measured nothing."""
    if gl_ms is None or gl_ms < 0.01 * wall_ms:
        return None
    return gl_ms


def network_flops(frozen, width: int, height: int) -> float:
    """Multiply-adds × 2 of the convolutions at this resolution (padded sizes)."""
    g = frozen.graph
    m = g.multiple
    hp, wp = height + (-height) % m, width + (-width) % m
    total = 0.0
    for op in g.ops:
        if op.kind in ("conv3x3", "conv1x1"):
            t = g.tensor(op.output)
            taps = op.taps
            px = (hp >> t.level) * (wp >> t.level)
            total += 2.0 * px * taps * op.params["cin"] * op.params["cout"]
    return total


# fp32 FLOP per cycle per core = 2 (an FMA) × fp32 lanes per FMA unit × FMA units, by
# microarchitecture (vendor, family, model from /proc/cpuinfo). AMD Zen 4 runs AVX-512 on two
# 256-bit FMA pipes (32, not 64); Intel Xeon Scalable parts with AVX-512 mostly have two 512-bit
# FMA units (64; some Silver/Bronze SKUs one: 32); client Ice/Tiger Lake one (32).
def fp32_flop_per_cycle(vendor: str, family: int, model: int, flags: set) -> tuple[int, str]:
    """(FLOP/cycle/core, the microarchitecture and FMA units assumed)."""
    if vendor == "AuthenticAMD":
        if family == 0x1A:
            return 64, "AMD Zen 5: 2 × 512-bit FMA"
        if family == 0x19:
            zen4 = 0x10 <= model <= 0x1F or 0x60 <= model <= 0x7F or 0xA0 <= model <= 0xAF
            return 32, ("AMD Zen 4: 2 × 256-bit FMA (AVX-512 in two halves)" if zen4
                        else "AMD Zen 3: 2 × 256-bit FMA")
        if family == 0x17:
            return (32, "AMD Zen 2: 2 × 256-bit FMA") if model >= 0x30 else \
                (16, "AMD Zen/Zen+: 2 × 128-bit FMA")
    if vendor == "GenuineIntel" and "avx512f" in flags:
        if family == 6 and model in (126, 140, 141, 167):     # Ice/Tiger/Rocket Lake client
            return 32, "Intel client AVX-512: 1 × 512-bit FMA"
        return 64, "Intel Xeon AVX-512: 2 × 512-bit FMA (1-unit SKUs: half)"
    if "fma" in flags:
        return 32, "AVX2: 2 × 256-bit FMA"
    return 8, "SSE: 2 × 128-bit mul+add, no FMA"


def cpu_peak_gflops() -> tuple[float, str]:
    """The single-precision peak: cores × GHz × FLOP/cycle, with the formula and the
    microarchitecture assumed (:func:`fp32_flop_per_cycle`)."""
    cores = os.cpu_count() or 1
    ghz, flags, vendor, family, model = 2.0, set(), "", 0, 0
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        lines = []

    def field(name):
        return next((ln.split(":", 1)[1].strip() for ln in lines
                     if ln.split(":")[0].strip() == name), "")

    mhz = [float(ln.split(":")[1]) for ln in lines if ln.startswith("cpu MHz")]
    if mhz:
        ghz = max(mhz) / 1000
    flags = set(field("flags").split())
    vendor = field("vendor_id")
    family = int(field("cpu family") or 0)
    model = int(field("model") or 0)
    per, arch = fp32_flop_per_cycle(vendor, family, model, flags)
    return cores * ghz * per, (f"{cores} cores × {ghz:.2f} GHz × {per} FLOP/cycle "
                               f"({field('model name') or 'unknown CPU'}; {arch})")


FMA_CHAINS = 8          # glsl/bench_fma.glsl: independent vec4 fma chains an invocation
FMA_MULTIPLIER = 0.999  # its u_m: each chain's a ← a·m + 0.5 stays finite at any depth


def bench_fma(invocations: int = 65536, iterations: int = 4096, repeats: int = 5) -> dict:
    """The GL implementation's fp32 FMA ceiling: ``glsl/bench_fma.glsl`` (8 vec4 fma chains
    an invocation, ``iterations`` deep, one store) dispatched over ``invocations``; the best
    of ``repeats`` timed dispatches (each with finish()), beside the CPU's peak. What a kernel
    of multiply-adds can reach at best on this renderer (on llvmpipe: its vector width and
    threads)."""
    from deepao.engine.shader_source import compute, forget

    for name, v in (("invocations", invocations), ("iterations", iterations),
                    ("repeats", repeats)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise InputError(f"--{name} must be an integer >= 1, got {v!r}")
    groups = -(-invocations // 64)
    ctx = create_context(require=430)
    try:
        prog = compute(ctx, "bench_fma.glsl", {"ITERATIONS": int(iterations)})
        prog["u_m"] = FMA_MULTIPLIER
        buf = ctx.buffer(reserve=groups * 64 * 16)
        buf.bind_to_storage_buffer(0)
        prog.run(groups)                    # warm-up: JIT and first dispatch
        ctx.finish()
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            prog.run(groups)
            ctx.finish()
            times.append(time.perf_counter() - t0)
        out = np.frombuffer(buf.read(), np.float32)
        buf.release()
        gl = info(ctx)
    finally:
        forget(ctx)
        ctx.release()
    if not np.all(np.isfinite(out)):
        raise RuntimeError("bench_fma.glsl wrote non-finite values: the renderer's result is wrong")
    flop = groups * 64 * iterations * FMA_CHAINS * 4 * 2
    peak, how = cpu_peak_gflops()
    best = min(times)
    return {"renderer": str(gl), "rasteriser_threads": gl.rasteriser_threads,
            "invocations": groups * 64, "iterations": int(iterations), "repeats": repeats,
            "gflop": flop / 1e9, "best_s": best, "seconds": times,
            "gflops": flop / best / 1e9, "cpu_peak_gflops": peak, "cpu_peak_estimate": how,
            "first_output": [float(x) for x in out[:4]]}


def renderer_lines(result: dict) -> list[str]:
    """A bench report's first lines: the renderer, and llvmpipe's threads where it is one."""
    threads = result.get("rasteriser_threads")
    return [f"renderer: {result['renderer']}"] + ([f"llvmpipe threads: {threads}"]
                                                  if threads else [])


def format_fma(r: dict) -> str:
    lines = renderer_lines(r)
    lines += [f"fp32 FMA ceiling: {r['gflops']:.1f} GFLOP/s (glsl/bench_fma.glsl: "
              f"{r['invocations']} invocations × {r['iterations']} iterations × "
              f"{FMA_CHAINS} vec4 FMAs = {r['gflop']:.1f} GFLOP, best of {r['repeats']} "
              f"dispatches, {r['best_s'] * 1e3:.1f} ms)"]
    if r.get("rasteriser_threads"):     # a CPU rasteriser: the CPU's peak is its yardstick
        lines.append(f"CPU fp32 peak: {r['cpu_peak_gflops']:.0f} GFLOP/s "
                     f"({r['cpu_peak_estimate']}); the ceiling is "
                     f"{100 * r['gflops'] / r['cpu_peak_gflops']:.1f} % of it")
    return "\n".join(lines)


def bench_gt(scene_path=None, size=512, rays=256, repeats=1) -> dict:
    from deepao.engine.groundtruth import default_radius
    from deepao.engine.procedural import default_scene
    from deepao.engine.raytrace import AOTracer
    from deepao.engine.scene import load_scene
    from deepao.engine.camera import demo_camera

    scene = load_scene(scene_path) if scene_path else default_scene()
    cam = demo_camera(scene, size)
    radius = default_radius(scene, 0.1 if scene_path is None else 0.05)
    tracer = AOTracer(scene)
    tracer.render(cam.resized(32, 32), radius, 8)  # warm-up
    times = []
    for r in range(repeats):
        t0 = time.perf_counter()
        hits, _ = tracer.render(cam, radius, rays, seed=r)
        times.append(time.perf_counter() - t0)
    n = int(hits.mask.sum()) * rays
    best = min(times)
    return {"scene": scene.name, "triangles": scene.n_triangles, "size": size, "rays": rays,
            "rays_traced": n, "seconds": best, "rays_per_second": n / best,
            "threads": tracer.threads,
            "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


RESOLUTIONS = [(512, 512), (1280, 720), (1920, 1080)]
# pause after torch's timed runs: its OpenMP workers keep spinning for a while after an op
# and slowed whatever GL variant ran next by ~10% on the 2-core machine
SETTLE_S = 0.2


def _same_threads(ctx) -> int | None:
    """llvmpipe's rasteriser thread count where torch's own differs from it (then the bench
    also times torch with that many threads), else None."""
    import torch
    lp = info(ctx).rasteriser_threads
    n = lp.split()[0] if lp else ""
    return int(n) if n.isdigit() and int(n) > 0 and int(n) != torch.get_num_threads() else None


@contextlib.contextmanager
def _torch_threads(n: int):
    import torch
    was = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(was)


def _torch_runner(model_path, depth, normal, prior=None):
    """A callable running the torch model on the bench's input, or None without torch."""
    try:
        import torch

        from deepao.model_export.export import resolve_model_file
        from deepao.training.infer import shipped_model_path
        from deepao.training.model import load_model
    except ImportError:
        return None
    model = load_model(resolve_model_file(model_path) if model_path and
                       not str(model_path).endswith(".deepao") else shipped_model_path())
    d = torch.from_numpy(depth)[None, None]
    n = torch.from_numpy(normal.transpose(2, 0, 1).copy())[None]
    r = torch.tensor([1.0])
    p = None if model.cfg.prior is None else torch.from_numpy(prior)[None, None]

    def run():
        with torch.no_grad():
            return model(d, n, r, p)[0, 0].numpy()
    return run


# (method, preset, turns). ("deepao", None): the model under test (the shipped medium one
# unless --model); ("deepao", "high"): the shipped high preset's, where it is installed; turns
# 2: the same network also on the mirrored view (AOSettings.turns), the prior rendered once
FRAME_METHODS = [("deepao", None, 1), ("deepao", None, 2), ("deepao", "high", 1),
                 ("deepao", "high", 2), ("gtao", "low", 1), ("gtao", "medium", 1),
                 ("gtao", "high", 1), ("hbao", "low", 1), ("hbao", "medium", 1),
                 ("hbao", "high", 1), ("ssao", "medium", 1), ("crytek", "medium", 1),
                 ("vbao", "low", 1), ("vbao", "medium", 1), ("vbao", "high", 1)]


class _Frame:
    """One method's whole frame (every pass it runs: a prior model's classical pass too) on
    the built-in room's G-buffer at the benchmark's size: real geometry, so far taps hit the
    cache as they do in a renderer (random depth would not)."""

    def __init__(self, ctx, frozen, method, preset, gbuffer, camera, radius, turns=1):
        from deepao.engine.ao_pass import AmbientOcclusion
        # deepao without a preset: the model under test; with one, that shipped preset's
        kw = {"model": frozen} if preset is None else {"preset": preset}
        self.name = " ".join(x for x in (method, preset) if x) + \
            (" 2 turns" if turns == 2 else "") + \
            (" (shipped: prior + network)" if method == "deepao" else "")
        self.ao = AmbientOcclusion(ctx, method, radius=radius, turns=turns, **kw)
        self.depth, self.normal, self.camera = gbuffer + (camera,)

    def run(self):
        self.ao.render(self.depth, self.normal, self.camera)

    def release(self):
        self.ao.release()


def _frame_passes(ctx, frozen, w, h) -> list:
    from deepao.engine.camera import demo_camera
    from deepao.engine.gbuffer import GBufferRenderer
    from deepao.engine.groundtruth import default_radius
    from deepao.engine.procedural import default_scene
    scene = default_scene()
    cam = demo_camera(scene, max(w, h)).resized(w, h)
    gbr = GBufferRenderer(ctx, scene)
    textures = gbr.draw(cam)             # GL-layout textures, as a host hands them over
    radius = default_radius(scene, 0.1)
    from deepao.engine.inference.model_file import installed
    return [_Frame(ctx, frozen, m, p, textures, cam, radius, t) for m, p, t in FRAME_METHODS
            if m != "deepao" or p is None or installed(p)]


def bench_inference(model_path=None, resolutions=RESOLUTIONS, warmup=2, repeats=5,
                    torch_too=True, variants=None, out=None, whole_frames=True,
                    progress=True) -> dict:
    """Time every backend variant and torch on the CPU, per resolution, and (``whole_frames``)
    the whole frame of every method on the built-in room (``frame: …`` rows); ``progress``
    shows the shader builds and the repeats per size (tqdm, on stderr). Torch runs with its
    own thread count (the ratios' baseline) and, where llvmpipe's differs, with that too (a
    ``torch-cpu, N threads`` row and ``ratios_fused_compute_over_torch_same_threads``).

    After warm-up, each repeat runs torch once and then every GL variant once (interleaved,
    so a machine that slows down or speeds up during the run affects all of them alike); each
    timed run follows an untimed one of the same method, and torch's a ``SETTLE_S`` pause. The
    table reports medians over the repeats and the ratios come from those medians.
    """
    from tqdm import tqdm

    from deepao.engine.inference.runtime import NeuralAO
    from deepao.commands import load_frozen

    from deepao.engine.ao_pass import AmbientOcclusion
    from deepao.engine.camera import Camera

    frozen = load_frozen(model_path)
    spec = frozen.graph.prior_spec
    ctx = create_context(require=430)
    make_current(ctx)
    rows = []
    # (backend, fused, fp16, store, kernel, reads): the first is the default path (store
    # "auto": storage buffers on llvmpipe; kernel "lerp": one invocation per pixel or pixel
    # block, upsampled inputs interpolated in the shader; reads "auto": imageLoad on a CPU
    # rasteriser, texture reads elsewhere), the next two the same with texture reads and with
    # imageStore, side by side; "direct": upsampled inputs through the texture filter;
    # "winograd": Winograd F(2×2, 3×3) on 2×2 blocks, "tile": 3×3 convs through a
    # shared-memory tile per work group (codegen.KERNELS)
    variants = variants or [("compute", True, False, "auto", "lerp", "auto"),
                            ("compute", True, False, "auto", "lerp", "texture"),
                            ("compute", True, False, "image", "lerp", "auto"),
                            ("compute", True, False, "auto", "direct", "auto"),
                            ("compute", True, False, "auto", "winograd", "auto"),
                            ("compute", True, False, "auto", "tile", "auto"),
                            ("compute", False, False, "auto", "lerp", "auto"),
                            ("compute", True, True, "auto", "lerp", "auto"),
                            ("fragment", True, False, "auto", "direct", "auto"),
                            ("fragment", False, False, "auto", "direct", "auto")]
    peak, peak_how = cpu_peak_gflops()
    rng = np.random.default_rng(0)
    for (w, h) in resolutions:
        depth = rng.uniform(1, 5, (h, w)).astype(np.float32)
        normal = rng.normal(size=(h, w, 3)).astype(np.float32)
        normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
        dt = ctx.texture((w, h), 1, depth.tobytes(), dtype="f4")
        nt = ctx.texture((w, h), 3, normal.tobytes(), dtype="f4")
        flops = network_flops(frozen, w, h)
        # building a variant compiles its shaders (minutes, cold, on a CPU rasteriser)
        naos = [NeuralAO(ctx, frozen, backend, fused, fp16, store=store, kernel=kernel,
                         reads=reads)
                for backend, fused, fp16, store, kernel, reads in
                tqdm(variants, desc=f"build {w}x{h}", unit="variant", leave=False,
                     disable=not progress)]
        # a prior model's network rows read a fixed prior texture; its classical pass is
        # timed on its own row ("prior …") on the same input
        prior, pt, prior_pass = None, None, None
        if spec is not None:
            prior = rng.uniform(0.5, 1.0, (h, w)).astype(np.float32)
            pt = ctx.texture((w, h), 1, prior.tobytes(), dtype="f4")
            st = dict(spec)       # a resolved spec's fields are AO pass settings
            prior_pass = AmbientOcclusion(ctx, st.pop("method"), radius=1.0, **st)
            prior_cam = Camera(eye=(0.0, 0.0, 0.0), target=(0.0, 0.0, -1.0), width=w, height=h)
            prior_ms = []
        run_torch = _torch_runner(model_path, depth, normal, prior) if torch_too else None
        frames = _frame_passes(ctx, frozen, w, h) if whole_frames else []
        frame_ms = [[] for _ in frames]
        for _ in range(warmup):
            if run_torch:
                run_torch()
            for nao in naos:
                nao.run(dt, nt, 1.0, prior_tex=pt)
            if prior_pass:
                with warnings.catch_warnings():     # random normals: facing away is intended
                    warnings.simplefilter("ignore")
                    prior_pass.render(dt, nt, prior_cam)
            for fr in frames:
                fr.run()
            ctx.finish()
        # every variant's max error against torch on this input (parity, beside its speed)
        want = run_torch() if run_torch else None
        errors = []
        for nao in naos:
            tex = nao.run(dt, nt, 1.0, prior_tex=pt)
            got = np.frombuffer(tex.read(), np.float32).reshape(h, w)
            errors.append(None if want is None else float(np.abs(got - want).max()))
        gl_ms = [[] for _ in naos]
        wall_ms = [[] for _ in naos]
        torch_ms = []
        # torch also at llvmpipe's thread count where that differs from torch's own (one
        # rasteriser thread against two torch threads is not a like-for-like ratio)
        same_n = _same_threads(ctx) if run_torch else None
        same_ms = [] if same_n else None
        for _ in tqdm(range(repeats), desc=f"time {w}x{h}", unit="repeat", leave=False,
                      disable=not progress):
            # each timed run right after an untimed one of the same method: thread pools
            # (torch's OpenMP workers, llvmpipe's rasteriser threads) are awake for it
            if run_torch:
                run_torch()
                t0 = time.perf_counter()
                run_torch()
                torch_ms.append((time.perf_counter() - t0) * 1e3)
                time.sleep(SETTLE_S)
                if same_ms is not None:
                    with _torch_threads(same_n):
                        run_torch()
                        t0 = time.perf_counter()
                        run_torch()
                        same_ms.append((time.perf_counter() - t0) * 1e3)
                    time.sleep(SETTLE_S)
            for k, nao in enumerate(naos):
                nao.run(dt, nt, 1.0, prior_tex=pt)
                ctx.finish()
                q = ctx.query(time=True)
                t0 = time.perf_counter()
                with q:
                    nao.run(dt, nt, 1.0, prior_tex=pt)
                ctx.finish()
                wall_ms[k].append((time.perf_counter() - t0) * 1e3)
                gl_ms[k].append(q.elapsed / 1e6)
            if prior_pass:
                prior_pass.render(dt, nt, prior_cam)
                ctx.finish()
                t0 = time.perf_counter()
                prior_pass.render(dt, nt, prior_cam)
                ctx.finish()
                prior_ms.append((time.perf_counter() - t0) * 1e3)
            for k, fr in enumerate(frames):
                fr.run()
                ctx.finish()
                t0 = time.perf_counter()
                fr.run()
                ctx.finish()
                frame_ms[k].append((time.perf_counter() - t0) * 1e3)
        for k, ((backend, fused, fp16, _, kernel, _), nao) in enumerate(zip(variants, naos)):
            wall = float(np.median(wall_ms[k]))
            rows.append({"backend": backend, "fused": fused, "fp16": fp16, "width": w,
                         "store": nao.pack.store, "default": k == 0, "kernel": kernel,
                         "reads": "image" if any(p.images for p in nao.passes) else "texture",
                         "max_err_vs_torch": errors[k],
                         "height": h, "gl_ms": gl_timer_ms(float(np.median(gl_ms[k])), wall),
                         "wall_ms": wall, "wall_ms_min": float(np.min(wall_ms[k])),
                         "passes": nao.n_passes,
                         "intermediate_mib": nao.intermediate_bytes() / 2 ** 20,
                         "gflops": flops / (wall / 1e3) / 1e9})
            nao.release()
        if torch_ms:
            import torch
            wall = float(np.median(torch_ms))
            rows.append({"backend": "torch-cpu", "fused": None, "fp16": False, "width": w,
                         "store": None, "default": False,
                         "height": h, "gl_ms": None, "wall_ms": wall,
                         "wall_ms_min": float(np.min(torch_ms)), "passes": None,
                         "intermediate_mib": None, "gflops": flops / (wall / 1e3) / 1e9,
                         "torch_threads": torch.get_num_threads()})
        if same_ms:
            wall = float(np.median(same_ms))
            rows.append({"backend": f"torch-cpu, {same_n} thread{'s' if same_n > 1 else ''}",
                         "fused": None, "fp16": False, "width": w, "store": None,
                         "default": False, "height": h, "gl_ms": None, "wall_ms": wall,
                         "wall_ms_min": float(np.min(same_ms)), "passes": None,
                         "intermediate_mib": None, "gflops": flops / (wall / 1e3) / 1e9,
                         "torch_threads": same_n, "same_threads": True})
        if prior_pass:
            wall = float(np.median(prior_ms))
            rows.append({"backend": f"prior {spec['method']} {spec['preset']}", "fused": None,
                         "fp16": False, "width": w, "store": None, "default": False,
                         "height": h, "gl_ms": None, "wall_ms": wall,
                         "wall_ms_min": float(np.min(prior_ms)),
                         "passes": prior_pass.passes_last_frame, "intermediate_mib": None,
                         "gflops": 0.0})
            prior_pass.release()
            pt.release()
        for fr, ms in zip(frames, frame_ms):
            wall = float(np.median(ms))
            rows.append({"backend": f"frame: {fr.name}", "fused": None, "fp16": False,
                         "width": w, "height": h, "store": None, "default": False,
                         "gl_ms": None, "wall_ms": wall, "wall_ms_min": float(np.min(ms)),
                         "passes": fr.ao.passes_last_frame, "intermediate_mib": None,
                         "gflops": 0.0, "frame": True, "wall_ms_runs": [float(t) for t in ms]})
            fr.release()
        dt.release()
        nt.release()
    gl = info(ctx)
    result = {"renderer": str(gl), "rasteriser_threads": gl.rasteriser_threads,
              "prior": spec, "cpu_peak_gflops": peak,
              "cpu_peak_estimate": peak_how,
              "warmup": warmup, "repeats": repeats, "rows": rows}
    for (w, h) in resolutions:
        tr = [r for r in rows if r["backend"] == "torch-cpu" and r["width"] == w]
        cf = [r for r in rows if r["default"] and r["width"] == w]
        if tr and cf:
            result.setdefault("ratios_fused_compute_over_torch", {})[f"{w}x{h}"] = \
                cf[0]["wall_ms"] / tr[0]["wall_ms"]
        same = [r for r in rows if r.get("same_threads") and r["width"] == w]
        if same and cf:
            result.setdefault("ratios_fused_compute_over_torch_same_threads", {})[
                f"{w}x{h}"] = cf[0]["wall_ms"] / same[0]["wall_ms"]
    ratios = frame_ratios(rows)
    if ratios:
        result["frame_ratios"] = ratios
    if out:
        atomic_write_text(Path(out), json.dumps(result, indent=1))
    return result


# the shipped frame is compared with these classical frames per repeat (the issue's yardsticks)
FRAME_YARDSTICKS = ("gtao medium", "gtao high")


def frame_ratios(rows: list) -> list:
    """Per size, each shipped frame's (medium and high preset, one and two turns) time over each
    :data:`FRAME_YARDSTICKS` frame's, paired by repeat (the two ran seconds apart in the same
    repeat, so a machine that speeds up or slows down between repeats moves both): median,
    min and max over the repeats. Steadier than the ratio of the two medians on a noisy CPU."""
    out = []
    frames = [r for r in rows if r.get("frame") and r.get("wall_ms_runs")]
    for r in frames:
        if not r["backend"].startswith("frame: deepao"):
            continue
        for name in FRAME_YARDSTICKS:
            other = [o for o in frames if o["backend"] == f"frame: {name}"
                     and (o["width"], o["height"]) == (r["width"], r["height"])]
            if not other:
                continue
            q = np.array(r["wall_ms_runs"]) / np.array(other[0]["wall_ms_runs"])
            # "frame: deepao high 2 turns (shipped: …)" → "shipped high 2 turns"
            which = r["backend"][len("frame: deepao"):].split(" (")[0]
            out.append({"size": f"{r['width']}x{r['height']}", "over": name,
                        "of": "shipped" + which,
                        "median": float(np.median(q)), "min": float(q.min()),
                        "max": float(q.max()), "repeats": int(q.size)})
    return out


def format_inference(result: dict) -> str:
    lines = renderer_lines(result)
    lines += [f"CPU fp32 peak: {result['cpu_peak_gflops']:.0f} GFLOP/s "
              f"({result['cpu_peak_estimate']})", "",
              "| backend | fused | fp16 | store | reads | kernel | size | GL ms | "
              "wall ms (median) | wall ms (min) | passes | intermediates MiB | GFLOP/s | "
              "max err vs torch |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in [r for r in result["rows"] if not r.get("frame")]:
        def f(v, fmt):
            return "" if v is None else format(v, fmt)
        lines.append(f"| {r['backend']} | {'' if r['fused'] is None else r['fused']} | "
                     f"{r['fp16']} | {r.get('store') or ''} | {r.get('reads') or ''} | "
                     f"{r.get('kernel') or ''} | "
                     f"{r['width']}x{r['height']} | {f(r['gl_ms'], '.1f')} | "
                     f"{r['wall_ms']:.1f} | {r['wall_ms_min']:.1f} | {f(r['passes'], 'd')} | "
                     f"{f(r['intermediate_mib'], '.1f')} | {r['gflops']:.1f} | "
                     f"{f(r.get('max_err_vs_torch'), '.1e')} |")
    lines.append("\nGL ms: GL_TIME_ELAPSED query after warm-up, empty where the query saw "
                 "under 1% of the wall time (llvmpipe's timer query covers compute dispatches "
                 "only partly, or not at all: on llvmpipe compare wall times); wall ms: with "
                 "finish(), median and minimum over the repeats, torch and the GL variants "
                 "interleaved in each repeat; GFLOP/s from the median; store: how compute "
                 "passes write (image = imageStore, buffer = storage buffer copied into the "
                 "texture; intermediates include those buffers); reads: how compute passes "
                 "read tensors (texture = texelFetch and the bilinear filter, image = the "
                 "unfiltered reads as imageLoad from read-only image units); kernel: "
                 "direct (one "
                 "invocation per pixel or pixel block, registers), lerp (direct, upsampled "
                 "inputs interpolated in the shader from unfiltered texels), tile (3×3 convs "
                 "read a shared-memory input tile per 8×8 work group) or winograd (3×3 convs as "
                 "Winograd F(2×2, 3×3) on 2×2 blocks); max err vs torch: max |AO − "
                 "torch's AO| on this input; the first row per size is the default path.")
    if result.get("prior"):
        lines.append("\nThis model takes a classical AO prior: the network rows (and torch) "
                     "read a fixed prior texture, and the 'prior …' row times that classical "
                     "pass alone on the same input (a frame costs both); its GFLOP/s is not "
                     "counted.")
    for k, v in result.get("ratios_fused_compute_over_torch", {}).items():
        lines.append(f"\nfused compute (default path) / torch CPU median wall time at {k}: "
                     f"{v:.2f}")
        same = result.get("ratios_fused_compute_over_torch_same_threads", {}).get(k)
        if same is not None:
            lines.append(f"the same over torch with as many threads as llvmpipe's "
                         f"({result.get('rasteriser_threads')}) at {k}: {same:.2f}")
    frames = [r for r in result["rows"] if r.get("frame")]
    if frames:
        lines += ["", "What a frame costs (every pass of each method, on the built-in room's "
                  "G-buffer, R = 0.1 × scene diagonal; interleaved with the rows above):", "",
                  "| frame | size | passes | wall ms (median) | wall ms (min) |",
                  "|---|---|---|---|---|"]
        for r in frames:
            lines.append(f"| {r['backend'][7:]} | {r['width']}x{r['height']} | {r['passes']} | "
                         f"{r['wall_ms']:.1f} | {r['wall_ms_min']:.1f} |")
        for q in result.get("frame_ratios", []):
            lines.append(f"\n{q.get('of', 'shipped')} frame / {q['over']} frame at "
                         f"{q['size']}, paired per "
                         f"repeat: median {q['median']:.2f} (min {q['min']:.2f}, max "
                         f"{q['max']:.2f}, {q['repeats']} repeats)")
    return "\n".join(lines)
